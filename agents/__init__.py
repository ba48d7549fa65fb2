"""Agents that act in the VLCP environments.

The names below are imported on first use, so that ``import agents.reply`` (or any one
module) loads neither MuJoCo nor litellm.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "ScriptedExpert": "agents.expert",
    "EpisodeResult": "agents.policy",
    "Policy": "agents.policy",
    "run_policy_episode": "agents.policy",
    "Coder": "agents.coder",
    "make_coder": "agents.coder",
    "LiteLLMCoder": "agents.llm",
    "ModelCallError": "agents.llm",
    "ModelReply": "agents.llm",
    "ReplanResult": "agents.blocks",
    "ReplanWrapper": "agents.replan",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'agents' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value

"""VLCP-Gym: LIBERO-style manipulation tasks on MuJoCo with a Franka Panda.

``import vlcp_gym`` registers the environments (``VLCP/ObjectPicks-v0``, ...) and
nothing else; it picks a headless GL backend for MuJoCo when ``MUJOCO_GL`` is unset.

The public API is what this package root exports (``__all__``) plus the exceptions of
``vlcp_gym.errors``; agents (``agents/``) use nothing else. Everything a policy may know
about the world reaches it through the observation (``VLCPEnv``'s docstring lists the
keys) or the task's public definition (``tasks``). The names that need MuJoCo
(``VLCPEnv``...) load it on first use, so ``import vlcp_gym`` stays light.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from vlcp_gym.gl_backend import select_gl_backend

select_gl_backend()  # before anything imports mujoco

from vlcp_gym.registration import HORIZON, list_tasks, register_all  # noqa: E402

if TYPE_CHECKING:
    from vlcp_gym.env import VLCPEnv, unwrap
    from vlcp_gym.facts import MovingPart, PartThreshold, SuiteFacts, moving_parts, suite_facts
    from vlcp_gym.perception import PERCEPTION_MODES, NoiseModel, PrivilegedView

register_all()

_LAZY = {
    "VLCPEnv": "vlcp_gym.env",
    "unwrap": "vlcp_gym.env",
    "NoiseModel": "vlcp_gym.perception",
    "PERCEPTION_MODES": "vlcp_gym.perception",
    "PrivilegedView": "vlcp_gym.perception",
    "MovingPart": "vlcp_gym.facts",
    "moving_parts": "vlcp_gym.facts",
    "PartThreshold": "vlcp_gym.facts",
    "SuiteFacts": "vlcp_gym.facts",
    "suite_facts": "vlcp_gym.facts",
}
__all__ = [
    "HORIZON",
    "MovingPart",
    "PERCEPTION_MODES",
    "NoiseModel",
    "PartThreshold",
    "PrivilegedView",
    "SuiteFacts",
    "VLCPEnv",
    "list_tasks",
    "moving_parts",
    "suite_facts",
    "unwrap",
]


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'vlcp_gym' has no attribute {name!r}")
    value = getattr(importlib.import_module(_LAZY[name]), name)
    globals()[name] = value
    return value

"""Agents that act in the VLCP environments."""

from agents.expert import ScriptedExpert
from agents.policy import EpisodeResult, Policy, run_policy_episode
from agents.coder import Coder, make_coder
from agents.llm import LiteLLMCoder, ModelCallError, ModelReply
from agents.replan import ReplanResult, ReplanWrapper

__all__ = [
    "Coder", "EpisodeResult", "LiteLLMCoder", "ModelCallError", "ModelReply", "Policy", "ReplanResult",
    "ReplanWrapper", "ScriptedExpert", "make_coder", "run_policy_episode",
]

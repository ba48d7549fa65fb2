"""Agents that act in the VLCP environments."""

from agents.expert import ScriptedExpert
from agents.policy import EpisodeResult, Policy, run_policy_episode

__all__ = ["EpisodeResult", "Policy", "ScriptedExpert", "run_policy_episode"]

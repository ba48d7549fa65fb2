"""The per-step policy protocol and a rollout loop that runs any such policy."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from vlcp_gym import HORIZON


class Policy(Protocol):
    """An agent that acts every step.

    ``reset(obs, info)`` starts an episode (``info["instruction"]`` holds the goal);
    ``act(obs)`` returns the 8-vector action of the env's ``action_space``.
    """

    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> None: ...

    def act(self, obs: dict[str, Any]) -> np.ndarray: ...


@dataclass
class EpisodeResult:
    """What one episode came to."""

    success: bool
    steps: int
    info: dict[str, Any] = field(default_factory=dict)


def run_policy_episode(env: gym.Env, policy: Policy, seed: int, max_steps: int | None = None) -> EpisodeResult:
    """Reset ``env`` with ``seed`` and step ``policy`` until success or the time limit.

    The limit is ``max_steps``, else the env's registered ``max_episode_steps``, else (an
    unwrapped ``VLCPEnv``, which never truncates) the suite's horizon: an episode always ends."""
    obs, info = env.reset(seed=seed)
    policy.reset(obs, info)
    limit = max_steps or (env.spec.max_episode_steps if env.spec else None) or HORIZON
    steps = 0
    terminated = truncated = False
    while not (terminated or truncated) and steps < limit:
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        steps += 1
    return EpisodeResult(success=bool(info["success"]), steps=steps, info=info)

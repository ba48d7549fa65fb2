"""Gymnasium registration: one id per family (``task=`` picks the task)."""

from __future__ import annotations

from dataclasses import asdict

import gymnasium as gym

from tasks import FAMILIES
from vlcp_gym.registry import tasks_of

ENTRY_POINT = "vlcp_gym.env:VLCPEnv"
HORIZON = 500


def register_all() -> None:
    for family in FAMILIES:
        env_id = f"VLCP/{family}-v0"
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=ENTRY_POINT, max_episode_steps=HORIZON, kwargs={"family": family})


def list_tasks(family: str | None = None, vlcp57: bool | None = None) -> list[dict]:
    """Metadata of every task (optionally one family, or only the 57-task sweep)."""
    return [asdict(t) for t in tasks_of(family) if vlcp57 is None or t.vlcp57 == vlcp57]

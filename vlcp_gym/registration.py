"""Gymnasium registration: one id per family (``task=`` picks the task) and one per task.

``VLCP/ObjectPicks-v0`` with ``task="ketchup"`` and
``VLCP/pick_up_the_ketchup_and_place_it_in_the_basket-v0`` make the same environment.
"""

from __future__ import annotations

from dataclasses import asdict

import gymnasium as gym

from tasks import FAMILIES
from vlcp_gym.task_lookup import task_env_id, tasks_of

ENTRY_POINT = "vlcp_gym.env:VLCPEnv"
HORIZON = 500
"""T: every episode lasts at most this many control steps (the ``TimeLimit`` of every id)."""


def register_all() -> None:
    for family in FAMILIES:
        env_id = f"VLCP/{family}-v0"
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=ENTRY_POINT, max_episode_steps=HORIZON, kwargs={"family": family})
        for task in tasks_of(family):
            task_id = task_env_id(task)
            if task_id not in gym.registry:
                gym.register(
                    id=task_id,
                    entry_point=ENTRY_POINT,
                    max_episode_steps=HORIZON,
                    kwargs={"family": family, "task": task.name},
                )


def list_tasks(family: str | None = None, vlcp57: bool | None = None) -> list[dict]:
    """Metadata of every task (optionally one family, or only the 57-task sweep).

    Each entry holds the :class:`tasks.TaskSpec` fields and ``env_id``, the task's own id.
    """
    return [{**asdict(t), "env_id": task_env_id(t)} for t in tasks_of(family) if vlcp57 is None or t.vlcp57 == vlcp57]

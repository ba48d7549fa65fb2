"""The scripted expert: a privileged per-step reference policy built on the seed skills.

It reads the goal predicates of the task spec (not the simulator) and acts from the
observation alone, with the same motion primitives that generated control code imports
(``skills_lib/skills``). It proves that every task can be solved with what ``obs`` holds.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from skills_lib.skills.gripper import OPEN
from skills_lib.skills.motion import hold
from skills_lib.skills.pick_place import PickPlace
from tasks import Predicate, TaskSpec

RELEASE_GAP = 0.015
"""Height (m) of an object's bottom above the surface it is let go onto."""


class UnsupportedGoalError(NotImplementedError):
    """A goal predicate the expert has no plan for."""


class ScriptedExpert:
    """Solves a task by moving each goal object in turn.

    Args:
        task: the task whose goal to reach.
    """

    def __init__(self, task: TaskSpec):
        self.task = task
        self._plan: list[PickPlace] = []

    def reset(self, obs: dict[str, Any], info: dict[str, Any] | None = None) -> None:
        self._plan = [self._subtask(p, obs) for p in self.task.goal]

    @property
    def misses(self) -> int:
        """Grasps that closed on nothing so far this episode."""
        return sum(step.misses for step in self._plan)

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        for subtask in self._plan:
            if subtask.phase != "done":
                return subtask.step(obs)
        return hold(obs["arm_ctrl"], OPEN)

    def _subtask(self, predicate: Predicate, obs: dict[str, Any]) -> PickPlace:
        head, obj, where = predicate[0], predicate[1], predicate[2]
        if head == "In":
            container = next(name for name in obs["objects"] if where.startswith(name + "_"))
            top = obs["objects"][container][2] + obs["object_extents"][container][2]
            place = obs["objects"][container][:3].copy()
            place[2] = top + obs["object_extents"][obj][2] + RELEASE_GAP
            return PickPlace(obj, place)
        raise UnsupportedGoalError(f"the expert has no plan for {head}{predicate[1:]}")

"""Goal predicates with LIBERO's semantics, compiled once per task into fast checks.

* ``In(obj, <container>_<region>)``: the object's centre lies inside the container's
  region box (expressed in the container's frame) and the object is resting: slower
  than ``REST_SPEED`` and touching no finger.
* ``Lifted(obj)``: the object touches nothing but the robot (it is held clear of its
  support).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import mujoco
import numpy as np

from tasks import Predicate, TaskSpec
from vlcp_gym.objects import get_object
from vlcp_gym.robot import FINGER_BODIES, PREFIX

REST_SPEED = 0.05
"""Speed (m/s) below which an object counts as resting."""


class UnknownPredicateError(ValueError):
    """A goal names a predicate or a region that the suite does not implement."""


def predicate_name(predicate: Predicate) -> str:
    """``("In", "a", "b")`` -> ``"In(a, b)"``: the key of the predicate in ``info``."""
    return f"{predicate[0]}({', '.join(predicate[1:])})"


class SceneState:
    """Read-only views of the simulator state that predicates need."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        self.model, self.data = model, data
        self._finger_ids = {model.body(name).id for name in FINGER_BODIES}
        self._robot_ids = {i for i in range(model.nbody) if model.body(i).name.startswith(PREFIX)}

    def body_id(self, name: str) -> int:
        return self.model.body(name).id

    def contacts_of(self, body: int) -> set[int]:
        """Ids of the bodies that touch ``body`` now."""
        n = self.data.ncon
        if n == 0:
            return set()
        pairs = self.model.geom_bodyid[self.data.contact.geom[:n]]
        others = set(pairs[pairs[:, 0] == body, 1]) | set(pairs[pairs[:, 1] == body, 0])
        return {int(b) for b in others}

    def speed(self, body: int) -> float:
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, body, vel, 0)
        return float(np.linalg.norm(vel[3:]))

    def touches_fingers(self, body: int) -> bool:
        return bool(self.contacts_of(body) & self._finger_ids)

    def lifted(self, body: int) -> bool:
        """Held clear of every support: in contact with the robot and nothing else."""
        contacts = self.contacts_of(body)
        return bool(contacts) and contacts <= self._robot_ids


def _split_region(name: str, instances: dict[str, str]) -> tuple[str, str]:
    """``"basket_1_contain_region"`` -> ``("basket_1", "contain_region")``."""
    for instance in sorted(instances, key=len, reverse=True):
        if name.startswith(instance + "_"):
            return instance, name[len(instance) + 1 :]
    raise UnknownPredicateError(f"region {name!r} belongs to no object or fixture of the task")


def _in(state: SceneState, task: TaskSpec, obj: str, region_name: str) -> Callable[[], bool]:
    container, region_key = _split_region(region_name, task.objects)
    regions = get_object(task.objects[container]).regions
    if region_key not in regions:
        raise UnknownPredicateError(f"{task.objects[container]} has no region {region_key!r}; it has {sorted(regions)}")
    region = regions[region_key]
    obj_id, box_id = state.body_id(obj), state.body_id(container)
    data = state.data

    def check() -> bool:
        rot = data.xmat[box_id].reshape(3, 3)
        local = rot.T @ (data.xpos[obj_id] - data.xpos[box_id])
        return (
            region.contains(local) and state.speed(obj_id) < REST_SPEED and not state.touches_fingers(obj_id)
        )

    return check


_BUILDERS = {"In": _in}


@dataclass(frozen=True)
class GoalChecker:
    """The task's goal as named checks; ``evaluate()`` -> ``{name: bool}``."""

    checks: dict[str, Callable[[], bool]]

    @classmethod
    def for_task(cls, task: TaskSpec, state: SceneState) -> "GoalChecker":
        checks = {}
        for predicate in task.goal:
            builder = _BUILDERS.get(predicate[0])
            if builder is None:
                raise UnknownPredicateError(
                    f"predicate {predicate[0]!r} of task {task.name!r} is not implemented; known: {sorted(_BUILDERS)}"
                )
            checks[predicate_name(predicate)] = builder(state, task, *predicate[1:])
        return cls(checks)

    def evaluate(self) -> dict[str, bool]:
        return {name: bool(check()) for name, check in self.checks.items()}

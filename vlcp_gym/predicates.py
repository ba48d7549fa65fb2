"""Goal predicates with LIBERO's semantics, compiled once per task into fast checks.

* ``In(obj, <owner>_<region>)``: the object's centre lies inside the owner's region box
  (in the owner's frame) and the object is resting: slower than ``REST_SPEED`` and
  touching no finger.
* ``On(a, b)`` with ``b`` an object: ``a`` is above ``b``, touches it, their centres are
  less than ``ON_XY_TOLERANCE`` apart horizontally, and ``a`` is resting.
* ``On(obj, <scene region>)``, e.g. ``living_room_table_plate_left_region``: the
  object's centre lies in the region's footprint, it touches the work surface and rests.
* ``On(obj, <owner>_<region>)``: as ``In`` and, in addition, the object touches the owner.
* ``Lifted(obj)``: the object touches nothing but the robot (held clear of its support).

Builders take ``(state, task, *args)`` and return a no-argument check. ``_BUILDERS`` maps
each head to its builder: the three above, and the articulated fixtures' heads
(``tasks.ARTICULATED_HEADS``: ``Open``, ``Close``, ``TurnOn``...) from
``vlcp_gym.articulation.BUILDERS``, merged in where ``_BUILDERS`` is defined.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import mujoco
import numpy as np

from tasks import TaskSpec, predicate_name
from vlcp_gym.articulation import BUILDERS as ARTICULATION_BUILDERS
from vlcp_gym.errors import VLCPError
from vlcp_gym.objects import Region
from vlcp_gym.placement import Placeable, default_models, split_region
from vlcp_gym.robot import FINGER_BODIES, PREFIX
from vlcp_gym.scene import SceneLayout

REST_SPEED = 0.05
"""Speed (m/s) below which an object counts as resting."""
ON_XY_TOLERANCE = 0.03
"""Largest horizontal distance (m) between the centres of a stacked pair."""
SURFACE_GEOMS = {"floor": "floor", "table": "table"}
"""Layout surface kind -> name of the geom that is the work surface."""


class UnknownPredicateError(VLCPError, ValueError):
    """A goal names a predicate or a region that the suite does not implement."""


@dataclass
class SceneState:
    """Read-only views of the simulator state that predicates need.

    Attributes:
        layout: the scene layout (its regions and surface), when predicates need it.
        models: extra instances with regions (e.g. fixtures) besides the task's objects.
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    layout: SceneLayout | None = None
    models: Mapping[str, Placeable] = field(default_factory=dict)

    def __post_init__(self):
        m = self.model
        self._finger_ids = {m.body(name).id for name in FINGER_BODIES}
        self._robot_ids = {i for i in range(m.nbody) if m.body(i).name.startswith(PREFIX)}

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

    def touches_geom(self, body: int, geom: int) -> bool:
        """Whether ``body`` touches the geom ``geom`` (e.g. the table top) now."""
        n = self.data.ncon
        if n == 0:
            return False
        geoms = self.data.contact.geom[:n]
        bodies = self.model.geom_bodyid[geoms]
        return bool(
            np.any((geoms[:, 0] == geom) & (bodies[:, 1] == body) | (geoms[:, 1] == geom) & (bodies[:, 0] == body))
        )

    def speed(self, body: int) -> float:
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, body, vel, 0)
        return float(np.linalg.norm(vel[3:]))

    def touches_fingers(self, body: int) -> bool:
        return bool(self.contacts_of(body) & self._finger_ids)

    def grasped(self, body: int) -> bool:
        """Both fingers touch ``body``: it is in the gripper."""
        return self._finger_ids <= self.contacts_of(body)

    def gripper_contacts(self) -> set[str]:
        """Names of the bodies (not the robot's own) that a finger touches now."""
        names = set()
        for finger in self._finger_ids:
            names |= {self.model.body(b).name for b in self.contacts_of(finger) - self._robot_ids}
        return names

    def lifted(self, body: int) -> bool:
        """Held clear of every support: in contact with the robot and nothing else."""
        contacts = self.contacts_of(body)
        return bool(contacts) and contacts <= self._robot_ids

    def resting(self, body: int) -> bool:
        """Slow and out of the gripper: the object stays where it was put."""
        return self.speed(body) < REST_SPEED and not self.touches_fingers(body)


def _owner_region(state: SceneState, task: TaskSpec, region_name: str) -> tuple[str, Region] | None:
    """``(owner body, region in its frame)`` for ``<owner>_<key>``, or ``None``.

    The body is the owner's own unless the owner maps the region to a moving part
    (``region_bodies``: a drawer's inside rides on the drawer).
    """
    models = {**default_models(task), **state.models}
    owner, key = split_region(region_name, models)
    if not owner:
        return None
    regions = models[owner].regions
    if key not in regions:
        raise UnknownPredicateError(f"{owner} has no region {key!r}; it has {sorted(regions)}")
    return getattr(models[owner], "region_bodies", {}).get(key, owner), regions[key]


def _in_box(state: SceneState, obj_id: int, owner_id: int, region: Region) -> bool:
    data = state.data
    rot = data.xmat[owner_id].reshape(3, 3)
    return region.contains(rot.T @ (data.xpos[obj_id] - data.xpos[owner_id]))


def _in(state: SceneState, task: TaskSpec, obj: str, region_name: str) -> Callable[[], bool]:
    found = _owner_region(state, task, region_name)
    if found is None:
        raise UnknownPredicateError(f"region {region_name!r} belongs to no object or fixture of task {task.name!r}")
    owner, region = found
    obj_id, owner_id = state.body_id(obj), state.body_id(owner)
    return lambda: _in_box(state, obj_id, owner_id, region) and state.resting(obj_id)


def _on(state: SceneState, task: TaskSpec, obj: str, support: str) -> Callable[[], bool]:
    obj_id, data = state.body_id(obj), state.data
    if support in task.objects or support in state.models:
        sup_id = state.body_id(support)

        def on_object() -> bool:
            a, b = data.xpos[obj_id], data.xpos[sup_id]
            return (
                a[2] > b[2]
                and np.hypot(*(a[:2] - b[:2])) < ON_XY_TOLERANCE
                and sup_id in state.contacts_of(obj_id)
                and state.resting(obj_id)
            )

        return on_object
    layout = state.layout
    if layout is not None and support in layout.regions:
        rect = layout.regions[support]
        surface = state.model.geom(SURFACE_GEOMS[layout.surface]).id
        lo = np.asarray(rect.center) - rect.half_size
        hi = np.asarray(rect.center) + rect.half_size

        def on_surface() -> bool:
            xy = data.xpos[obj_id][:2]
            return (
                bool(np.all(xy >= lo) and np.all(xy <= hi))
                and state.touches_geom(obj_id, surface)
                and state.resting(obj_id)
            )

        return on_surface
    found = _owner_region(state, task, support)
    if found is None:
        where = f"; scene regions: {', '.join(sorted(layout.regions))}" if layout is not None else ""
        raise UnknownPredicateError(f"On({obj}, {support}): {support!r} is no object or region of the task{where}")
    owner, region = found
    owner_id = state.body_id(owner)
    return lambda: (
        _in_box(state, obj_id, owner_id, region) and owner_id in state.contacts_of(obj_id) and state.resting(obj_id)
    )


def _lifted(state: SceneState, task: TaskSpec, obj: str) -> Callable[[], bool]:
    obj_id = state.body_id(obj)
    return lambda: state.lifted(obj_id)


_BUILDERS: dict[str, Callable[..., Callable[[], bool]]] = {
    "In": _in,
    "On": _on,
    "Lifted": _lifted,
    **ARTICULATION_BUILDERS,
}


@dataclass(frozen=True)
class GoalChecker:
    """The task's goal as named checks; ``evaluate()`` -> ``{name: bool}``."""

    checks: dict[str, Callable[[], bool]]

    @classmethod
    def for_task(cls, task: TaskSpec, state: SceneState) -> GoalChecker:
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

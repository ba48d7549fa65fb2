"""The scripted expert: a privileged per-step reference policy built on the seed skills.

It reads the goal predicates and initial placements of the task spec (``tasks``) and the
observation of the ``privileged`` mode (the benchmark runs it under ``PrivilegedView``
whatever the perception mode): exact poses, and the geometry that every model's
observation holds under ``privileged`` and ``noisy`` (fixture parts and thresholds,
extents, the robot's base; ``VLCPEnv``'s docstring). Beyond that it knows one object's
shape by its category (a pan's rim beside its handle: ``SIDE_RIM_GRASPS``). It acts with
the same motion primitives that generated control code imports (``skills_lib/skills``).
"""

from __future__ import annotations

import re
from typing import Any, Protocol

import numpy as np

from agents.expert_articulated import (
    drawer_holding,
    fixture_place,
    fixture_tops,
    joint_subtask,
    lean_way_in,
    plan_order,
    rim_side,
    shelf_way_in,
    side_rim_grasp,
    upright,
)
from skills_lib.skills.gripper import OPEN
from skills_lib.skills.motion import hold
from skills_lib.skills.pick_place import PickPlace, grasp_height, rim_grasp, yaw_of
from skills_lib.skills.push import Push
from tasks import ARTICULATED_HEADS, Predicate, TaskSpec
from vlcp_gym.errors import VLCPError

RELEASE_GAP = 0.015
"""Height (m) of an object's bottom above the surface it is let go onto."""
MAX_GRASP_WIDTH = 0.07
"""Objects whose narrow side is wider than this (m) are taken by the rim."""
BESIDE_GAP = 0.03
"""Gap (m) between an object put beside another and that other's footprint."""
MIN_CARRY = 0.25
"""Lowest tool-centre height (m) for transport."""
MAX_CARRY = 0.5
"""Highest tool-centre height (m) for transport: above it the arm reaches poorly over the table."""
CARRY_CLEARANCE = 0.04
"""Clearance (m) of a carried object's bottom over the tops of the others."""
RIM_DEPTH = 0.015
"""How far under a container's rim the fingers close (m)."""
LOW_RIM_CLEARANCE = 0.011
"""Height (m) of the finger closing point over the table on a low rim."""
HIGH_CARRY = 0.6
"""Highest tool-centre height (m) the arm lifts to over the middle of the table."""
LOWER_GRASP = 0.035
"""How much lower (m) a tall object may be held to reach a high place."""
TALL = 0.08
"""Objects taller than twice this (m) may be held lower to reach a high place."""
STALLING_FAMILIES = ("Study", "Long", "Goal", "Spatial")
"""Families whose shelf and oven insertions end where the hand stops (the older families'
insertions reach their end; their plans stay as they were measured)."""
DRAWER_APPROACH_CLEARANCE = 0.12
"""Height (m) over its fixture's top at which the hand comes to an object in a drawer."""
RAISED = 0.05
"""Objects whose bottom is higher than this (m) stand on a fixture; the carry clears them
only when they are near the way."""
PATH_MARGIN = 0.1
"""Extra width (m) of the way a carried object takes, each side."""
PUSH_BELOW = 0.025
"""Wide objects lower than this (m) are pushed, not carried: no rim to take them by."""
SHARE_SPREAD = 0.07
"""Half the spread (m) of the spots of two objects put on the same fixture region."""
_SIDE_REGION = re.compile(r"_(?P<side>left|right|front|back)_region$")
_SIDES = {"left": (0.0, 1.0), "right": (0.0, -1.0), "front": (-1.0, 0.0), "back": (1.0, 0.0)}
"""Robot's left is +y; its front (toward the robot) is -x."""


def _near_path(p, e, start, ext, end) -> bool:
    """Whether an object at ``p`` (half extents ``e``) lies near the straight way from
    ``start`` to ``end`` of an object of half extents ``ext``."""
    a, b, q = np.asarray(start[:2]), np.asarray(end[:2]), np.asarray(p[:2])
    ab = b - a
    t = np.clip(float((q - a) @ ab) / max(float(ab @ ab), 1e-9), 0.0, 1.0)
    return float(np.linalg.norm(q - (a + t * ab))) < max(e[0], e[1]) + max(ext[0], ext[1]) + PATH_MARGIN


class UnsupportedGoalError(VLCPError, NotImplementedError):
    """A goal predicate the expert has no plan for."""


class Subtask(Protocol):
    """The phase machine of one goal (``PickPlace``, ``Push``, ``HandleMove`` or ``Settled``):
    ``step`` returns the action; ``phase`` is ``"done"`` when it has finished."""

    phase: str
    misses: int

    def step(self, obs: dict[str, Any]) -> np.ndarray: ...


class ScriptedExpert:
    """Solves a task by moving each goal object in turn.

    Goals whose object carries another goal's object go first (the bottom bowl before
    the one stacked on it); each move is planned when it starts, from the current
    observation.

    Args:
        task: the task whose goal to reach.
    """

    def __init__(self, task: TaskSpec):
        self.task = task
        self.goals: list[Predicate] = []  # the task's goals in the order they are reached
        self._done: list[Subtask] = []
        self._current: Subtask | None = None

    def reset(self, obs: dict[str, Any], info: dict[str, Any] | None = None) -> None:
        supports = {p[2] for p in self.task.goal if len(p) > 2}
        goals = sorted(self.task.goal, key=lambda p: p[1] not in supports or p[0] in ARTICULATED_HEADS)
        self.goals = plan_order(goals, obs)
        for predicate in self.goals:  # fail at reset, not mid-episode
            if predicate[0] not in ARTICULATED_HEADS:
                self._place_pos(predicate, obs)
        self._done, self._current = [], None

    @property
    def misses(self) -> int:
        """Grasps that closed on nothing so far this episode."""
        return sum(step.misses for step in [*self._done, *filter(None, [self._current])])

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        while self._current is not None or len(self._done) < len(self.goals):
            if self._current is None:
                self._current = self.subtask(self.goals[len(self._done)], obs)
            if self._current.phase != "done":
                return self._current.step(obs)
            self._done.append(self._current)
            self._current = None
        return hold(obs["arm_ctrl"], OPEN)

    # ------------------------------------------------------------------ planning
    def subtask(self, predicate: Predicate, obs: dict[str, Any]) -> Subtask:
        """The phase machine that reaches ``predicate`` from the state in ``obs``."""
        if predicate[0] in ARTICULATED_HEADS:
            return joint_subtask(self.task, predicate, obs)
        obj = predicate[1]
        pos, ext = obs["objects"][obj][:3], obs["object_extents"][obj]
        if 2 * ext[2] < PUSH_BELOW and 2 * min(ext[0], ext[1]) > MAX_GRASP_WIDTH:  # a plate: pushed along the table
            return Push(obj, self._place_pos(predicate, obs)[:2], max(ext[0], ext[1]))
        offset, yaw = np.zeros(3), None
        if (by_side_rim := side_rim_grasp(self.task, predicate, obs)) is not None:
            offset, yaw = by_side_rim
        elif 2 * min(ext[0], ext[1]) > MAX_GRASP_WIDTH:
            # A low rim (a plate's) is taken just under its top: the fingertips stay off the table.
            depth = min(RIM_DEPTH, 2 * ext[2] - LOW_RIM_CLEARANCE)
            offset, yaw = rim_grasp(pos, ext, toward=rim_side(self.task, predicate, obs), depth=depth)
        hang = grasp_height(pos, ext) + offset[2] - (pos[2] - ext[2])
        place_xy = self._place_pos(predicate, obs)[:2]
        tops = [
            p[2] + e[2]
            for name, p, e in self._others(obs, obj)
            if p[2] - e[2] < RAISED or _near_path(p, e, pos, ext, place_xy)
        ]
        tops += fixture_tops(obs, obj, predicate[2])
        tops.append(pos[2] - ext[2])  # at least clear the support it stands on (a microwave)
        carry = max(MIN_CARRY, max(tops, default=0.0) + hang + CARRY_CLEARANCE)
        if carry > HIGH_CARRY:  # to a high place, at the edge of the arm's reach
            if ext[2] > TALL and offset[2] == 0.0:  # a tall object is held a little lower (still by its neck)
                drop = min(carry - HIGH_CARRY, LOWER_GRASP)
                offset[2] -= drop
                hang -= drop
                carry -= drop
            carry -= max(0.0, min(carry - HIGH_CARRY, CARRY_CLEARANCE - 0.01))  # and carried closer over
        place, insert, turn, tilt = self._place_pos(predicate, obs), None, 0.0, 0.0
        leaning = None if upright(ext) or offset.any() else lean_way_in(predicate, obs, place, hang)
        way_in = shelf_way_in(predicate, obs, offset, place) if leaning is None else None
        if leaning is not None:  # a flat object into a low layer: the hand leans in
            place, insert, turn, yaw, tilt = leaning
        elif way_in is not None:
            place, insert, turn = way_in
            if yaw is not None:  # the slimmer back of the hand leads the way in
                yaw += np.pi if np.cos(yaw + turn) * insert[0] + np.sin(yaw + turn) * insert[1] > 0 else 0.0
        if place[2] - ext[2] + hang + CARRY_CLEARANCE <= MAX_CARRY:  # over MAX_CARRY only to a high place
            carry = min(carry, MAX_CARRY)
        stall = insert is not None and self.task.family in STALLING_FAMILIES
        approach = min(carry, MAX_CARRY)
        drawer = drawer_holding(self.task, obj, obs)
        if drawer is not None:  # out of a drawer: come in over its fixture, clear of the drawer's front
            instance = drawer[: drawer.rindex("_", 0, drawer.rindex("_"))]
            top = max(float(p[2]) for n, p in obs["fixture_sites"].items() if n.startswith(instance + "_"))
            approach = max(approach, top + DRAWER_APPROACH_CLEARANCE)
            carry = max(carry, approach)
        return PickPlace(
            obj,
            place,
            carry_height=carry,
            approach_height=approach,
            grasp_offset=offset,
            yaw=yaw,
            insert=insert,
            turn=turn,
            stall_insert=stall,
            tilt=tilt,
        )

    def place_of(self, predicate: Predicate, obs: dict[str, Any]) -> np.ndarray:
        """Where the moved object's centre is let go of for ``predicate`` (a pick-and-place goal)."""
        return self._place_pos(predicate, obs)

    def _others(self, obs, obj):
        return [(n, obs["objects"][n][:3], obs["object_extents"][n]) for n in obs["objects"] if n != obj]

    def _place_pos(self, predicate: Predicate, obs: dict[str, Any]) -> np.ndarray:
        """Where the moved object's centre should be when it is let go."""
        head, obj, where = predicate[0], predicate[1], predicate[2]
        half_height = obs["object_extents"][obj][2]
        on_fixture = fixture_place(predicate, obs, RELEASE_GAP)
        if on_fixture is not None:
            return on_fixture + self._share(predicate, obs, None)
        if head == "In" or (head == "On" and where in obs["objects"]):
            support = where if where in obs["objects"] else self._owner(where, obs)
            place = obs["objects"][support][:3].copy()
            place[2] += obs["object_extents"][support][2] + half_height + RELEASE_GAP
            return place + self._share(predicate, obs, support)
        if head == "On":
            return self._beside(obj, where, obs)
        raise UnsupportedGoalError(f"the expert has no plan for {head}{predicate[1:]}")

    def _share(self, predicate: Predicate, obs, support: str | None) -> np.ndarray:
        """Offset (world) of this object's spot when several goal objects go to the same region:
        side by side along the container's long axis (the world y axis on a fixture)."""
        sharing = [p for p in self.task.goal if p[0] == predicate[0] and len(p) > 2 and p[2] == predicate[2]]
        if len(sharing) < 2 or predicate[2] in obs["objects"]:  # stacking on an object: one place
            return np.zeros(3)
        k = sharing.index(predicate)
        axis, room = np.array([0.0, 1.0]), SHARE_SPREAD
        if support is not None:
            yaw = yaw_of(obs["objects"][support][3:])
            ext = obs["object_extents"][support]
            axis = np.array([np.cos(yaw), np.sin(yaw)]) if ext[0] >= ext[1] else np.array([-np.sin(yaw), np.cos(yaw)])
            room = max(ext[0], ext[1]) / 2
        shift = (k - (len(sharing) - 1) / 2) * 2 * room / len(sharing)
        return np.array([*(axis * shift), 0.0])

    def _owner(self, region: str, obs) -> str:
        owners = [name for name in obs["objects"] if region.startswith(name + "_")]
        if not owners:
            raise UnsupportedGoalError(f"region {region!r} belongs to no object in the observation")
        return max(owners, key=len)

    def _beside(self, obj: str, region: str, obs) -> np.ndarray:
        """A ``<fixture>_<category>_<side>_region``: next to the object of that category."""
        match = _SIDE_REGION.search(region)
        refs = [n for n, c in self.task.objects.items() if match and region[: match.start()].endswith("_" + c)]
        if match is None or not refs:  # a fixed region of the table (beside a fixture): its centre
            row = obs.get("regions", {}).get(region)
            if row is None:
                raise UnsupportedGoalError(f"the expert cannot locate region {region!r} from the observation")
            ext = obs["object_extents"][obj]
            return np.array([row[0], row[1], ext[2] + RELEASE_GAP])
        ref = refs[0]
        direction = np.array(_SIDES[match["side"]], dtype=float)
        ref_pos, ref_ext = obs["objects"][ref][:3], obs["object_extents"][ref]
        ext = obs["object_extents"][obj]
        distance = max(ref_ext[0], ref_ext[1]) + max(ext[0], ext[1]) + BESIDE_GAP
        surface = ref_pos[2] - ref_ext[2]
        return np.array([*(ref_pos[:2] + direction * distance), surface + ext[2] + RELEASE_GAP])


__all__ = ["ScriptedExpert", "Subtask", "UnsupportedGoalError"]

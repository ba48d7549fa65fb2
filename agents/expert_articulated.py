"""The expert's plans around fixtures: open and close drawers and doors, turn knobs, and
put things into drawers or onto fixtures' regions.

A joint goal becomes a :class:`~skills_lib.skills.articulated.HandleMove` planned from
the observation when it starts (the handle's sites and the joint's position); a goal
that already holds becomes :class:`Settled`. Everything comes from the observation (the
fixtures' parts, thresholds, extents and the robot's base are keys of it) and the task's
public definition (``tasks``: its goal and initial placements).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from skills_lib.skills.articulated import HandleMove, handle_axis, opening_sign
from skills_lib.skills.gripper import OPEN
from skills_lib.skills.motion import hold
from skills_lib.skills.pick_place import grasp_yaw, yaw_of
from tasks import ARTICULATED_HEADS, CLOSING_HEADS, OPENING_HEADS, Predicate, TaskSpec
from vlcp_gym.errors import VLCPError

OPEN_TO = {"drawer": 0.18, "door": 1.25, "knob": 0.95}
"""Joint position (m or rad) the expert opens (turns on) a part to."""
PUSH_PAST = {"drawer": 0.02, "door": 0.1, "knob": 0.12}
"""How far past 0 the expert aims when closing (the joint's stop holds it at 0)."""
STEPS_PER_UNIT = {"drawer": 250.0, "door": 90.0, "knob": 35.0}
"""Control steps per metre or radian of travel (speed)."""
DRAWER_FRONT = 0.018
"""Thickness (m) of a drawer's front panel, from which its inside starts."""
HAND_CLEARANCE = 0.06
"""Height (m) of the tool centre over a fixture's top when travelling to and from a handle."""
TOP_MARGIN = 0.02
"""Distance (m) kept between an object put on a fixture's top and the top's front edge."""
FIXTURE_CLEARANCE = 0.02
"""Extra height (m) over a fixture's edges for a carried object, which may hang tilted."""
TILT = 0.25
"""Drop (m per m of half width) of a carried object's edge, which may hang tilted in the grasp."""
DRAWER_WALL = 0.085
"""Height (m) of a drawer's walls over its floor."""
INSERT_MARGIN = 0.04
"""Gap (m) between a carried object and a shelf's front when its sideways way in starts."""
HAND_OUT = 0.062
"""Distance (m) of the grasp point out in front of a shelf layer's opening: the wrist stays out."""
HAND_HALF_WIDTH = 0.105
"""Half the hand's width along the fingers' travel (m)."""
CENTRE_IN = 0.015
"""Least depth (m) of an object's centre past a shelf's opening with the hand out."""
IN_DEPTH = -0.01
"""Distance (m) from a shelf's opening to the near edge of an object put in it with the hand
in (negative: the edge sticks out; the regions start 1 cm in, the centre is well in)."""
INSERT_LIFT = 0.03
"""Height (m) over its resting height at which a carried object slides into a shelf layer."""
LOW_INSERT_LIFT = 0.012
"""The same when the hand goes in too: its wrist stays under the top."""
INSERT_ANGLE = 0.3
"""Angle (rad) inward from the opening of a long object's far end when it is put in a shelf."""
WRIST_RISE = 0.22
"""Height (m) of the upright hand's wrist (link 6) over the tool centre."""
WRIST_CLEARANCE = 0.02
"""Least gap (m) between an upright wrist and the board over a shelf layer."""
LEAN = 0.5
"""Lean (rad) of a hand that carries a flat object into a layer too low for the upright wrist."""
LEAN_DEPTH = 0.05
"""Depth (m) past a layer's opening of the centre of an object put in with a leaning hand."""
LEAN_MARGIN = 0.02
"""Gap (m) between the object and the layer's front where a leaning hand's slide starts (less
than ``INSERT_MARGIN``: the trailing wrist is then nearer the robot, low down at the edge of reach)."""


class Settled:
    """A goal that already holds: nothing to do."""

    phase = "done"
    misses = 0

    def step(self, obs: dict[str, Any]) -> np.ndarray:
        return hold(obs["arm_ctrl"], OPEN)


class UnknownPartError(VLCPError, ValueError):
    """A predicate names a fixture or region that has no moving part in the observation."""


def fixture_of(obs: dict[str, Any], name: str) -> str | None:
    """The fixture instance that ``name`` (the instance, or one of its joints, sites or
    regions) belongs to, or ``None``."""
    return next((f for f in obs.get("fixture_extents", {}) if name == f or name.startswith(f + "_")), None)


def parts_of(obs: dict[str, Any], target: str) -> list[str]:
    """The joints that a predicate on ``target`` looks at: a fixture's parts, or the part
    that carries a region (``wooden_cabinet_1_top_region``: the top drawer)."""
    if target in obs.get("fixture_extents", {}):
        return [j for j in obs.get("fixture_parts", {}) if j.startswith(target + "_")]
    joint = obs.get("fixture_regions", {}).get(target)
    if joint is None:
        raise UnknownPartError(f"{target!r} is neither a fixture nor a region on a moving part in the observation")
    return [joint]


def part_kind(obs: dict[str, Any], joint: str) -> str:
    """``drawer``, ``door`` or ``knob``."""
    return str(obs["fixture_parts"][joint]["kind"])


def joint_subtask(task: TaskSpec, predicate: Predicate, obs: dict[str, Any]) -> HandleMove | Settled:
    """The motion that makes ``Open/Close/Turnon/Turnoff(target)`` hold."""
    head, target = predicate[0], predicate[1]
    opening = head in OPENING_HEADS
    parts = parts_of(obs, target)
    todo = [j for j in parts if not _holds(obs, j, opening)]
    if not todo or (opening and len(todo) < len(parts)):  # Open(fixture): one open part is enough
        return Settled()
    joint = todo[0]
    kind = part_kind(obs, joint)
    goal = OPEN_TO[kind] if opening else -PUSH_PAST[kind]

    delta = goal - float(obs["fixtures"][joint][0])
    turn = {"drawer": 0.0, "knob": delta}.get(kind)
    if turn is None:  # a door: the hand turns with it
        turn = opening_sign(obs, joint) * delta
    instance = fixture_of(obs, joint)
    top = max(float(p[2]) for name, p in obs["fixture_sites"].items() if name.startswith(f"{instance}_"))
    return HandleMove(
        joint,
        steps=max(15, int(abs(delta) * STEPS_PER_UNIT[kind])),
        path_spec=(kind, goal),
        clear_z=top + HAND_CLEARANCE,
        turn=turn,
    )


def plan_order(goals: list[Predicate], obs: dict[str, Any]) -> list[Predicate]:
    """The goals in the order the expert reaches them.

    Putting something into a region on a closed part (a drawer) first opens it; closing
    a fixture waits until everything that goes into it is in."""
    plan: list[Predicate] = []
    for predicate in goals:
        where = predicate[2] if len(predicate) > 2 else None
        if predicate[0] not in ARTICULATED_HEADS and where is not None:
            try:
                parts = parts_of(obs, where) if where not in obs.get("fixture_extents", {}) else []
            except UnknownPartError:  # not a region on a moving part
                parts = []
            closed = [
                j
                for j in parts
                if part_kind(obs, j) in ("drawer", "door")
                and obs["fixtures"][j][0] < obs["fixture_parts"][j]["open_at"][0]
            ]
            if closed and ("Open", where) not in plan:
                plan.append(("Open", where))
        plan.append(predicate)
    for close in [p for p in plan if p[0] in CLOSING_HEADS]:
        instance = fixture_of(obs, close[1])
        into = [
            k
            for k, p in enumerate(plan)
            if p[0] not in ARTICULATED_HEADS and len(p) > 2 and instance and p[2].startswith(instance + "_")
        ]
        if into and plan.index(close) < into[-1]:
            plan.remove(close)
            plan.insert(into[-1], close)  # after the last placement (its index moved down by one)
    return plan


def _holds(obs: dict[str, Any], joint: str, opening: bool) -> bool:
    q, part = obs["fixtures"][joint][0], obs["fixture_parts"][joint]
    return bool(q >= part["open_at"][0] if opening else q <= part["closed_at"][0])


def fixture_place(predicate: Predicate, obs: dict[str, Any], gap: float) -> np.ndarray | None:
    """Where to let go of the object of ``In/On(obj, <fixture>_<region>)``, or ``None``.

    On a drawer's region: over the middle of the part of the drawer that is pulled out
    (on the handle's side when other drawers' handles are over it).
    """
    obj, where = predicate[1], predicate[2]
    site = obs.get("fixture_sites", {}).get(where)
    if site is None:
        return None
    place = site.copy()
    ext = obs["object_extents"][obj]
    instance = fixture_of(obs, where)
    if instance is not None:
        joint = obs.get("fixture_regions", {}).get(where)
        if where == f"{instance}_top_side":  # toward the robot: the far side is out of reach
            room = min(obs["regions"][where][3:5]) - max(ext[0], ext[1]) - TOP_MARGIN
            toward = obs["robot_base"][:2] - place[:2]
            place[:2] += toward / np.linalg.norm(toward) * max(0.0, room)
        if joint is not None:
            out = handle_axis(obs, joint)
            reach = float(obs["fixture_parts"][joint]["handle_reach"][0])
            inner_face = obs["fixture_sites"][f"{joint}_handle"] - out * (reach + DRAWER_FRONT)
            q = float(obs["fixtures"][joint][0])
            side = np.array([-out[1], out[0], 0.0])
            lateral = 0.0
            handles = [
                p
                for name, p in obs["fixture_sites"].items()
                if name.startswith(instance + "_") and name.endswith("_handle")
            ]
            if any(h[2] > obs["fixture_sites"][f"{joint}_handle"][2] + 0.02 for h in handles):
                # Handles over this drawer: go down on its own handle's side, which is clear above.
                room = obs["regions"][where][4] - max(ext[0], ext[1]) - 0.01
                lateral = np.clip(float((inner_face - site) @ side), -room, room)
            place[:2] += out[:2] * (float((inner_face - site) @ out) - q / 2) + side[:2] * lateral
    place[2] += ext[2] + gap
    return place


def _turned(v: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _unit_and_length(v: np.ndarray) -> tuple[np.ndarray, float]:
    v = np.array([v[0], v[1], 0.0])
    length = float(np.linalg.norm(v))
    return v / length, length


def upright(ext: np.ndarray) -> bool:
    """Whether an object of half extents ``ext`` stands at least as tall as it is narrow (a
    mug, a bottle), not flat (a book, a plate)."""
    return bool(ext[2] >= min(ext[0], ext[1]))


def shelf_way_in(
    predicate: Predicate, obs: dict[str, Any], offset: np.ndarray, place: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float] | None:
    """``(place, insert, turn)`` into a shelf layer closed above (see ``PickPlace``), or ``None``.

    The hand holds the object at ``offset`` from its centre and stays ``HAND_OUT`` in front
    of the layer's opening (the wrist above it would meet the board over the layer). It
    turns a long object (a pan) to lie along the opening, its far end (the handle) angled
    ``INSERT_ANGLE`` inward, which takes its centre deeper in. The slide starts where the
    object is wholly out in front, ``INSERT_LIFT`` over its place."""
    sites = obs.get("fixture_sites", {})
    opening = sites.get(f"{predicate[2]}_opening") if len(predicate) > 2 else None
    if opening is None:
        return None
    out, depth = _unit_and_length(opening - sites[predicate[2]])
    ext = obs["object_extents"][predicate[1]]
    yaw = yaw_of(obs["objects"][predicate[1]][3:])
    turn = 0.0
    if ext[0] > ext[1] and upright(ext) and not np.any(offset[:2]):
        # An upright object held by its middle (a mug into an oven) goes in long axis first: the
        # fingers then travel across the way in and do not drag it back out as the hand leaves.
        turns = [(float(np.arctan2(a[1], a[0])) - yaw + np.pi) % (2 * np.pi) - np.pi for a in (-out, out)]
        turn = min(turns, key=abs)
    elif ext[0] > ext[1]:  # its long axis (x) along the opening
        along = np.array([-out[1], out[0], 0.0])
        along *= 1.0 if along[:2] @ [np.cos(yaw), np.sin(yaw)] > 0 else -1.0
        aim = along * np.cos(INSERT_ANGLE) - out * np.sin(INSERT_ANGLE)
        turn = (float(np.arctan2(aim[1], aim[0])) - yaw + np.pi) % (2 * np.pi) - np.pi
    c, si = np.cos(turn), np.sin(turn)
    offset = np.array([c * offset[0] - si * offset[1], si * offset[0] + c * offset[1], offset[2]])
    yaw += turn
    place = place.copy()
    across = abs(ext[0] * (np.cos(yaw) * out[0] + np.sin(yaw) * out[1])) + abs(
        ext[1] * (-np.sin(yaw) * out[0] + np.cos(yaw) * out[1])
    )  # the object's reach along out
    # The hand stays HAND_OUT in front of the opening, unless the object's centre would then
    # be out of the layer (a small object held by its middle): then the hand goes in, the
    # object's near edge IN_DEPTH past the opening.
    ahead = HAND_OUT - float(offset @ out)
    hand_in = ahead > -CENTRE_IN
    if hand_in:
        ahead = -(across + IN_DEPTH)
    place[:2] += out[:2] * (depth + ahead - float((place - sites[predicate[2]]) @ out))
    start = depth + across + INSERT_MARGIN - float((place - sites[predicate[2]]) @ out)
    if hand_in:  # the hand, wide along the fingers' travel, comes down wholly in front
        start = max(start, depth - float((place - sites[predicate[2]]) @ out) + HAND_HALF_WIDTH + INSERT_MARGIN)
    return place, np.array([*(-out[:2] * start), LOW_INSERT_LIFT if hand_in else INSERT_LIFT]), turn


def lean_way_in(
    predicate: Predicate, obs: dict[str, Any], place: np.ndarray, hang: float
) -> tuple[np.ndarray, np.ndarray, float, float, float] | None:
    """``(place, insert, turn, yaw, tilt)`` into a shelf layer whose board would meet the
    upright wrist, or ``None`` (no such layer, or the upright hand fits under the board).

    For an object held by its middle (``hang``: the tool centre's height over its bottom).
    The hand leans by ``LEAN``, the fingertips ahead on the way in and the wrist trailing
    out in front of the board, so that the object's centre gets ``LEAN_DEPTH`` past the
    opening. The object turns its long axis along the way in (the fingers close across its
    narrow side, along the opening) and slides in from wholly out in front."""
    where = predicate[2] if len(predicate) > 2 else None
    sites, regions = obs.get("fixture_sites", {}), obs.get("regions", {})
    if where is None or f"{where}_opening" not in sites or where not in regions:
        return None
    obj = predicate[1]
    ext, quat = obs["object_extents"][obj], obs["objects"][obj][3:]
    board = float(regions[where][2] + regions[where][5])  # the layer's top
    if place[2] - ext[2] + hang + INSERT_LIFT + WRIST_RISE + WRIST_CLEARANCE < board:
        return None
    out, depth = _unit_and_length(sites[f"{where}_opening"] - sites[where])
    yaw = grasp_yaw(quat, ext, yaw_of(obs["ee_quat"]) - np.pi / 2)  # the fingers' travel, across the narrow side
    # Turn the fingers' travel across the way in (the object's long axis along it), either way round:
    # the way whose lean at the grasp points away from the robot (the wrist toward it, as in a reach).
    forward = obs["objects"][obj][:2] - obs["robot_base"][:2]
    turns = [(float(np.arctan2(-a[0], a[1])) - yaw + np.pi) % (2 * np.pi) - np.pi for a in (out, -out)]
    turn = max(turns, key=lambda t: float(_turned(-out[:2], -t) @ forward))
    fingers = yaw + turn
    tilt = LEAN if np.array([-np.sin(fingers), np.cos(fingers)]) @ -out[:2] > 0 else -LEAN  # the tips lean inward
    place = place.copy()
    place[:2] = sites[where][:2] + out[:2] * (depth - LEAN_DEPTH)
    start = LEAN_DEPTH + max(ext[0], ext[1]) + LEAN_MARGIN
    return place, np.array([*(-out[:2] * start), INSERT_LIFT]), turn, yaw, tilt


def fixture_tops(obs: dict[str, Any], obj: str, where: str) -> list[float]:
    """Heights (m) that an object carried to region ``where`` of a fixture must clear: the
    fixture's top (the way there may pass over its corner), and a drawer's walls."""
    site = obs.get("fixture_sites", {}).get(where)
    if site is None:
        return []
    ext = obs["object_extents"][obj]
    clearance = FIXTURE_CLEARANCE + TILT * max(ext[0], ext[1])  # a wide object's far edge hangs lower
    if f"{where}_opening" in obs["fixture_sites"]:  # carried in from the front, not over the top
        return [float(site[2]) + clearance]
    instance = fixture_of(obs, where)
    if instance is not None:
        walls = float(site[2]) + DRAWER_WALL if where in obs.get("fixture_regions", {}) else 0.0
        return [max(walls, 2 * float(obs["fixture_extents"][instance][2])) + clearance]
    return [float(site[2]) + clearance]


def rim_side(task: TaskSpec, predicate: Predicate, obs: dict[str, Any]) -> np.ndarray:
    """Point whose side of a container's rim the fingers take: out of a drawer, a side across
    the drawer (the fingers keep clear of its front and walls); onto a fixture, the robot's
    side (the hand then stays clear of the fixture); else the hand's own side."""
    obj = predicate[1]
    drawer = drawer_holding(task, obj, obs)
    base = obs["robot_base"]
    if drawer is not None and f"{drawer}_handle_end" in obs.get("fixture_sites", {}):
        # In a drawer: a side of the rim across the drawer, the robot's side of it.
        out = handle_axis(obs, drawer)
        across = np.array([-out[1], out[0], 0.0])
        pos = obs["objects"][obj][:3]
        if across[:2] @ (base[:2] - pos[:2]) < 0:
            across = -across
        return pos + across
    if len(predicate) > 2 and predicate[2] in obs.get("fixture_sites", {}):
        return np.array([base[0], base[1], obs["ee_pos"][2]])
    return obs["ee_pos"]


def drawer_holding(task: TaskSpec, obj: str, obs: dict[str, Any]) -> str | None:
    """The joint of the drawer that ``obj`` starts in (``In(obj, <cabinet>_<region>)`` in
    ``init``), or ``None``: the fingers must keep clear of its front."""
    for p in task.init:
        if p[0] == "In" and len(p) > 2 and p[1] == obj:
            try:
                parts = parts_of(obs, p[2])
            except UnknownPartError:
                continue
            drawers = [j for j in parts if part_kind(obs, j) == "drawer"]
            if drawers:
                return drawers[0]
    return None


SIDE_RIM_GRASPS = {"chefmate_8_frypan": (-0.075 + 0.02, 0.096, 0.0105)}
"""Category -> grasp point (m) on the rim beside the handle, in the object's frame (+y side;
mirrored to -y). Taken across the wall, a pan hangs stiffly; taken across its handle it would
pivot about the fingers' axis."""


def side_rim_grasp(task: TaskSpec, predicate: Predicate, obs: dict[str, Any]) -> tuple[np.ndarray, float] | None:
    """``(offset from the object's centre (world), finger yaw)`` for a pan's side-rim grasp, or ``None``.

    Going onto a fixture, the side away from it is taken (the pan stays between the hand
    and the fixture, and the arm does not sweep over it); otherwise the side nearer the hand."""
    obj = predicate[1]
    point = SIDE_RIM_GRASPS.get(task.objects.get(obj, ""))
    if point is None:
        return None
    yaw = yaw_of(obs["objects"][obj][3:])
    c, s = np.cos(yaw), np.sin(yaw)
    sides = [np.array([c * point[0] - s * py, s * point[0] + c * py, point[2]]) for py in (point[1], -point[1])]
    target = obs["fixture_sites"].get(predicate[2]) if len(predicate) > 2 else None
    toward = obs["ee_pos"][:2] - obs["objects"][obj][:2] if target is None else obs["objects"][obj][:2] - target[:2]
    offset = max(sides, key=lambda o: float(o[:2] @ toward))
    return offset, yaw + np.pi / 2

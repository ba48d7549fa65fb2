"""Pick an object and put it down somewhere: a phase machine built on ``motion``.

Make one :class:`PickPlace` per object to move and call ``step(obs)`` once per control
step; it returns the action and advances its ``phase`` through ``approach``, ``descend``,
``close``, ``lift``, ``carry``, ``lower``, ``release``, ``retreat`` and ``done``. A grasp
that closes on nothing, or a descent that stops above the grasp point (a finger on the
object), goes back to ``approach`` (and counts in ``misses``). With
``insert`` it comes down in front of the place, slides in sideways (``insert`` phase),
lowers, lets go and backs out the same way before rising: into a shelf closed above.
"""

import numpy as np

from .gripper import CLOSED, OPEN, is_empty_grasp
from .motion import hold, move_to_target, orientation_error, topdown_quat

FINGER_REACH = 0.04
"""How far above the tool centre the finger pads grip (m): grasp tall objects below their top."""
BLOCKED_STEPS = 12
"""Steps without getting lower after which a descent counts as blocked (a missed grasp)."""
FREE_OPENING = 0.075
"""An open hand whose fingers are at least this far apart (m) touches nothing between them."""


def yaw_of(quat):
    """Heading (rad) of a body's x axis in the world xy plane."""
    w, x, y, z = quat
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def grasp_yaw(obj_quat, half_extents, current_yaw=0.0):
    """Finger-travel yaw that closes across the object's narrow side, near ``current_yaw``."""
    yaw = yaw_of(obj_quat) + (0.0 if half_extents[0] <= half_extents[1] else np.pi / 2)
    return current_yaw + (yaw - current_yaw + np.pi / 2) % np.pi - np.pi / 2  # fingers are symmetric


def grasp_height(obj_pos, half_extents):
    """Tool-centre height for a grasp: the middle, or higher on tall objects (the palm stays above their top)."""
    return float(max(obj_pos[2], obj_pos[2] + half_extents[2] - FINGER_REACH))


def rim_grasp(obj_pos, half_extents, toward, depth=0.015, inset=0.01):
    """``(grasp_offset, yaw)`` that take a round container (bowl) by its rim.

    The fingers close across the wall on the side facing ``toward`` (e.g. the hand's
    position), ``depth`` below the rim and ``inset`` inside the outer radius.
    """
    d = np.asarray(toward[:2], dtype=float) - np.asarray(obj_pos[:2], dtype=float)
    d /= max(np.linalg.norm(d), 1e-9)
    radius = max(half_extents[0], half_extents[1]) - inset
    offset = np.array([d[0] * radius, d[1] * radius, half_extents[2] - depth])
    return offset, float(np.arctan2(d[1], d[0]))


class PickPlace:
    """Moves ``obj`` so that its centre ends at ``place_pos`` (released from just above).

    Args:
        obj: instance name in ``obs["objects"]``.
        place_pos: (3,) where the object's centre should be when it is let go (m).
        carry_height: tool-centre height for transport (m).
        approach_height: tool-centre height on the way to the grasp (default ``carry_height``).
        grasp_offset: (3,) added to the grasp point (an error model or a correction).
        yaw: fixed finger-travel yaw (rad); default: across the object's narrow side.
            With ``grasp_offset`` it takes a wide object by its rim (see :func:`rim_grasp`).
        insert: ``(dx, dy, h)`` (m): the way in ends with a horizontal slide by ``(dx, dy)``
            made ``h`` above the place (clear of the shelf's floor), then it lowers. A fixed
            ``yaw`` is then kept as given: the fingers travel along ``(cos yaw, sin yaw)``
            and the hand's side toward ``-(cos yaw, sin yaw)`` goes in first.
        turn: the hand (and the held object) turns by this much (rad, + counter-clockwise
            from above) between the lift and the place.
        resume: on the first ``step``, pick up the move where ``obs`` shows it (see
            :meth:`resume`): a new program taking over a half-done move.
        stall_insert: a sideways way in that the hand cannot finish (the wrist meets the
            top of an oven or a shelf short of the end) ends where the hand stops: the
            object is set down from there.
        tilt: the hand leans by this much (rad) about the fingers' travel line throughout,
            the fingertips toward (-sin yaw, cos yaw) after the turn (tilt > 0; see
            ``motion.topdown_quat``): the wrist trails, and the hand reaches farther in
            under a board than upright. Give a fixed ``yaw`` with it.
    """

    def __init__(self, obj, place_pos, carry_height=0.25, approach_height=None, grasp_offset=(0.0, 0.0, 0.0),
                 yaw=None, insert=None, turn=0.0, resume=False, stall_insert=False, tilt=0.0):
        self.obj = obj
        self.place_pos = np.asarray(place_pos, dtype=float)
        self.carry_height = carry_height
        self.approach_height = carry_height if approach_height is None else approach_height
        self.grasp_offset = np.asarray(grasp_offset, dtype=float)
        self.fixed_yaw = yaw
        self.insert = np.zeros(3) if insert is None else np.asarray(insert, dtype=float)
        self._way_out, self._out = np.zeros(3), None
        self.turn = float(turn)
        self.phase = "approach"
        self.misses = 0
        self._timer = 0
        self._lowest = np.inf  # lowest hand height while setting down (a stalled descent lets go)
        self._yaw = None
        self._lift_xy = None  # where the lift goes straight up from
        self._resume = bool(resume)
        self.stall_insert = bool(stall_insert)
        self.tilt = float(tilt)
        self._still, self._last_ee = 0, None

    def _go(self, obs, J, target, gripper, max_step=0.015):
        turned = self.phase not in ("approach", "descend", "close", "lift")
        return move_to_target(obs["arm_ctrl"], J, obs["ee_pos"], target, gripper, max_step=max_step,
                              J_rot=obs["ee_jacobian_rot"], ee_quat=obs["ee_quat"], target_quat=self._hand(turned))

    def _hand(self, turned):
        """The hand's orientation before (or after) the turn."""
        return topdown_quat(self._yaw + (self.turn if turned else 0.0), self.tilt)

    def _arrived(self, obs, target, tol=0.01):
        return np.linalg.norm(np.asarray(target) - obs["ee_pos"]) < tol

    def spec(self):
        """The constructor arguments that rebuild this move as planned (data only)."""
        return {"obj": self.obj, "place_pos": self.place_pos, "carry_height": self.carry_height,
                "approach_height": self.approach_height, "grasp_offset": self.grasp_offset, "yaw": self.fixed_yaw,
                "insert": self.insert, "turn": self.turn, "stall_insert": self.stall_insert,
                **({"tilt": self.tilt} if self.tilt else {})}

    def resume(self, obs):
        """Set the phase from the state in ``obs``, for a move that an earlier program began.

        The object in the hand (fingers closed on about its width, the hand at it):
        ``lift``, ``carry`` at transport height, ``insert`` or ``lower`` over the place.
        The fingers closing at the grasp point: ``close``. The open hand over the grasp
        point, its fingers free: ``descend``. Otherwise ``approach``. Returns the phase.
        """
        pose, ext, ee = obs["objects"][self.obj], obs["object_extents"][self.obj], obs["ee_pos"]
        opening, closing = float(obs["gripper_opening"][0]), float(obs["gripper_ctrl"][0]) < 0.5
        grasp = np.array([pose[0], pose[1], grasp_height(pose[:3], ext)]) + self.grasp_offset
        reach = max(ext[0], ext[1]) + 0.03
        held = (closing and not is_empty_grasp(opening) and opening < 2 * max(ext[0], ext[1]) + 0.01
                and np.linalg.norm(pose[:3] - ee) < reach)
        self.phase, self._timer, self._lowest = "approach", 0, np.inf
        if held:
            self._yaw = yaw_of(obs["ee_quat"]) - np.pi / 2 - self.turn * (ee[2] > self.carry_height - 0.03)
            at_height = ee[2] > self.carry_height - 0.03
            offset = pose[:2] - self.place_pos[:2]
            way_in = float(np.hypot(*self.insert[:2]))
            progress = offset @ self.insert[:2] / way_in if way_in else -np.inf  # 0 at the end of the way in
            if way_in and np.hypot(*offset) < way_in + 0.1 and (not at_height or progress > 0.02 - way_in):
                self.phase = "insert" if progress > 0.02 - way_in else "lower"  # on the way into a shelf
            elif not at_height and np.hypot(*offset) < 0.04:
                self.phase = "lower"
            else:
                self.phase = "carry" if at_height else "lift"
                self._lift_xy = ee[:2].copy()
        elif closing and np.linalg.norm(grasp - ee) < 0.02:
            self.phase = "close"
        elif (not closing and opening > FREE_OPENING and np.linalg.norm(grasp[:2] - ee[:2]) < 0.015
              and grasp[2] - 0.02 < ee[2] < max(grasp[2] + 0.1, self.approach_height) + 0.02):
            self.phase = "descend"  # (fingers pressed apart by the object beside them: approach again)
        return self.phase

    def step(self, obs, J=None):
        J = obs["ee_jacobian"] if J is None else J
        if self._resume:
            self._resume = False
            self.resume(obs)
        pose = obs["objects"][self.obj]
        ext = obs["object_extents"][self.obj]
        ee = obs["ee_pos"]
        if self._yaw is None or self.phase == "approach":
            current = yaw_of(obs["ee_quat"]) - np.pi / 2
            if self.fixed_yaw is None:
                self._yaw = grasp_yaw(pose[3:], ext, current)
            elif self.insert.any():  # as given: the hand's -y side (its slimmer back) leads the way in
                self._yaw = self.fixed_yaw
            else:  # the fingers are symmetric: turn the shorter way
                self._yaw = current + (self.fixed_yaw - current + np.pi / 2) % np.pi - np.pi / 2
        grasp = np.array([pose[0], pose[1], grasp_height(pose[:3], ext)]) + self.grasp_offset
        above = grasp + [0, 0, max(0.1, self.approach_height - grasp[2])]
        phase = self.phase
        if phase == "approach":
            turned = np.linalg.norm(orientation_error(obs["ee_quat"], self._hand(False))) < 0.08
            if self._arrived(obs, above, 0.015) and turned:
                self.phase, self._timer, self._lowest = "descend", 0, np.inf
            return self._go(obs, J, above, OPEN)
        if phase == "descend":
            if self._arrived(obs, grasp, 0.008):
                self.phase, self._timer = "close", 0
            # a descent that stops short of the grasp point (a finger landed on the object): a miss
            self._timer = self._timer + 1 if ee[2] > self._lowest - 0.001 else 0
            self._lowest = min(self._lowest, ee[2])
            if self._timer >= BLOCKED_STEPS and ee[2] > grasp[2] + 0.01:
                self.misses += 1
                self.phase = "approach"
                return hold(obs["arm_ctrl"], OPEN)
            if np.linalg.norm(grasp[:2] - ee[:2]) > 0.008:  # line up before going lower
                return self._go(obs, J, np.array([grasp[0], grasp[1], ee[2]]), OPEN, max_step=0.01)
            return self._go(obs, J, grasp, OPEN, max_step=0.01)
        if phase == "close":
            self._timer += 1
            if self._timer >= 8:
                self.phase, self._lift_xy = "lift", ee[:2].copy()
            return self._go(obs, J, grasp, CLOSED, max_step=0.005)
        if phase == "lift":
            if is_empty_grasp(obs["gripper_opening"]):
                self.misses += 1
                self.phase = "approach"
                return hold(obs["arm_ctrl"], OPEN)
            if self._lift_xy is None:
                self._lift_xy = ee[:2].copy()
            top = np.array([*self._lift_xy, self.carry_height])  # straight up from the grasp
            if self._arrived(obs, top, 0.015):
                self.phase, self._timer = "carry", 0
            return self._go(obs, J, top, CLOSED)
        # The held object sits where the grasp put it relative to the tool centre.
        drop = self.place_pos + (ee - pose[:3])
        inside = drop + [0.0, 0.0, self.insert[2]]  # the end of the sideways way in (drop, if none)
        before = inside - [self.insert[0], self.insert[1], 0.0]  # and its start (drop, if none)
        carry_to = np.array([before[0], before[1], self.carry_height])
        if phase == "carry":
            if is_empty_grasp(obs["gripper_opening"]):
                self.misses += 1
                self.phase = "approach"
                return hold(obs["arm_ctrl"], OPEN)
            # Over the place but short of a carry height out of reach: go down from here.
            self._timer = self._timer + 1 if np.linalg.norm(carry_to[:2] - ee[:2]) < 0.015 else 0
            if self._arrived(obs, carry_to, 0.015) or (self._timer >= 15 and ee[2] > before[2] + 0.02):
                self.phase, self._timer, self._lowest = "lower", 0, np.inf
            return self._go(obs, J, carry_to, CLOSED)
        if phase == "lower" and self.insert.any() and not self._way_out.any():
            if self._arrived(obs, before, 0.01):
                self.phase = "insert"
            return self._go(obs, J, before, CLOSED, max_step=0.01)
        if phase == "insert":
            if self.stall_insert:  # the hand stopped short of the end: set the object down from here
                moved = self._last_ee is None or np.linalg.norm(ee - self._last_ee) >= 0.002
                self._still, self._last_ee = (0 if moved else self._still + 1), ee.copy()
                if self._still >= BLOCKED_STEPS:
                    self.place_pos = np.array([pose[0], pose[1], self.place_pos[2]])
                    inside = ee
            if self._arrived(obs, inside, 0.01):
                self.phase, self._timer, self._lowest = "lower", 0, np.inf
                self._way_out = -self.insert * [1.0, 1.0, 0.0]  # in: now lower as without one
            return self._go(obs, J, inside, CLOSED, max_step=0.008)
        if phase == "lower":
            # Set down short of the drop point (an uneven support): the hand stops going down; let go there.
            self._timer = self._timer + 1 if ee[2] > self._lowest - 0.002 else 0
            self._lowest = min(self._lowest, ee[2])
            near = np.linalg.norm(self.place_pos[:2] - pose[:2]) < 0.04  # the object is about where it goes
            stalled = self._timer >= 8 and near and drop[2] - ee[2] > -0.03
            if self._arrived(obs, drop, 0.01) or stalled:
                self.phase, self._timer = "release", 0
            return self._go(obs, J, drop, CLOSED, max_step=0.01)
        if phase == "release":
            self._timer += 1
            if self._timer >= 6:
                self.phase, self._out = "retreat", ee + self._way_out
            return hold(obs["arm_qpos"], OPEN)  # where the arm is: no push left over from a stalled descent
        if phase == "retreat":
            if self._out is not None and self._out[2] < self.carry_height - 0.05:  # back out the way in
                if self._arrived(obs, self._out, 0.015):
                    self._out = None
                return self._go(obs, J, ee if self._out is None else self._out, OPEN, max_step=0.01)
            up = np.array([ee[0], ee[1], self.carry_height])
            if self._arrived(obs, up, 0.02):
                self.phase = "done"
            return self._go(obs, J, up, OPEN)
        return hold(obs["arm_ctrl"], OPEN)

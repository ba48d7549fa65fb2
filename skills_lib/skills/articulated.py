"""Drawers, doors and knobs: take a handle from above and carry it along a path.

A fixture part shows two sites in ``obs["fixture_sites"]``: ``<part>_handle`` (the grasp
point) and ``<part>_handle_end`` (the handle's outer end). The fingers close across the
handle; the hand then moves the grasp point along a path and lets go. Paths:

* :func:`slide_path`: straight, e.g. a drawer pulled along ``handle_axis`` (out).
* :func:`arc_path`: around a vertical hinge, e.g. a door; the hand turns with it.
* :func:`turn_path`: the hand turns in place, e.g. a stove knob (+ is counter-clockwise
  seen from above).

Make one :class:`HandleMove` per motion and call ``step(obs)`` each control step; its
``phase`` goes ``approach``, ``descend``, ``close``, ``move``, ``release``, ``retreat``,
``done``. A grasp that closes on nothing goes back to ``approach`` (counted in ``misses``).
"""

import numpy as np

from .gripper import CLOSED, OPEN, is_empty_grasp
from .motion import hold, move_to_target, orientation_error, topdown_quat
from .pick_place import yaw_of


def handle_axis(obs, part):
    """Unit vector (3,) along which the handle of ``part`` points out (horizontal)."""
    sites = obs["fixture_sites"]
    axis = sites[f"{part}_handle_end"] - sites[f"{part}_handle"]
    axis[2] = 0.0
    return axis / np.linalg.norm(axis)


def slide_path(direction, distance):
    """Move ``distance`` (m) along ``direction``; the hand keeps its heading."""
    step = np.asarray(direction, dtype=float) * distance
    return lambda s: (s * step, 0.0)


def arc_path(grasp, hinge, angle):
    """Swing the grasp point ``angle`` (rad, + counter-clockwise from above) around ``hinge``."""
    radius = np.asarray(grasp, dtype=float) - np.asarray(hinge, dtype=float)
    radius[2] = 0.0

    def path(s):
        c, si = np.cos(s * angle), np.sin(s * angle)
        turned = np.array([c * radius[0] - si * radius[1], si * radius[0] + c * radius[1], 0.0])
        return turned - radius, s * angle

    return path


def turn_path(angle):
    """Turn the hand ``angle`` (rad, + counter-clockwise from above) without moving it."""
    return lambda s: (np.zeros(3), s * angle)


def handle_path(obs, part, kind, goal):
    """The path that carries ``part`` from its position in ``obs["fixtures"]`` to ``goal`` (m or rad).

    ``kind`` is ``"drawer"`` (a slide out along the handle), ``"door"`` (an arc around its
    hinge, opening the way it opens) or ``"knob"`` (a turn in place).
    """
    travel = goal - float(obs["fixtures"][part][0])
    if kind == "drawer":
        return slide_path(handle_axis(obs, part), travel)
    if kind == "door":
        sites = obs["fixture_sites"]
        return arc_path(sites[f"{part}_handle"], sites[f"{part}_hinge"], opening_sign(obs, part) * travel)
    if kind == "knob":
        return turn_path(travel)
    raise ValueError(f"handle_path: kind {kind!r} is not 'drawer', 'door' or 'knob'")


def opening_sign(obs, part):
    """+1 if the door of ``part`` opens counter-clockwise (seen from above), else -1."""
    sites = obs["fixture_sites"]
    radius = sites[f"{part}_handle"] - sites[f"{part}_hinge"]
    out = handle_axis(obs, part)
    return 1.0 if radius[0] * out[1] - radius[1] * out[0] > 0 else -1.0


class HandleMove:
    """Grasp the handle of ``part`` and carry it along ``path``.

    Args:
        part: fixture part, e.g. ``"wooden_cabinet_1_top_drawer"``.
        path: ``path(s) -> (offset (3,), turn (rad))`` for ``s`` from 0 to 1, relative
            to the grasp; made when the handle is taken, by ``make_path(obs)`` if given.
        steps: control steps for the whole path (speed).
        make_path: ``make_path(obs) -> path``, to plan from the state at the grasp.
        path_spec: ``(kind, goal)``: the same as data, planned at the grasp by
            :func:`handle_path` (``("drawer", 0.18)`` pulls the drawer out to 0.18 m).
        grasp_offset: (3,) added to the handle's grasp point (a correction).
        clear_z: tool-centre height (m) at which the hand travels to and from the
            handle, above the fixture (default: 0.1 m over the handle).
        turn: the hand's expected turn along the path (rad); of the two ways to take
            the handle (the fingers are symmetric), the one whose halfway heading is
            nearer the hand's present heading is used, so the wrist turns the least.
        resume: on the first ``step``, pick up the move where ``obs`` shows it (see
            :meth:`resume`): a new program taking over a half-done move.
    """

    def __init__(self, part, path=None, steps=60, make_path=None, clear_z=None, turn=0.0, resume=False,
                 path_spec=None, grasp_offset=(0.0, 0.0, 0.0)):
        self.part = part
        self.clear_z = clear_z
        self.turn = turn
        self.path = path
        self.make_path = make_path
        self.path_spec = None if path_spec is None else (str(path_spec[0]), float(path_spec[1]))
        self.grasp_offset = np.asarray(grasp_offset, dtype=float)
        self._lowest = np.inf
        self.steps = steps
        self.phase = "approach"
        self.misses = 0
        self._timer = 0
        self._s = 0.0
        self._grasp = None
        self._grasp_yaw = None
        self._yaw = None
        self._top = None
        self._resume = bool(resume)

    def _go(self, obs, target, gripper, yaw=None, max_step=0.015):
        quat = topdown_quat(self._yaw if yaw is None else yaw)
        return move_to_target(obs["arm_ctrl"], obs["ee_jacobian"], obs["ee_pos"], target, gripper,
                              max_step=max_step, J_rot=obs["ee_jacobian_rot"], ee_quat=obs["ee_quat"],
                              target_quat=quat, max_turn=0.06)

    def _near(self, obs, target, tol):
        return np.linalg.norm(np.asarray(target) - obs["ee_pos"]) < tol

    def spec(self):
        """The constructor arguments that rebuild this move (data only: a ``path_spec``, no callables)."""
        if self.path is not None or self.make_path is not None:
            raise ValueError(f"HandleMove({self.part!r}) has a path function; only a path_spec is data")
        return {"part": self.part, "steps": self.steps, "clear_z": self.clear_z, "turn": self.turn,
                "path_spec": self.path_spec, "grasp_offset": self.grasp_offset}

    def resume(self, obs):
        """Set the phase from the state in ``obs``, for a move that an earlier program began.

        The closed hand on the handle (mid-path, say): ``close`` again at the hand's
        heading, then the path is planned from where the part is now. The open hand over
        the handle, below the travel height: ``descend``. Otherwise ``approach``. Returns
        the phase.
        """
        handle, ee = obs["fixture_sites"][f"{self.part}_handle"], obs["ee_pos"]
        closing = float(obs["gripper_ctrl"][0]) < 0.5
        self.phase, self._timer = "approach", 0
        if closing and not is_empty_grasp(obs["gripper_opening"]) and self._near(obs, handle, 0.03):
            self._yaw = yaw_of(obs["ee_quat"]) - np.pi / 2
            self.phase = "close"
        elif not closing and np.hypot(*(ee[:2] - handle[:2])) < 0.03 and handle[2] < ee[2] < max(
                handle[2] + 0.1, self.clear_z or 0.0) + 0.02:
            self._yaw = yaw_of(obs["ee_quat"]) - np.pi / 2
            self.phase = "descend"
        return self.phase

    def step(self, obs):
        if self._resume:
            self._resume = False
            self.resume(obs)
        handle = obs["fixture_sites"][f"{self.part}_handle"]
        ee = obs["ee_pos"]
        handle = handle + self.grasp_offset
        if self.phase == "approach":
            axis = handle_axis(obs, self.part)
            across = np.arctan2(axis[1], axis[0]) + np.pi / 2  # close the fingers across the handle
            current = yaw_of(obs["ee_quat"]) - np.pi / 2
            mid = across + self.turn / 2  # the fingers are symmetric: pick the half turn nearer the hand
            self._yaw = current + (mid - current + np.pi / 2) % np.pi - np.pi / 2 - self.turn / 2
            clear = max(handle[2] + 0.1, self.clear_z or 0.0)
            above = np.array([handle[0], handle[1], clear])
            if np.linalg.norm(above[:2] - ee[:2]) > 0.03 and ee[2] < clear - 0.02:  # up first, then over
                return self._go(obs, np.array([ee[0], ee[1], clear]), OPEN)
            turned = np.linalg.norm(orientation_error(obs["ee_quat"], topdown_quat(self._yaw))) < 0.08
            if self._near(obs, above, 0.015) and turned:
                self.phase, self._timer, self._lowest = "descend", 0, np.inf
            return self._go(obs, above, OPEN)
        if self.phase == "descend":
            if self._near(obs, handle, 0.006):
                self.phase, self._timer = "close", 0
            # a descent that stops above the handle (the hand on the fixture): a miss
            self._timer = self._timer + 1 if ee[2] > self._lowest - 0.001 else 0
            self._lowest = min(self._lowest, ee[2])
            if self.phase == "descend" and self._timer >= 12 and ee[2] > handle[2] + 0.01:
                self.misses += 1
                self.phase = "approach"
                return hold(obs["arm_ctrl"], OPEN)
            if np.linalg.norm(handle[:2] - ee[:2]) > 0.006:  # straight down onto the handle
                return self._go(obs, np.array([handle[0], handle[1], ee[2]]), OPEN, max_step=0.01)
            return self._go(obs, handle, OPEN, max_step=0.01)
        if self.phase == "close":
            self._timer += 1
            if self._timer >= 8:
                if is_empty_grasp(obs["gripper_opening"]):
                    self.misses += 1
                    self.phase = "approach"
                    return hold(obs["arm_ctrl"], OPEN)
                self.phase, self._s, self._grasp, self._timer = "move", 0.0, ee.copy(), 0
                self._grasp_yaw = self._yaw
                if self.path_spec is not None:
                    self.path = handle_path(obs, self.part, *self.path_spec)
                elif self.make_path is not None:
                    self.path = self.make_path(obs)
            return self._go(obs, handle, CLOSED, max_step=0.005)
        if self.phase == "move":
            self._s = min(1.0, self._s + 1.0 / self.steps)
            offset, turn = self.path(self._s)
            if self._s >= 1.0:
                self._timer += 1
                if self._timer >= 10:  # let the part settle before letting go
                    self.phase, self._timer = "release", 0
            return self._go(obs, self._grasp + offset, CLOSED, yaw=self._grasp_yaw + turn, max_step=0.03)
        if self.phase == "release":
            self._timer += 1
            if self._timer >= 6:
                self.phase = "retreat"
                self._top = np.array([ee[0], ee[1], max(ee[2] + 0.1, self.clear_z or 0.0)])
            return hold(obs["arm_qpos"], OPEN)  # where the arm is: the grip's push does not spring the part back
        if self.phase == "retreat":
            if self._near(obs, self._top, 0.02):
                self.phase = "done"
            return self._go(obs, self._top, OPEN, yaw=yaw_of(obs["ee_quat"]) - np.pi / 2)
        return hold(obs["arm_ctrl"], OPEN)

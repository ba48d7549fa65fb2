"""Push: slide a flat object (a plate) over the table to a place.

Used for goals whose object is too low to be taken by its rim (``push the plate to the
front of the stove``): the closed fingers come down behind the object, on the side away
from the place, and push it there along a straight line, re-aiming every step at the line
from the object's centre to the place.
"""

import numpy as np

from .gripper import CLOSED
from .motion import move_to_target, topdown_quat

PUSH_HEIGHT = 0.02
"""Tool-centre height (m) while pushing: the fingertips meet a plate's rim."""
STAND_OFF = 0.03
"""Gap (m) between the fingers and the object's edge before the push starts."""
BITE = 0.02
"""How far (m) into the object the hand aims while pushing: it keeps contact."""
DONE_WITHIN = 0.02
"""Distance (m) from the place at which the push stops."""


class Push:
    """A phase machine: ``approach``, ``descend``, ``push``, ``back``, ``retreat``, ``done``.

    Args:
        obj: instance name in ``obs["objects"]``.
        place_xy: (2,) where the object's centre should end (world, m).
        radius: the object's half width (m) along the push.
        clear_z: tool-centre height (m) for the moves to and from the push.
        resume: on the first ``step``, go on pushing if the hand is already low behind the
            object (a new program taking over a push); otherwise start from the approach.
    """

    misses = 0

    def __init__(self, obj, place_xy, radius, clear_z=0.2, resume=False):
        self.obj = obj
        self.place = np.asarray(place_xy, dtype=float)[:2]
        self.radius = float(radius)
        self.clear_z = float(clear_z)
        self.phase = "approach"
        self._yaw = None
        self._back = None
        self._resume = bool(resume)

    def spec(self):
        """The constructor arguments that rebuild this push (data only)."""
        return {"obj": self.obj, "place_xy": self.place, "radius": self.radius, "clear_z": self.clear_z}

    def _direction(self, obs):
        d = self.place - obs["objects"][self.obj][:2]
        return d / max(np.linalg.norm(d), 1e-9)

    def _go(self, obs, target, max_step=0.015):
        return move_to_target(obs["arm_ctrl"], obs["ee_jacobian"], obs["ee_pos"], target, CLOSED, max_step=max_step,
                              J_rot=obs["ee_jacobian_rot"], ee_quat=obs["ee_quat"], target_quat=topdown_quat(self._yaw))

    def step(self, obs):
        pos = obs["objects"][self.obj][:2]
        ee = obs["ee_pos"]
        if self._yaw is None:  # the fingers side by side across the push: a wide, stiff pusher
            u = self._direction(obs)
            self._yaw = float(np.arctan2(u[0], -u[1]))
            self._start = pos - u * (self.radius + STAND_OFF)
            self._u = u
        if self._resume:
            self._resume = False
            behind = float((pos - ee[:2]) @ self._u)  # > 0: the hand is on the far side from the place
            if ee[2] < PUSH_HEIGHT + 0.03 and 0 < behind < self.radius + 2 * STAND_OFF:
                self.phase = "push"
        if self.phase == "approach":
            above = np.array([*self._start, self.clear_z])
            if np.linalg.norm(above - ee) < 0.015:
                self.phase = "descend"
            return self._go(obs, above)
        if self.phase == "descend":
            low = np.array([*self._start, PUSH_HEIGHT])
            if np.linalg.norm(low - ee) < 0.008:
                self.phase = "push"
            return self._go(obs, low, max_step=0.01)
        if self.phase == "push":
            u = self._u
            left = float((self.place - pos) @ u)
            if left < DONE_WITHIN:
                self.phase, self._back = "back", ee - np.array([*u, 0.0]) * 0.03
                return self._go(obs, ee, max_step=0.005)
            # Along the line from the start to the place; the hand shifts sideways to keep
            # behind the object's centre, and slows near the end (the object slides on).
            side = np.array([-u[1], u[0]])
            target = pos - u * (self.radius - BITE) + side * 0.5 * float((self.place - pos) @ side)
            return self._go(obs, np.array([*target, PUSH_HEIGHT]), max_step=float(np.clip(0.08 * left, 0.002, 0.006)))
        if self.phase == "back":
            if np.linalg.norm(self._back - ee) < 0.01:
                self.phase = "retreat"
            return self._go(obs, self._back, max_step=0.01)
        if self.phase == "retreat":
            up = np.array([ee[0], ee[1], self.clear_z])
            if np.linalg.norm(up - ee) < 0.02:
                self.phase = "done"
            return self._go(obs, up)
        return self._go(obs, ee)

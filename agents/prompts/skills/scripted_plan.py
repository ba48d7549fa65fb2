"""Run a list of phase machines (objects with .phase and .step(obs)) in order."""
import numpy as np

from .gripper import CLOSED, OPEN
from .motion import hold, move_to_target


class LetGo:
    """Open the hand where it is (on a handle, say), then back straight up by ``rise`` (m)."""

    def __init__(self, rise=0.08, steps=6):
        self.rise, self.steps = rise, steps
        self.phase, self._t, self._top = "release", 0, None

    def step(self, obs):
        if self.phase == "release":
            self._t += 1
            if self._t >= self.steps:
                self.phase, self._top = "retreat", obs["ee_pos"] + np.array([0.0, 0.0, self.rise])
            return hold(obs["arm_qpos"], OPEN)
        if self.phase == "retreat":
            if np.linalg.norm(self._top - obs["ee_pos"]) < 0.02:
                self.phase = "done"
            return move_to_target(obs["arm_ctrl"], obs["ee_jacobian"], obs["ee_pos"], self._top, OPEN)
        return hold(obs["arm_ctrl"], OPEN)


def run_plan(plan, state, obs, J, grip=CLOSED):
    """Step the first unfinished machine; hold closed after a missed grasp (wait for a replan).

    ``grip`` is the closing command while lifting (0: full force).
    """
    while state["i"] < len(plan):
        machine = plan[state["i"]]
        if getattr(machine, "misses", 0) > 0:
            if not state.get("reported"):  # say it once: the next replan reads it
                state["reported"] = True
                print(f"missed {getattr(machine, 'obj', getattr(machine, 'part', '?'))} at step {obs['step']}: "
                      f"hand at {[round(float(v), 3) for v in obs['ee_pos']]}, opening "
                      f"{float(obs['gripper_opening'][0]):.3f}; holding for a replan")
            return hold(obs["arm_ctrl"], CLOSED)
        if machine.phase != "done":
            action = machine.step(obs)
            if grip > CLOSED and machine.phase == "lift":
                action[7] = max(action[7], grip)
            return action
        state["i"] += 1
    return hold(obs["arm_ctrl"], OPEN)

"""Lift what the closed hand holds straight up to 25 cm, keeping the hand's orientation (dict action)."""
import numpy as np
from skills.gripper import CLOSED
from skills.motion import move_to_target

START = {}


def control(obs, J):
    if "quat" not in START:
        START["xy"], START["quat"] = obs["ee_pos"][:2].copy(), obs["ee_quat"].copy()
    target = np.array([START["xy"][0], START["xy"][1], 0.25])
    action = move_to_target(obs["arm_ctrl"], J, obs["ee_pos"], target, CLOSED, max_step=0.01,
                            J_rot=obs["ee_jacobian_rot"], ee_quat=obs["ee_quat"], target_quat=START["quat"])
    return {**{f"joint{i + 1}": q for i, q in enumerate(action[:7])}, "gripper": CLOSED}

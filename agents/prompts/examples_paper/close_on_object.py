"""Close the gripper on the object while holding the hand still (only the grasp phase: a prior block has descended)."""
from skills.gripper import CLOSED
from skills.motion import move_to_target

HOLD = {}  # module-level state survives the block's K calls


def control(obs, J):
    if "pos" not in HOLD:
        HOLD["pos"] = obs["ee_pos"].copy()  # the target is where the hand is now: no motion, no null-space pull
    return move_to_target(obs["arm_ctrl"], J, obs["ee_pos"], HOLD["pos"], CLOSED, lam=0.02, max_step=0.05,
                          null_gain=0.0, dq_cap=0.05)

"""Close the gripper on the object while holding the hand still (module state keeps the pose)."""
from skills.gripper import CLOSED
from skills.motion import hold

HOLD = {}  # module-level state survives the block's K calls


def control(obs, J):
    if "q" not in HOLD:
        HOLD["q"] = obs["arm_ctrl"].copy()  # freeze the targets of the first call
    return hold(HOLD["q"], CLOSED)

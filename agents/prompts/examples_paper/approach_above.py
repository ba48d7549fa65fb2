"""Move the open hand 10 cm above the object (only this phase: the next block descends)."""
from skills.gripper import OPEN
from skills.motion import move_to_target

OBJ = "alphabet_soup_1"  # an instance name from obs["objects"]


def control(obs, J):
    pose, ext = obs["objects"][OBJ], obs["object_extents"][OBJ]
    target = pose[:3] + [0.0, 0.0, ext[2] + 0.10]
    return move_to_target(obs["arm_ctrl"], J, obs["ee_pos"], target, OPEN, lam=0.02, max_step=0.015,
                          null_gain=0.0, dq_cap=0.05)

"""Move the open hand 10 cm above an object, pointing straight down, fingers across its narrow side."""
import numpy as np
from skills.motion import move_to_target, topdown_quat
from skills.pick_place import grasp_yaw, yaw_of

OBJ = "alphabet_soup_1"  # an instance name from obs["objects"]


def control(obs, J):
    pose, ext = obs["objects"][OBJ], obs["object_extents"][OBJ]
    yaw = grasp_yaw(pose[3:], ext, yaw_of(obs["ee_quat"]) - np.pi / 2)
    target = pose[:3] + [0.0, 0.0, ext[2] + 0.10]
    return move_to_target(obs["arm_ctrl"], J, obs["ee_pos"], target, gripper=1.0, max_step=0.015,
                          J_rot=obs["ee_jacobian_rot"], ee_quat=obs["ee_quat"], target_quat=topdown_quat(yaw))

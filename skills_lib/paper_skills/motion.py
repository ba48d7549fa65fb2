"""One damped-least-squares (DLS) step of the hand toward a Cartesian point.

The paper's seed helper: translational only. ``J`` is the 3x7 Jacobian of
``obs["ee_pos"]``; nothing here turns the hand, so a long move lets it tilt and turn a
little. Pass ``obs["arm_ctrl"]`` (the servo targets) as ``arm_q``: stepping from the
targets, not from the measured joints, keeps the servo lag small.
"""

import numpy as np


def move_to_target(arm_q, J, ee_pos, target, gripper, lam=0.02, max_step=0.05, null_gain=0.0, dq_cap=0.05,
                   rest_q=None):
    """One DLS step of ``ee_pos`` toward ``target``; returns the 8-vector action.

    Args:
        arm_q: (7,) joint positions to step from (use ``obs["arm_ctrl"]``).
        J: (3, 7) translational Jacobian of the end effector.
        ee_pos: (3,) end effector now; target: (3,) where it should go (m, world).
        gripper: gripper command, 1.0 open .. 0.0 closed.
        lam: damping of the least-squares solve (larger: smoother near singularities).
        max_step: longest Cartesian step per call (m).
        null_gain: pull toward ``rest_q`` in the Jacobian's null space (0 to 1; 0: none).
        dq_cap: largest joint change per call (rad).
        rest_q: (7,) posture for the null-space pull (with ``null_gain`` > 0).
    Returns:
        (8,) array: seven absolute joint targets (rad) and the gripper command.
    """
    arm_q = np.asarray(arm_q, dtype=float)
    error = np.asarray(target, dtype=float) - np.asarray(ee_pos, dtype=float)
    dist = np.linalg.norm(error)
    if dist > max_step:
        error *= max_step / dist
    jac = np.asarray(J, dtype=float)
    pinv = jac.T @ np.linalg.inv(jac @ jac.T + lam**2 * np.eye(3))
    dq = pinv @ error
    if null_gain and rest_q is not None:
        dq += (np.eye(7) - pinv @ jac) @ (null_gain * (np.asarray(rest_q, dtype=float) - arm_q))
    dq = np.clip(dq, -dq_cap, dq_cap)
    return np.append(arm_q + dq, float(gripper))

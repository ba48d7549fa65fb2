"""Cartesian motion by damped least squares (DLS) on the arm Jacobian.

Pass ``obs["arm_ctrl"]`` (the servo targets) as ``arm_q``: stepping from the targets,
not from the measured joints, keeps the servo lag small. Quaternions are (w, x, y, z).
"""

import numpy as np


def quat_multiply(a, b):
    """Hamilton product a * b of two (w, x, y, z) quaternions."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def orientation_error(current_quat, target_quat):
    """Rotation vector (rad, world frame) that turns ``current_quat`` into ``target_quat``."""
    cw, cx, cy, cz = current_quat
    err = quat_multiply(target_quat, np.array([cw, -cx, -cy, -cz]))
    if err[0] < 0:
        err = -err
    sin_half = np.linalg.norm(err[1:])
    if sin_half < 1e-9:
        return np.zeros(3)
    angle = 2.0 * np.arctan2(sin_half, err[0])
    return err[1:] / sin_half * angle


def topdown_quat(yaw, tilt=0.0):
    """Hand orientation pointing straight down with the fingers' travel at ``yaw`` (rad).

    ``yaw`` is the world angle of the line along which the fingers close; the fingers
    close across an object whose narrow side lies along that line. ``tilt`` (rad) leans
    the hand about that line: the fingertips point down and toward (-sin yaw, cos yaw)
    (tilt > 0), the wrist away from them.
    """
    half = (yaw + np.pi / 2) / 2  # a half turn about x, then a turn about the vertical
    down = np.array([0.0, np.cos(half), np.sin(half), 0.0])
    if not tilt:
        return down
    s = np.sin(tilt / 2)
    return quat_multiply(np.array([np.cos(tilt / 2), s * np.cos(yaw), s * np.sin(yaw), 0.0]), down)


def move_to_target(arm_q, J, ee_pos, target, gripper=1.0, lam=0.05, max_step=0.02, null_gain=0.0,
                   dq_cap=0.1, *, J_rot=None, ee_quat=None, target_quat=None, rest_q=None, max_turn=0.1):
    """One DLS step of the tool centre toward ``target``; returns the 8-vector action.

    Args:
        arm_q: (7,) joint positions to step from (use ``obs["arm_ctrl"]``).
        J: (3, 7) translational Jacobian ``obs["ee_jacobian"]``.
        ee_pos: (3,) tool centre now; target: (3,) where it should go (m).
        gripper: gripper command, 1 open .. 0 closed.
        lam: damping of the least-squares solve (larger: smoother near singularities).
        max_step: longest Cartesian step per call (m); 0.02 m per 0.05 s step is 0.4 m/s.
        null_gain: pull toward ``rest_q`` in the Jacobian's null space (0 to 1).
        dq_cap: largest joint change per call (rad).
        J_rot, ee_quat, target_quat: with all three, the hand also turns toward
            ``target_quat`` (at most ``max_turn`` rad per call): a 6-D task that keeps the
            hand upright, which the 3x7 ``J`` alone cannot.
    Returns:
        (8,) array: seven joint targets and the gripper command.
    """
    arm_q = np.asarray(arm_q, dtype=float)
    error = np.asarray(target, dtype=float) - np.asarray(ee_pos, dtype=float)
    dist = np.linalg.norm(error)
    if dist > max_step:
        error *= max_step / dist
    jac = np.asarray(J, dtype=float)
    if J_rot is not None and ee_quat is not None and target_quat is not None:
        turn = orientation_error(ee_quat, target_quat)
        angle = np.linalg.norm(turn)
        if angle > max_turn:
            turn *= max_turn / angle
        jac = np.vstack([jac, np.asarray(J_rot, dtype=float)])
        error = np.concatenate([error, turn])
    jjt = jac @ jac.T + lam**2 * np.eye(jac.shape[0])
    pinv = jac.T @ np.linalg.inv(jjt)
    dq = pinv @ error
    if null_gain and rest_q is not None:
        dq += (np.eye(7) - pinv @ jac) @ (null_gain * (np.asarray(rest_q, dtype=float) - arm_q))
    dq = np.clip(dq, -dq_cap, dq_cap)
    return np.append(arm_q + dq, float(gripper))


def hold(arm_q, gripper=1.0):
    """Keep the arm where it is: the action that holds ``arm_q`` with ``gripper``."""
    return np.append(np.asarray(arm_q, dtype=float), float(gripper))

"""The Panda's rotational Jacobian from its joint angles (modified DH, Block A's table).

Written by the scripted coder under the paper protocol, whose observation has only the
3x7 translational ``J``: with the rotational rows the hand can hold its orientation.
"""
import numpy as np

A = (0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088)
D = (0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0)
ALPHA = (0.0, -np.pi / 2, np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, np.pi / 2)
OFFSET = (0.0, 0.0, 0.0, 0.0, 0.0, np.pi / 2, 0.0)
"""This model's joint zeros against the standard table (joint 6)."""


def rotational_jacobian(arm_q):
    """(3, 7): the world axis of each joint, i.e. the hand's angular velocity per joint velocity."""
    rot = np.eye(3)
    axes = []
    for a, alpha, theta in zip(A, ALPHA, np.asarray(arm_q, dtype=float) + OFFSET):
        ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
        rot = rot @ np.array([[ct, -st, 0.0], [st * ca, ct * ca, -sa], [st * sa, ct * sa, ca]])
        axes.append(rot[:, 2])
    return np.array(axes).T

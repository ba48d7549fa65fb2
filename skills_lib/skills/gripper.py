"""Gripper commands and what the fingers' opening says about a grasp."""

OPEN = 1.0
CLOSED = 0.0
EMPTY_OPENING = 0.004
"""Opening (m) below which closed fingers hold nothing: the grasp missed."""


def is_empty_grasp(gripper_opening):
    """True when the closed fingers met each other, i.e. nothing is between them."""
    return float(gripper_opening[0] if hasattr(gripper_opening, "__len__") else gripper_opening) < EMPTY_OPENING


def closes_on(object_width, gripper_opening, tolerance=0.012):
    """True when the fingers stopped at about ``object_width`` (m): the object is held."""
    opening = float(gripper_opening[0] if hasattr(gripper_opening, "__len__") else gripper_opening)
    return abs(opening - object_width) < tolerance

"""Gripper commands: the last number of an action."""

OPEN = 1.0
CLOSED = 0.0

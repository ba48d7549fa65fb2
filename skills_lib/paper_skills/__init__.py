"""The paper protocol's seed modules (``move_to_target`` and the gripper constants).

They are not a package of their own: :mod:`agents.protocols` lays them out as the
``skills`` package that control code imports under ``protocol="paper"``.
"""

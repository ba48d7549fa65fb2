"""Numeric summaries of the observation for the prompt: state, delta and compact actions.

Everything here is computed from the observation dict it is given (the caller decides
which: the prompt passes the protocol's view of ``obs``, what a model may know), rounded
to 0.1 mm / 1 mrad, as plain JSON-ready dicts.
"""

from __future__ import annotations

from typing import Any

import numpy as np

DIGITS = 4
MOVED = 0.002
"""Objects that moved less than this (m) since the last replan are left out of the delta."""
ACTION_ROWS = 8


def _r(x, digits: int = DIGITS) -> list[float] | float:
    arr = np.round(np.asarray(x, dtype=float), digits)
    return arr.tolist() if arr.ndim else float(arr)


def bottom_z(pose: np.ndarray, half_extents: np.ndarray) -> float:
    """Height of the lowest corner of an object's box, tilted by its quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in pose[3:7])
    row = np.array([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)])  # world z of each box axis
    return float(pose[2] - np.abs(row) @ np.asarray(half_extents, dtype=float))


def numeric_summary(
    obs: dict[str, Any], step: int, gripper_command: float, success: bool, predicates: dict[str, bool] | None = None
) -> dict[str, Any]:
    """EE pose, joints, gripper, object poses (with the hand's distance to each), goal status."""
    ee = np.asarray(obs["ee_pos"])
    objects = {}
    for name, pose in obs.get("objects", {}).items():  # none under vision perception
        ext = obs["object_extents"][name]
        objects[name] = {
            "pos": _r(pose[:3]),
            "quat_wxyz": _r(pose[3:], 3),
            "half_extents": _r(ext),
            "bottom_z": _r(bottom_z(pose, ext)),
            "ee_distance": _r(np.linalg.norm(pose[:3] - ee)),
        }
    return {
        "step": int(step),
        "ee_pos": _r(ee),
        "ee_quat_wxyz": _r(obs["ee_quat"], 3),
        "arm_qpos": _r(obs["arm_qpos"], 3),
        "arm_ctrl": _r(obs["arm_ctrl"], 3),
        "gripper_opening": _r(obs["gripper_opening"][0]),
        "gripper_command": _r(gripper_command, 2),
        "goal_satisfied": bool(success),
        **({"goal_predicates": {k: bool(v) for k, v in predicates.items()}} if predicates else {}),
        "objects": objects,
        **({"fixtures": {k: _r(v[0]) for k, v in obs["fixtures"].items()}} if obs.get("fixtures") else {}),
        **({"fixture_sites": {k: _r(v) for k, v in obs["fixture_sites"].items()}} if obs.get("fixture_sites") else {}),
        **(
            {
                "regions": {
                    k: {"centre": _r(v[:3]), "half_size": _r(v[3:6]), "quat_wxyz": _r(v[6:10], 3)}
                    for k, v in obs["regions"].items()
                }
            }
            if obs.get("regions")
            else {}
        ),
        **fixture_geometry(obs),
    }


def fixture_geometry(obs: dict[str, Any]) -> dict[str, Any]:
    """The observation's constant geometry (robot base, fixtures' extents, moving parts and the
    regions that ride on them) as JSON; none of it under vision perception."""
    out: dict[str, Any] = {}
    if "robot_base" in obs:
        out["robot_base"] = _r(obs["robot_base"])
    if obs.get("fixture_extents"):
        out["fixture_extents"] = {k: _r(v) for k, v in obs["fixture_extents"].items()}
    if obs.get("fixture_parts"):
        out["fixture_parts"] = {
            joint: {
                "kind": str(part["kind"]),
                "range": _r(part["range"]),
                **{key: _r(part[key][0]) for key in ("open_at", "closed_at", "handle_reach")},
            }
            for joint, part in obs["fixture_parts"].items()
        }
    if obs.get("fixture_regions"):
        out["fixture_regions"] = {k: str(v) for k, v in obs["fixture_regions"].items()}
    return out


def state_delta(before: dict[str, Any] | None, now: dict[str, Any]) -> dict[str, Any]:
    """What changed between two :func:`numeric_summary` results."""
    if before is None:
        return {"note": "first replan of the episode"}
    moved = {}
    for name, obj in now["objects"].items():
        if name in before.get("objects", {}):
            d = np.subtract(obj["pos"], before["objects"][name]["pos"])
            if np.linalg.norm(d) >= MOVED:
                moved[name] = _r(d)
    return {
        "steps": now["step"] - before["step"],
        "ee_moved": _r(np.subtract(now["ee_pos"], before["ee_pos"])),
        "gripper_opening_change": _r(now["gripper_opening"] - before["gripper_opening"]),
        "objects_moved": moved,
        **(
            {
                "fixtures_moved": {
                    k: _r(v - before["fixtures"].get(k, v))
                    for k, v in now["fixtures"].items()
                    if abs(v - before["fixtures"].get(k, v)) >= MOVED
                }
            }
            if "fixtures" in now
            else {}
        ),
    }


def compact_actions(
    actions: np.ndarray, start_step: int, fallback_from: int | None = None, hand: np.ndarray | None = None
) -> str:
    """At most ``ACTION_ROWS`` rows of a block's (n, 8) actions, gripper changes and fallback.

    ``hand`` (n, 4): the tool centre and the gripper opening at each step, shown beside
    each row (the hand's path through the block).
    """
    actions = np.asarray(actions, dtype=float).reshape(-1, 8)
    n = len(actions)
    if n == 0:
        return "no actions"
    path = None if hand is None or len(hand) != n else np.asarray(hand, dtype=float).reshape(n, 4)
    idx = sorted(set(np.linspace(0, n - 1, min(n, ACTION_ROWS)).round().astype(int).tolist()))
    rows = []
    for i in idx:  # joint targets on the first and last rows (all rows without a hand path)
        joints = path is None or i in (idx[0], idx[-1])
        row = f"{start_step + i:4d} g={actions[i, 7]:.2f}"
        if path is not None:
            row += f" tcp [{','.join(f'{v:.3f}' for v in path[i, :3])}] open {path[i, 3]:.3f}"
        if joints:
            row += f" q [{','.join(f'{q:.2f}' for q in actions[i, :7])}]"
        rows.append(row)
    grip = actions[:, 7]
    changes = [start_step + i for i in range(1, n) if abs(grip[i] - grip[i - 1]) > 0.05]
    what = (
        "step g=gripper command"
        + (" tcp=tool centre (m) open=gripper opening (m)" if path is not None else "")
        + " q=joint1..joint7 targets"
    )
    lines = [f"{n} actions, {len(idx)} shown evenly spaced ({what}):", *rows]
    lines.append(f"gripper command changed at steps {changes}" if changes else "gripper command constant")
    if fallback_from is not None:
        lines.append(f"hold-position fallback from step {fallback_from} to the end of the block")
    return "\n".join(lines)

"""Within-episode recovery from failed grasps (paper section 4.5), read from an episode trace.

The trace has one record per block boundary (``agents.logs``): the gripper command and
opening, and per object its distance to the hand, whether it is lifted, and how far it
rose since reset. A boundary is a *failed grasp* of a target object when

* the hand is at the object: end-effector to object distance < ``AT_OBJECT`` (0.13 m),
* the gripper is closed (command < 0.5), and
* the object is still on its surface: not lifted and risen less than ``RISE`` (2 cm).

The episode *recovers* when a later boundary shows that object lifted (held clear of its
support, or risen by ``RISE`` or more); the lag is counted in replans.
"""

from __future__ import annotations

from typing import Any

AT_OBJECT = 0.13
RISE = 0.02


def pick_targets(goal: list[list[str]] | tuple, objects: dict[str, Any]) -> list[str]:
    """Objects a pick-and-place goal moves (first argument of each In/On), in goal order."""
    return list(dict.fromkeys(p[1] for p in goal if p[0] in ("In", "On") and p[1] in objects))


def _is_lifted(facts: dict[str, Any]) -> bool:
    return bool(facts.get("lifted")) or float(facts.get("rise", 0.0)) >= RISE


def is_failed_grasp(record: dict[str, Any], obj: str) -> bool:
    facts = record["objects"].get(obj)
    if facts is None:
        return False
    closed = float(record.get("gripper_command", 1.0)) < 0.5
    return closed and float(facts["ee_distance"]) < AT_OBJECT and not _is_lifted(facts)


def analyze(trace: list[dict[str, Any]], targets: list[str]) -> dict[str, Any]:
    """``{"failed_grasps", "recovered", "replans_to_recover"}`` of one episode.

    ``failed_grasps`` counts boundaries that show a failed grasp; ``replans_to_recover``
    is the number of replans from the first miss to the first later lift.
    """
    boundaries = [r for r in trace if "objects" in r]
    failed, first_miss, lag = 0, None, None
    for i, record in enumerate(boundaries):
        for obj in targets:
            if is_failed_grasp(record, obj):
                failed += 1
                if first_miss is None:
                    first_miss = (i, obj)
        if first_miss is not None and lag is None and i > first_miss[0]:
            if _is_lifted(record["objects"][first_miss[1]]):
                lag = i - first_miss[0]
    return {"failed_grasps": failed, "recovered": lag is not None, "replans_to_recover": lag}

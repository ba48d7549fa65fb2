"""Within-episode recovery from failed grasps (paper section 4.5), read from an episode trace.

The trace has one :class:`agents.trace.BoundaryRecord` per block boundary: the gripper
command and opening, and per object (:class:`agents.trace.ObjectFacts`) its distance to the
hand, whether it is lifted, and how far it rose since reset. A boundary is a *failed grasp*
of a target object when

* the hand is at the object: end-effector to object distance < ``FAILED_GRASP_DISTANCE`` (0.13 m,
  :data:`agents.trace.FAILED_GRASP_DISTANCE`),
* the gripper is closed (command < 0.5), and
* the object is still on its surface: not lifted and risen less than ``RISE`` (2 cm).

The episode *recovers* when a later boundary shows that object lifted (held clear of its
support, or risen by ``RISE`` or more); the lag is counted in replans.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from agents.trace import FAILED_GRASP_DISTANCE, BoundaryRecord, ObjectFacts

RISE = 0.02


def pick_targets(goal: list[list[str]] | tuple, objects: dict[str, Any]) -> list[str]:
    """Objects a pick-and-place goal moves (first argument of each In/On), in goal order."""
    return list(dict.fromkeys(p[1] for p in goal if p[0] in ("In", "On") and p[1] in objects))


def _is_lifted(facts: ObjectFacts) -> bool:
    return facts.lifted or facts.rise >= RISE


def _record(record: BoundaryRecord | dict[str, Any]) -> BoundaryRecord:
    return record if isinstance(record, BoundaryRecord) else BoundaryRecord.from_dict(record)


def is_failed_grasp(record: BoundaryRecord | dict[str, Any], obj: str) -> bool:
    record = _record(record)
    facts = record.objects.get(obj)
    if facts is None:
        return False
    closed = record.gripper_command < 0.5
    return closed and facts.ee_distance < FAILED_GRASP_DISTANCE and not _is_lifted(facts)


def analyze(trace: Sequence[BoundaryRecord | dict[str, Any]], targets: list[str]) -> dict[str, Any]:
    """``{"failed_grasps", "recovered", "replans_to_recover"}`` of one episode.

    ``trace`` holds the episode's boundaries, typed or in their ``trace.json`` form.
    ``failed_grasps`` counts boundaries that show a failed grasp; ``replans_to_recover``
    is the number of replans from the first miss to the first later lift.
    """
    boundaries = [_record(r) for r in trace if isinstance(r, BoundaryRecord) or "objects" in r]
    failed, first_miss, lag = 0, None, None
    for i, record in enumerate(boundaries):
        for obj in targets:
            if is_failed_grasp(record, obj):
                failed += 1
                if first_miss is None:
                    first_miss = (i, obj)
        if first_miss is not None and lag is None and i > first_miss[0]:
            facts = record.objects.get(first_miss[1])
            if facts is not None and _is_lifted(facts):
                lag = i - first_miss[0]
    return {"failed_grasps": failed, "recovered": lag is not None, "replans_to_recover": lag}

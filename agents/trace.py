"""The per-boundary trace of an episode: one typed record per block boundary.

``ReplanWrapper`` writes one :class:`BoundaryRecord` at every replan and one at the end
(``final``); ``<log_dir>/trace.json`` and ``ReplanResult.trace`` hold their
:meth:`~BoundaryRecord.to_dict` forms, and ``vlcp_bench.recovery`` reads them back with
:meth:`~BoundaryRecord.from_dict`. Both sides import this module, so a field renamed here
is renamed for both. The object facts are simulator truth (``agents.logs.scene_facts``),
whatever the observation revealed. This module imports nothing heavy.

JSON shape of one record (the keys after ``predicates`` only where they apply)::

    {"step": 50, "ee_pos": [x, y, z], "gripper_opening": 0.04, "gripper_command": 0.0,
     "objects": {name: {"pos": [x, y, z], "height": z, "rise": dz, "ee_distance": d,
                        "lifted": false, "contacts": ["floor"]}},
     "success": false, "predicates": {"In(a, b)": false},
     "replan": 1, "reply_ok": true, "errors": []}      # a replan boundary
     "final": true                                     # the episode's last record
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

FAILED_GRASP_DISTANCE = 0.13
"""Hand-to-object distance (m) under which a closed hand that holds nothing has failed a grasp of
that object: recovery analysis (``vlcp_bench.recovery``) and the scripted coder's own failure
signature (``agents.scripted_coder``) both use it."""


@dataclass(frozen=True)
class ObjectFacts:
    """One object at one boundary (simulator truth)."""

    pos: list[float]
    """Position of the bounding-box centre (m, world frame)."""
    height: float
    """``pos[2]``."""
    rise: float
    """Height gained since reset (m)."""
    ee_distance: float
    """Distance from the tool centre point to ``pos`` (m)."""
    lifted: bool
    """Held clear of every support (touching only the fingers)."""
    contacts: list[str] = field(default_factory=list)
    """Names of the bodies it touches, sorted."""

    def to_dict(self) -> dict[str, Any]:
        return {
            "pos": [float(v) for v in self.pos],
            "height": float(self.height),
            "rise": float(self.rise),
            "ee_distance": float(self.ee_distance),
            "lifted": bool(self.lifted),
            "contacts": list(self.contacts),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ObjectFacts:
        pos = [float(v) for v in d.get("pos", ())]
        return cls(
            pos=pos,
            height=float(d.get("height", pos[2] if len(pos) > 2 else 0.0)),
            rise=float(d.get("rise", 0.0)),
            ee_distance=float(d["ee_distance"]),
            lifted=bool(d.get("lifted", False)),
            contacts=list(d.get("contacts", ())),
        )


@dataclass(frozen=True)
class BoundaryRecord:
    """The state at one block boundary, as recovery and cost analysis read it."""

    step: int
    ee_pos: list[float]
    gripper_opening: float
    """Distance between the fingers (m)."""
    gripper_command: float
    """The last gripper command: 0 closed, 1 open."""
    objects: dict[str, ObjectFacts]
    success: bool
    predicates: dict[str, bool]
    replan: int | None = None
    """Index of the replan made at this boundary; None for the final record."""
    reply_ok: bool | None = None
    """Whether that replan's reply parsed and loaded (replan boundaries only)."""
    errors: list[str] | None = None
    """The errors reported to the model at that replan (replan boundaries only)."""
    final: bool = False
    """The episode's last record."""

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "step": int(self.step),
            "ee_pos": [float(v) for v in self.ee_pos],
            "gripper_opening": float(self.gripper_opening),
            "gripper_command": float(self.gripper_command),
            "objects": {name: facts.to_dict() for name, facts in self.objects.items()},
            "success": bool(self.success),
            "predicates": {k: bool(v) for k, v in self.predicates.items()},
        }
        if self.replan is not None:
            d["replan"] = int(self.replan)
        if self.reply_ok is not None:
            d["reply_ok"] = bool(self.reply_ok)
        if self.errors is not None:
            d["errors"] = list(self.errors)
        if self.final:
            d["final"] = True
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> BoundaryRecord:
        """The record of one ``trace.json`` entry (unknown keys are ignored)."""
        return cls(
            step=int(d.get("step", 0)),
            ee_pos=[float(v) for v in d.get("ee_pos", ())],
            gripper_opening=float(d.get("gripper_opening", 0.0)),
            gripper_command=float(d.get("gripper_command", 1.0)),
            objects={name: ObjectFacts.from_dict(f) for name, f in d.get("objects", {}).items()},
            success=bool(d.get("success", False)),
            predicates={k: bool(v) for k, v in d.get("predicates", {}).items()},
            replan=None if d.get("replan") is None else int(d["replan"]),
            reply_ok=None if d.get("reply_ok") is None else bool(d["reply_ok"]),
            errors=None if d.get("errors") is None else [str(e) for e in d["errors"]],
            final=bool(d.get("final", False)),
        )


def load_trace(records: list[dict[str, Any]]) -> list[BoundaryRecord]:
    """The typed records of a trace (``trace.json`` or ``ReplanResult.trace``); entries
    without ``objects`` (none today) are skipped."""
    return [BoundaryRecord.from_dict(r) for r in records if "objects" in r]

"""What the scripted coder reads from a request: the task id, the live turn's numeric state,
the previous program and the earlier replies (:func:`read_messages`), the observation rebuilt from
that state for the planner (:func:`pseudo_obs`), and small queries on the state."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.prompt import LAST_REPLY_CODE
from skills_lib.skills.gripper import EMPTY_OPENING
from tasks import TaskSpec, all_tasks
from vlcp_gym.errors import VLCPError


class ScriptedCoderError(VLCPError, ValueError):
    """The messages lack something the scripted coder needs (the message says what)."""


@dataclass
class Reading:
    """What the scripted coder took from the messages."""

    task: TaskSpec
    step: int
    steps_requested: int
    horizon: int
    state: dict[str, Any]
    delta: dict[str, Any]
    previous_code: str | None
    previous_actions: str
    skills: set[str]
    protocol: str
    perception: str = "privileged"
    replies: tuple[str, ...] = ()
    """The earlier replies that the history holds, oldest first."""


def message_text(content: Any) -> str:
    if isinstance(content, str):
        return content
    return "\n".join(b.get("text", "") for b in content if isinstance(b, dict) and b.get("type") == "text")


def _json_after(text: str, label: str) -> dict[str, Any]:
    at = text.find(label)
    if at < 0:
        raise ScriptedCoderError(f"the live turn has no '{label}' section")
    return json.JSONDecoder().raw_decode(text[at + len(label) :].lstrip())[0]


def read_messages(messages: list[dict]) -> Reading:
    """Parse the request of one replan (as built by ``agents.prompt``)."""
    system = message_text(messages[0]["content"])
    match = re.search(r"^Task id: (\S+)$", system, re.MULTILINE)
    if not match:
        raise ScriptedCoderError("the system prompt has no 'Task id:' line (Block C)")
    task = next((t for t in all_tasks() if match.group(1) in (t.name, t.alias)), None)
    if task is None:
        raise ScriptedCoderError(f"task id {match.group(1)!r} is not a task of the suite")
    live = message_text(messages[-1]["content"])
    now = re.search(r"## Now: step (\d+) of at most (\d+)", live)
    want = re.search(r"Write the control for the next (\d+) steps", live)
    if not now or not want:
        raise ScriptedCoderError("the live turn does not say the current step and how many steps to write")
    code = re.search(r"Code that ran in that block: \n```python\n(.*?)```", live, re.DOTALL)
    previous_code = code.group(1) if code else None
    if previous_code is None and f"Code that ran in that block: {LAST_REPLY_CODE}" in live:
        previous_code = _last_reply_control(messages)
    actions = re.search(r"Its actions:\n(.*?)(?:\n## |\Z)", live, re.DOTALL)
    return Reading(
        task=task,
        step=int(now.group(1)),
        steps_requested=int(want.group(1)),
        horizon=int(now.group(2)),
        state=_json_after(live, "Numeric state now (JSON):"),
        delta=_json_after(live, "Change since the last replan (JSON):"),
        previous_code=previous_code,
        previous_actions=actions.group(1) if actions else "",
        skills=set(re.findall(r"^# skills/([a-z0-9_]+)\.py$", system, re.MULTILINE)),
        protocol=protocol.group(1) if (protocol := re.search(r"Protocol `(\w+)`", system)) else "full",
        perception=seen.group(1) if (seen := re.search(r"Perception `([\w+]+)`", system)) else "privileged",
        replies=tuple(message_text(m["content"]) for m in messages if m.get("role") == "assistant"),
    )


def _last_reply_control(messages: list[dict]) -> str | None:
    """The ``# control`` block of the last assistant turn."""
    from agents.reply import ReplyError, parse_reply

    replies = [m for m in messages if m.get("role") == "assistant"]
    try:
        return parse_reply(message_text(replies[-1]["content"])).control if replies else None
    except ReplyError:
        return None


def pseudo_obs(state: dict[str, Any]) -> dict[str, Any]:
    """An observation dict rebuilt from the JSON numeric state (what the planner reads)."""
    scalars = ("open_at", "closed_at", "handle_reach")  # a part's numbers that obs holds as (1,)

    def quat(q):
        q = np.asarray(q, dtype=float)
        return q / max(np.linalg.norm(q), 1e-9)

    return {
        "ee_pos": np.array(state["ee_pos"]),
        "ee_quat": quat(state["ee_quat_wxyz"]),
        "arm_qpos": np.array(state["arm_qpos"]),
        "arm_ctrl": np.array(state["arm_ctrl"]),
        "gripper_opening": np.array([state["gripper_opening"]]),
        "objects": {n: np.r_[o["pos"], quat(o["quat_wxyz"])] for n, o in state["objects"].items()},
        "object_extents": {n: np.array(o["half_extents"]) for n, o in state["objects"].items()},
        "fixtures": {k: np.array([v]) for k, v in state.get("fixtures", {}).items()},
        "fixture_sites": {k: np.array(v) for k, v in state.get("fixture_sites", {}).items()},
        "regions": {
            k: np.r_[r["centre"], r["half_size"], quat(r["quat_wxyz"])] for k, r in state.get("regions", {}).items()
        },
        **({"robot_base": np.array(state["robot_base"])} if "robot_base" in state else {}),
        "fixture_extents": {k: np.array(v) for k, v in state.get("fixture_extents", {}).items()},
        "fixture_parts": {
            j: {"kind": p["kind"], "range": np.array(p["range"]), **{k: np.array([p[k]]) for k in scalars}}
            for j, p in state.get("fixture_parts", {}).items()
        },
        "fixture_regions": dict(state.get("fixture_regions", {})),
    }


def near_handle(state: dict[str, Any], within: float = 0.03) -> bool:
    ee = np.asarray(state["ee_pos"])
    return any(
        np.linalg.norm(ee - np.asarray(p)) < within
        for k, p in state.get("fixture_sites", {}).items()
        if k.endswith("_handle")
    )


def previous_list(code: str | None, obj: str, arg: str) -> list[float] | None:
    """The list value of ``arg=`` in the previous program's machine for ``obj``, if there was one."""
    match = re.search(rf"\((?:obj|part)={re.escape(repr(obj))}[^\n]*?\b{arg}=\[([^\]]*)\]", code or "")
    return [float(v) for v in match.group(1).split(",")] if match else None


def holding(state: dict[str, Any], obj: dict[str, Any]) -> bool:
    """The fingers are closed on something and the hand is at ``obj`` (its rim or handle counts)."""
    reach = max(obj["half_extents"][:2]) + 0.03
    return (
        state["gripper_command"] < 0.95
        and state["gripper_opening"] > EMPTY_OPENING
        and state["gripper_opening"] < 2 * max(obj["half_extents"][:2]) + 0.01
        and obj["ee_distance"] < reach
    )


def previous_float(code: str | None, obj: str, arg: str) -> float | None:
    """The value of ``arg=`` in the previous program's machine for ``obj``, if there was one."""
    match = re.search(rf"\((?:obj|part)={re.escape(repr(obj))}[^\n]*?\b{arg}=(-?[0-9.]+)", code or "")
    return float(match.group(1)) if match else None


def quat_matrix(q: Any) -> np.ndarray:
    w, x, y, z = (float(v) for v in q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )

"""Unit tests of small pure functions: recovery analysis, the summary's grouping, redaction,
reply parsing edge cases, and the prompt's action and state summaries. No env, no model."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.logs import REDACTED, redact
from agents.reply import (
    CodeSyntaxError,
    MultipleControlBlocksError,
    NoControlBlockError,
    ReplyError,
    parse_reply,
)
from agents.state import ACTION_ROWS, MOVED, compact_actions, state_delta
from agents.trace import FAILED_GRASP_DISTANCE, BoundaryRecord, ObjectFacts, load_trace
from vlcp_bench.analysis import conditions, summarize
from vlcp_bench.jobs import Condition
from vlcp_bench.recovery import RISE, analyze, is_failed_grasp, pick_targets


# ------------------------------------------------------------------ recovery.analyze
def _boundary(
    step: int,
    command: float,
    distance: float,
    lifted: bool = False,
    rise: float = 0.0,
    obj: str = "soup",
    replan: int | None = None,
) -> dict:
    facts = ObjectFacts(
        pos=[0.0, 0.0, 0.03 + rise],
        height=0.03 + rise,
        rise=rise,
        ee_distance=distance,
        lifted=lifted,
        contacts=[] if lifted else ["floor"],
    )
    return BoundaryRecord(
        step=step,
        ee_pos=[0.0, 0.0, 0.1],
        gripper_opening=0.0,
        gripper_command=command,
        objects={obj: facts},
        success=False,
        predicates={},
        replan=replan,
        reply_ok=None if replan is None else True,
        errors=None if replan is None else [],
    ).to_dict()


OPEN, CLOSED, AT, FAR = 1.0, 0.0, FAILED_GRASP_DISTANCE - 0.01, FAILED_GRASP_DISTANCE + 0.01


def test_a_miss_then_a_lift_two_replans_later_is_one_recovery():
    trace = [
        _boundary(0, OPEN, FAR, replan=0),
        _boundary(50, CLOSED, AT, replan=1),  # the miss
        _boundary(100, OPEN, AT, replan=2),
        _boundary(150, CLOSED, 0.01, lifted=True, replan=3),
    ]
    assert analyze(trace, ["soup"]) == {"failed_grasps": 1, "recovered": True, "replans_to_recover": 2}
    # the typed records give the same answer as their JSON form
    assert analyze(load_trace(trace), ["soup"]) == analyze(trace, ["soup"])


@pytest.mark.parametrize(
    "record, failed",
    [
        (_boundary(0, CLOSED, AT), True),
        (_boundary(0, OPEN, AT), False),  # gripper open: not a grasp
        (_boundary(0, CLOSED, FAR), False),  # hand not at the object
        (_boundary(0, CLOSED, AT, lifted=True), False),  # held: a grasp that worked
        (_boundary(0, CLOSED, AT, rise=RISE), False),  # risen 2 cm: lifted
        (_boundary(0, CLOSED, AT, rise=RISE - 0.001), True),  # risen less: still on its surface
        (_boundary(0, 0.49, AT), True),
        (_boundary(0, 0.5, AT), False),  # closed means command < 0.5
    ],
)
def test_a_failed_grasp_is_closed_at_the_object_and_not_lifted(record, failed):
    assert is_failed_grasp(record, "soup") is failed
    assert is_failed_grasp(record, "another_object") is False


def test_no_miss_a_miss_never_recovered_and_the_first_miss_counts():
    clean = [_boundary(0, OPEN, FAR), _boundary(50, CLOSED, 0.01, lifted=True), _boundary(100, OPEN, FAR)]
    assert analyze(clean, ["soup"]) == {"failed_grasps": 0, "recovered": False, "replans_to_recover": None}
    stuck = [_boundary(0, CLOSED, AT), _boundary(50, CLOSED, AT), _boundary(100, OPEN, FAR)]
    assert analyze(stuck, ["soup"]) == {"failed_grasps": 2, "recovered": False, "replans_to_recover": None}
    # a lift at the boundary of the miss itself is not a recovery; lag counts from the first miss
    twice = [_boundary(0, CLOSED, AT), _boundary(50, CLOSED, AT), _boundary(100, CLOSED, 0.01, rise=0.05)]
    assert analyze(twice, ["soup"]) == {"failed_grasps": 2, "recovered": True, "replans_to_recover": 2}
    assert analyze([], ["soup"])["failed_grasps"] == 0
    assert analyze(stuck, [])["failed_grasps"] == 0  # not a pick-and-place goal


def test_pick_targets_are_the_moved_objects_in_goal_order():
    goal = [["In", "b", "basket_region"], ["On", "a", "plate"], ["Open", "drawer"], ["In", "b", "bowl"]]
    assert pick_targets(goal, {"a": 1, "b": 2, "plate": 3}) == ["b", "a"]


def test_boundary_records_round_trip_to_the_json_shape_of_trace_json():
    d = _boundary(50, CLOSED, AT, replan=1)
    assert list(d) == [
        "step",
        "ee_pos",
        "gripper_opening",
        "gripper_command",
        "objects",
        "success",
        "predicates",
        "replan",
        "reply_ok",
        "errors",
    ]
    assert list(d["objects"]["soup"]) == ["pos", "height", "rise", "ee_distance", "lifted", "contacts"]
    assert BoundaryRecord.from_dict(json.loads(json.dumps(d))).to_dict() == d
    final = BoundaryRecord.from_dict({**_boundary(60, OPEN, FAR), "final": True}).to_dict()
    assert final["final"] is True and "replan" not in final and "errors" not in final


# ------------------------------------------------------------------ the summary's grouping
def _row(seed: int, success: bool, **condition) -> dict:
    cond = Condition(**{"model": "vlcp/scripted", "K": 50, **condition})
    return {
        **cond.to_dict(),
        "condition": cond.key,
        "task": "alphabet_soup",
        "family": "ObjectPicks",
        "seed": seed,
        "success": success,
        "steps": 100,
        "replans": 2,
    }


def test_rows_of_two_conditions_that_differ_in_one_field_are_two_conditions():
    rows = [_row(0, True), _row(1, False), _row(0, True, protocol="full"), _row(1, True, protocol="full")]
    grouped = conditions(rows)
    assert len(grouped) == 2
    assert [len(g) for g in grouped.values()] == [2, 2]
    assert {g[0]["protocol"] for g in grouped.values()} == {"paper", "full"}
    summary = summarize(rows)
    assert summary["episodes"] == 4 and len(summary["conditions"]) == 2
    by_protocol = {c["protocol"]: c for c in summary["conditions"]}
    assert by_protocol["paper"]["success"]["pooled"]["successes"] == 1
    assert by_protocol["full"]["success"]["pooled"]["successes"] == 2
    # the label names the field that varies, and only that one
    assert by_protocol["full"]["label"] == "vlcp/scripted K=50 protocol=full"
    assert by_protocol["paper"]["label"] == "vlcp/scripted K=50 protocol=paper"


@pytest.mark.parametrize(
    "field, value",
    [
        ("K", 500),
        ("perception", "noisy"),
        ("H", 5),
        ("skills", "shared"),
        ("reframe", True),
        ("image_size", "128x128"),
        ("options", '{"error_rate": 0.3}'),
        ("model", "expert"),
    ],
)
def test_any_one_knob_splits_the_condition(field, value):
    rows = [_row(0, True), _row(0, True, **{field: value})]
    assert len(conditions(rows)) == 2
    assert len(summarize(rows)["conditions"]) == 2


def test_rows_without_a_condition_key_group_by_their_fields():
    rows = [{k: v for k, v in _row(s, True).items() if k != "condition"} for s in range(3)]
    rows.append({k: v for k, v in _row(0, True, K=500).items() if k != "condition"})
    assert sorted(len(g) for g in conditions(rows).values()) == [1, 3]


# ------------------------------------------------------------------ redact
def test_redact_hides_headers_nested_credentials_and_url_passwords_and_keeps_counts():
    kwargs = {
        "api_key": "sk-1",
        "max_tokens": 512,
        "max_completion_tokens": 64,
        "temperature": 0.0,
        "extra_headers": {"x-api-key": "sk-2", "Authorization": "Bearer sk-3", "Accept": "json"},
        "headers": [["X-Api-Key", "sk-4"], ["Content-Type", "application/json"]],
        "vertex_credentials": {"private_key": "-----BEGIN-----"},
        "nested": {"deeper": [{"client_secret": "s-5", "keep": "me"}]},
        "aws": [{"aws_secret_access_key": "sk-7", "region": "eu"}, ("Authorization", "sk-8")],
        "api_base": "https://user:hunter2@proxy.example:8443/v1?api_key=sk-6&mode=x",
        "vertex_base": "https://llm.example/v1?key=sk-9&x=1",
        "token": "",
        "messages": [{"role": "user", "content": "the token budget is 10"}],
    }
    out = redact(kwargs)
    text = json.dumps(out)
    for secret in ("sk-1", "sk-2", "sk-3", "sk-4", "-----BEGIN-----", "s-5", "hunter2", "sk-6", "sk-7", "sk-8", "sk-9"):
        assert secret not in text, secret
    assert out["max_tokens"] == 512 and out["max_completion_tokens"] == 64 and out["temperature"] == 0.0
    assert out["extra_headers"]["Accept"] == "json" and out["headers"][1] == ["Content-Type", "application/json"]
    assert out["headers"][0] == ["X-Api-Key", REDACTED] and out["vertex_credentials"] == REDACTED
    assert out["nested"]["deeper"][0] == {"client_secret": REDACTED, "keep": "me"}
    assert out["aws"] == [{"aws_secret_access_key": REDACTED, "region": "eu"}, ["Authorization", REDACTED]]
    assert out["vertex_base"] == f"https://llm.example/v1?key={REDACTED}&x=1"
    assert out["api_base"] == f"https://user:{REDACTED}@proxy.example:8443/v1?api_key={REDACTED}&mode=x"
    assert out["token"] == ""  # an empty value is nothing to hide
    assert out["messages"] == kwargs["messages"]  # prose that mentions a token is not a secret
    assert kwargs["api_key"] == "sk-1"  # a copy: the caller's arguments are untouched


# ------------------------------------------------------------------ parse_reply edge cases
CONTROL = "def control(obs, J):\n    return obs['arm_ctrl']\n"


def _fenced(header: str, body: str, fence: str = "python") -> str:
    return f"{header}\n```{fence}\n{body}```\n"


@pytest.mark.parametrize("fence", ["python", "py", "python3", "py3", "", "Python"])
def test_every_python_fence_spelling_is_accepted(fence):
    assert parse_reply(_fenced("# control", CONTROL, fence)).control == CONTROL


def test_crlf_line_endings_parse_to_the_same_program():
    reply = (_fenced("# skills/lift_height.py", "H = 0.2\n") + _fenced("# control", CONTROL)).replace("\n", "\r\n")
    parsed = parse_reply(reply)
    assert parsed.control.replace("\r\n", "\n") == CONTROL
    assert {k: v.replace("\r\n", "\n") for k, v in parsed.skills.items()} == {"lift_height": "H = 0.2\n"}
    compile(parsed.control, "control", "exec")


def test_a_json_block_before_the_control_block_is_ignored():
    reply = 'Plan:\n```json\n{"phase": "approach"}\n```\n' + _fenced("# control", CONTROL)
    assert parse_reply(reply).control == CONTROL
    assert parse_reply(
        _fenced("# control", "{}\n", "json") + _fenced("# skills/a.py", "X = 1\n") + _fenced("# control", CONTROL)
    ).skills == {"a": "X = 1\n"}


def test_the_header_applies_only_to_the_block_right_after_it():
    # a json block between the header and the python block takes the header with it
    with pytest.raises(NoControlBlockError, match="'# control' on the line before"):
        parse_reply("# control\n```json\n{}\n```\n```python\n" + CONTROL + "```\n")
    # the header may be the block's first line instead
    assert parse_reply("```python\n# control\n" + CONTROL + "```\n").control == CONTROL


def test_a_header_without_a_fence_is_no_control_block():
    with pytest.raises(NoControlBlockError, match="```python fence"):
        parse_reply("# control\n" + CONTROL)


def test_an_unterminated_fence_runs_to_the_end_of_the_reply():
    assert parse_reply("# control\n```python\n" + CONTROL).control.rstrip("\n") == CONTROL.rstrip("\n")
    with pytest.raises(CodeSyntaxError):  # cut mid-function: a syntax error the model is told about
        parse_reply("# control\n```python\ndef control(obs, J):\n    return (")


def test_a_fence_inside_the_code_ends_the_block_and_is_reported_as_a_syntax_error():
    reply = "# control\n```python\ndef control(obs, J):\n    s = '```'\n    return obs['arm_ctrl']\n```\n"
    with pytest.raises(CodeSyntaxError, match="syntax error at line 2"):
        parse_reply(reply)


def test_two_control_blocks_are_rejected():
    with pytest.raises(MultipleControlBlocksError, match="2 '# control' blocks"):
        parse_reply(_fenced("# control", CONTROL) + "then\n" + _fenced("# control", CONTROL))


def test_a_control_block_quoted_in_a_four_backtick_fence_is_not_a_control_block():
    example = "For example:\n````markdown\n" + _fenced("# control", CONTROL) + "````\n"
    assert parse_reply(example + _fenced("# control", CONTROL)).control == CONTROL


@pytest.mark.parametrize(
    "text",
    [
        "",
        "```",
        "```python",
        "# control\n```",
        "````\n```\n```python\n```",
        "# control\n```python\n\n```",
        "\r\n" * 5,
        "```python\r",
        "# control\r\n```py\r\n",
    ],
)
def test_degenerate_replies_raise_only_reply_errors(text):
    with pytest.raises(ReplyError):
        parse_reply(text)


# ------------------------------------------------------------------ compact_actions, state_delta
def _actions(n: int, grip: list[float] | None = None) -> np.ndarray:
    a = np.tile(np.linspace(0.0, 0.6, 7), (n, 1)) + np.arange(n)[:, None] * 0.01
    g = np.ones(n) if grip is None else np.asarray(grip, float)
    return np.column_stack([a, g])


def test_compact_actions_shows_at_most_eight_rows_the_first_and_last_step_and_gripper_changes():
    grip = [1.0] * 20 + [0.0] * 30
    text = compact_actions(_actions(50, grip), start_step=100)
    lines = text.splitlines()
    assert lines[0].startswith(f"50 actions, {ACTION_ROWS} shown evenly spaced")
    rows = lines[1 : 1 + ACTION_ROWS]
    assert rows[0].startswith(" 100 g=1.00 q [") and rows[-1].startswith(" 149 g=0.00 q [")
    assert "q [0.49,0.59,0.69,0.79,0.89,0.99,1.09]" in rows[-1]  # the last step's joint targets
    assert lines[-1] == "gripper command changed at steps [120]"


def test_compact_actions_short_blocks_fallback_hand_path_and_empty():
    assert compact_actions(np.zeros((0, 8)), 0) == "no actions"
    text = compact_actions(_actions(3), start_step=7, fallback_from=8)
    assert text.splitlines()[0].startswith("3 actions, 3 shown")
    assert text.splitlines()[-2:] == [
        "gripper command constant",
        "hold-position fallback from step 8 to the end of the block",
    ]
    hand = np.column_stack([np.full((10, 3), 0.1234567), np.full(10, 0.04)])
    with_path = compact_actions(_actions(10), 0, hand=hand).splitlines()
    assert "tcp=tool centre" in with_path[0]
    assert with_path[1].endswith("q [0.00,0.10,0.20,0.30,0.40,0.50,0.60]")
    assert "tcp [0.123,0.123,0.123] open 0.040" in with_path[2] and " q [" not in with_path[2]  # joints: ends only
    assert with_path[8].startswith("   9 g=1.00 tcp") and with_path[8].endswith(
        "q [0.09,0.19,0.29,0.39,0.49,0.59,0.69]"
    )
    assert compact_actions(_actions(10), 0, hand=hand[:5]).count(" q [") == 8  # a hand path of another length: ignored


def _summary(step: int, ee, opening: float, objects: dict, fixtures: dict | None = None) -> dict:
    s = {
        "step": step,
        "ee_pos": list(ee),
        "gripper_opening": opening,
        "objects": {k: {"pos": list(v)} for k, v in objects.items()},
    }
    if fixtures is not None:
        s["fixtures"] = fixtures
    return s


def test_state_delta_reports_motion_above_the_threshold_only():
    assert state_delta(None, _summary(0, [0, 0, 0], 0.08, {})) == {"note": "first replan of the episode"}
    before = _summary(50, [0.1, 0.0, 0.3], 0.08, {"soup": [0.2, 0.1, 0.03], "milk": [0.0, 0.2, 0.05]})
    now = _summary(
        100,
        [0.2, 0.0, 0.25],
        0.02,
        {"soup": [0.2, 0.1, 0.08], "milk": [0.0, 0.2 + MOVED / 2, 0.05], "new": [0.0, 0.0, 0.0]},
    )
    delta = state_delta(before, now)
    assert delta == {
        "steps": 50,
        "ee_moved": [0.1, 0.0, -0.05],
        "gripper_opening_change": -0.06,
        "objects_moved": {"soup": [0.0, 0.0, 0.05]},
    }  # milk moved < 2 mm; "new" has no before


def test_state_delta_reports_fixtures_that_moved():
    before = _summary(0, [0, 0, 0], 0.08, {}, fixtures={"drawer": 0.0, "door": 0.3})
    now = _summary(50, [0, 0, 0], 0.08, {}, fixtures={"drawer": 0.12, "door": 0.3 + MOVED / 4, "knob": 0.5})
    assert state_delta(before, now)["fixtures_moved"] == {"drawer": 0.12}
    assert "fixtures_moved" not in state_delta(_summary(0, [0, 0, 0], 0.08, {}), _summary(1, [0, 0, 0], 0.08, {}))


# ------------------------------------------------------------------ one exception base
def test_every_error_of_the_project_derives_from_vlcp_error_and_keeps_its_standard_base():
    import ast
    import importlib
    from pathlib import Path

    from vlcp_gym.errors import VLCPError

    root = Path(__file__).resolve().parents[1]
    errors = {}
    for package in ("vlcp_gym", "agents", "vlcp_bench"):
        for path in sorted((root / package).rglob("*.py")):
            # found in the source, so that only the modules that define an error are imported
            names = [
                n.name
                for n in ast.parse(path.read_text()).body
                if isinstance(n, ast.ClassDef) and n.name.endswith("Error")
            ]
            if names:
                parts = path.relative_to(root).with_suffix("").parts
                module = importlib.import_module(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
                errors.update({f"{module.__name__}.{n}": getattr(module, n) for n in names})
    assert len(errors) >= 25
    assert [name for name, cls in errors.items() if not issubclass(cls, VLCPError)] == []
    # the standard base stays: callers that catch KeyError or ValueError still catch these
    from agents.reply import ReplyError
    from vlcp_gym.task_lookup import UnknownTaskError

    assert issubclass(UnknownTaskError, KeyError) and issubclass(ReplyError, ValueError)
    # skills_lib imports nothing of vlcp_gym (it runs in the sandbox): its errors keep ValueError only
    from skills_lib.library import SkillNameError

    assert not issubclass(SkillNameError, VLCPError) and issubclass(SkillNameError, ValueError)

"""The offline models through litellm: the scripted coder (vlcp/scripted) and the file coder."""

import json
import threading
import time
from pathlib import Path

import pytest
from llm_fakes import HOLD, control_reply

from agents import ReplanWrapper
from agents.scripted_coder import own_skills
from agents.scripted_errors import ErrorModel
from agents.scripted_reading import ScriptedCoderError, read_messages


@pytest.fixture(scope="module")
def env(module_soup_env):
    return module_soup_env


def _responses(log_dir: str) -> list[str]:
    return [p.read_text() for p in sorted(Path(log_dir).glob("replan_*/response.txt"))]


@pytest.mark.parametrize("protocol, skills", [("full", {"scripted_plan"}), ("paper", set(own_skills()))])
def test_scripted_coder_solves_the_task_and_uses_its_learned_skills(env, tmp_path, protocol, skills):
    with ReplanWrapper(
        env, "vlcp/scripted", K=50, protocol=protocol, log_dir=tmp_path, skill_dir=tmp_path / "skills"
    ) as agent:
        result = agent.run_episode(seed=0)
    assert result.success and result.steps < 250 and result.replans >= 2
    assert result.skills_written == len(skills) and {p.stem for p in (tmp_path / "skills").glob("*.py")} == skills
    replies = _responses(result.log_dir)
    assert all(f"# skills/{name}.py" in replies[0] for name in skills)
    if protocol == "paper":  # its own machines, never the full protocol's seed modules
        assert "from skills.scripted_pick_place import PickPlace" in replies[0]
        assert "from skills.pick_place" not in "".join(replies)
    assert all("# skills/" not in r and "from skills.scripted_plan import run_plan" in r for r in replies[1:])
    assert result.runtime_errors == result.reply_errors == result.model_failures == 0
    usage = [json.loads(p.read_text()) for p in sorted(Path(result.log_dir).glob("replan_*/usage.json"))]
    # the provider's cache lives for the process: an earlier test may have written Block A already
    assert usage[0]["prompt_tokens"] > 5000 and usage[0]["output_tokens"] > 50
    assert usage[0]["cached_tokens"] + usage[0]["cache_creation_tokens"] > 4000
    assert all(u["cached_tokens"] > 4000 for u in usage[1:])  # Block A at least
    assert result.usage.cost_known and result.usage.cost_usd > 0


def test_a_short_grasp_is_seen_diagnosed_and_corrected(env, tmp_path):
    with ReplanWrapper(
        env, "vlcp/scripted", K=50, log_dir=tmp_path, error_rate=1.0, error_kinds=["short"], seed=0
    ) as agent:
        result = agent.run_episode(seed=0)
    failed = [
        t["step"]
        for t in result.trace
        if t["objects"]["alphabet_soup_1"]["ee_distance"] < 0.13
        and t["gripper_command"] < 0.5
        and not t["objects"]["alphabet_soup_1"]["lifted"]
    ]
    assert failed, "the error model should have produced a failed grasp at a block boundary"
    replies = _responses(result.log_dir)
    assert any("# diagnosis: the grasp closed short" in r for r in replies)
    assert result.success  # recovered after the diagnosis


def test_open_loop_writes_one_program_and_rides_the_miss_to_the_end(env, tmp_path):
    with ReplanWrapper(env, "vlcp/scripted", K=500, log_dir=tmp_path, error_rate=1.0, error_kinds=["short"]) as agent:
        result = agent.run_episode(seed=0)
    assert result.replans == 1 and not result.success and result.steps == 500
    assert "open loop (one program for the episode)" in _responses(result.log_dir)[0]


def test_error_model_is_seeded_and_validated():
    a, b = ErrorModel(0.5, seed=3), ErrorModel(0.5, seed=3)
    draws = [a.draw("task", s, "obj") for s in range(40)]
    assert draws == [b.draw("task", s, "obj") for s in range(40)]
    assert {d for d in draws} == {None, "short", "lateral", "slip"}
    assert all(ErrorModel(0.0).draw("task", s, "obj") is None for s in range(20))
    with pytest.raises(ValueError, match="error_rate must be in"):
        ErrorModel(1.5)
    with pytest.raises(ValueError, match="unknown error kinds"):
        ErrorModel(0.1, kinds=("wobble",))
    with pytest.raises(ScriptedCoderError, match="Task id"):
        read_messages([{"role": "system", "content": "no goal here"}, {"role": "user", "content": "hi"}])


def _answer_from_thread(root: Path, reply: str, stop: threading.Event) -> threading.Thread:
    def answer():
        while not stop.is_set():
            for folder in root.glob("request_*"):
                out = folder / "response.md"
                if (folder / "prompt.md").exists() and not out.exists():
                    tmp = folder / "response.tmp"
                    tmp.write_text(reply)
                    tmp.rename(out)
            time.sleep(0.05)

    thread = threading.Thread(target=answer, daemon=True)
    thread.start()
    return thread


def test_file_coder_writes_requests_and_reads_replies(env, tmp_path, capsys):
    root, stop = tmp_path / "inbox", threading.Event()
    root.mkdir()
    _answer_from_thread(root, control_reply(HOLD), stop)
    try:
        with ReplanWrapper(env, f"file/{root}", K=5, log_dir=tmp_path / "logs", response_timeout=20) as agent:
            result = agent.run_episode(seed=0, max_steps=10)
    finally:
        stop.set()
    assert result.replans == 2 and result.reply_errors == 0 and result.model_failures == 0
    folder = root / "request_0002"
    prompt = (folder / "prompt.md").read_text()
    assert (
        prompt.index("# You control a Franka Panda") < prompt.index("## Learned skills") < prompt.index("## Your task")
    )
    assert "![image_01.png](image_01.png)" in prompt and len(list(folder.glob("image_*.png"))) == 4
    assert json.loads((folder / "request.json").read_text())["messages"][0]["role"] == "system"
    assert f"write the reply to {root / 'request_0001' / 'response.md'}" in capsys.readouterr().out


def test_file_coder_timeout_is_a_reported_model_failure(env, tmp_path):
    with ReplanWrapper(
        env, f"file/{tmp_path / 'inbox'}", K=5, log_dir=tmp_path / "logs", response_timeout=0.3, retries=0
    ) as agent:
        result = agent.run_episode(seed=0, max_steps=10)
    assert result.steps == 10 and result.model_failures == 2 and result.fallback_steps == 10
    request = json.loads((Path(result.log_dir) / "replan_001/errors.json").read_text())
    assert any("no reply appeared" in e for e in request)

"""ReplanWrapper end to end: real litellm calls to fake servers on 127.0.0.1."""

import json
from pathlib import Path

import pytest
from llm_fakes import HOLD, FakeModelServer, Turn, control_reply

from agents import ReplanWrapper

APPROACH = (Path(__file__).parents[1] / "agents/prompts/examples_full/approach_above.py").read_text()
SECRET = "sk-test-secret-123"


@pytest.fixture(scope="module")
def env(module_soup_env):
    return module_soup_env


def _agent(env, server, tmp_path, model, **kw):
    kw.setdefault("retries", 0)
    kw.setdefault("protocol", "full")  # the programs below use the full protocol's seed skills
    kw.setdefault("backoff_s", 0.01)
    return ReplanWrapper(
        env,
        model,
        api_base=server.api_base,
        api_key=SECRET,
        log_dir=tmp_path / "logs",
        skill_dir=tmp_path / "skills",
        call_time_limit=0.2,
        load_time_limit=2.0,
        **kw,
    )


def _live_text(request) -> str:
    content = request["messages"][-1]["content"]
    return "\n".join(b.get("text", "") for b in content if isinstance(b, dict))


def test_anthropic_request_blocks_cache_markers_images_and_history(env, tmp_path):
    with (
        FakeModelServer("anthropic", [Turn(control_reply(APPROACH))]) as server,
        _agent(env, server, tmp_path, "anthropic/claude-sonnet-4-5", K=4, H=2) as agent,
    ):
        result = agent.run_episode(seed=0, max_steps=16)
    assert result.steps == 16 and result.replans == 4 and len(server.requests) == 4
    assert all(p == "/v1/messages" for p in server.paths)
    req = server.requests[-1]
    system = req["system"]
    assert [b["text"].split("\n")[0] for b in system] == [
        "# You control a Franka Panda robot arm by writing Python",
        "## Learned skills",
        "## Your task",
    ]
    assert env.unwrapped.instruction in system[2]["text"]
    assert [b.get("cache_control") for b in system] == [{"type": "ephemeral"}, None, {"type": "ephemeral"}]
    msgs = req["messages"]
    assert [m["role"] for m in msgs] == ["user", "assistant"] * 2 + ["user"]  # H=2 pairs
    assert "steps 4-7" in json.dumps(msgs[0]) and "steps 8-11" in json.dumps(msgs[2])  # oldest dropped
    marked = [
        (i, j)
        for i, m in enumerate(msgs)
        for j, b in enumerate(m["content"])
        if isinstance(b, dict) and "cache_control" in b
    ]
    assert marked == [(3, 0), (4, 0)]  # the last assistant turn and the live turn's text (4 in all with the system's)
    # the history copy of a turn is the text block that the request before sent live, byte for byte
    previous_live = server.requests[-2]["messages"][-1]["content"][0]
    assert msgs[2]["content"] == [{k: v for k, v in previous_live.items() if k != "cache_control"}]
    from agents.prompt import build_messages  # noqa: F401  (the simulation reads our messages, before litellm)
    from agents.providers import PrefixCache

    logged = json.loads((Path(result.log_dir) / "replan_003/request.json").read_text())["messages"]
    simulated = [i for i, (_, mark, _) in enumerate(PrefixCache.boundaries(logged)) if mark]
    assert len(simulated) == 4  # the breakpoints that the offline provider's cache simulation sees
    for m in msgs[:-1]:
        dumped = json.dumps(m)
        assert '"image"' not in dumped and "Images at the start" not in dumped and "Current images" not in dumped
    live = [b["type"] for b in msgs[-1]["content"]]
    assert live.count("image") == 4  # previous block's two views and the current two
    assert all(b["source"]["media_type"] == "image/png" for b in msgs[-1]["content"] if b["type"] == "image")
    assert result.usage.calls == 4 and result.usage.cached_tokens == 4 * 2000 and result.usage.prompt_tokens == 12000
    assert result.usage.cost_known and result.usage.cost_usd > 0


def test_openai_request_has_data_url_images_in_the_live_turn_only(env, tmp_path):
    with (
        FakeModelServer("openai", [Turn(control_reply(HOLD))]) as server,
        _agent(env, server, tmp_path, "openai/fake-coder", K=5, temperature=0.3) as agent,
    ):
        result = agent.run_episode(seed=1, max_steps=10)
    assert result.success is False and result.steps == 10 and server.paths[0] == "/v1/chat/completions"
    req = server.requests[-1]
    assert req["temperature"] == 0.3 and req["model"] == "fake-coder"
    live = req["messages"][-1]["content"]
    urls = [b["image_url"]["url"] for b in live if b["type"] == "image_url"]
    assert len(urls) == 4 and all(u.startswith("data:image/png;base64,") for u in urls)
    assert "image_url" not in json.dumps(req["messages"][:-1])
    assert "cache_control" not in json.dumps(req)  # OpenAI caches without markers
    # logs: redacted request, PNGs, raw response, code, usage, and the trace
    d = tmp_path / "logs" / "alphabet_soup_seed1"
    files = {p.relative_to(d).as_posix() for p in d.rglob("*") if p.is_file()}
    assert {
        "replan_000/request.json",
        "replan_000/response.txt",
        "replan_000/control.py",
        "replan_000/images/current_agentview.png",
        "replan_001/images/previous_sideview.png",
        "replan_000/usage.json",
        "replan_000/errors.json",
        "trace.json",
        "episode.json",
    } <= files
    assert not any(SECRET in p.read_text(errors="ignore") for p in d.rglob("*.json"))
    logged = json.loads((d / "replan_001/request.json").read_text())
    assert logged["api_key"] == "***redacted***" and "images/current_sideview.png" in json.dumps(logged)
    trace = json.loads((d / "trace.json").read_text())
    assert [t["step"] for t in trace] == [0, 5, 10] and trace[-1]["final"]
    soup = trace[0]["objects"]["alphabet_soup_1"]
    assert {"pos", "height", "rise", "ee_distance", "lifted", "contacts"} <= set(soup) and soup["lifted"] is False


INFINITE = "def control(obs, J):\n    while True:\n        pass"
RAISES = "def control(obs, J):\n    return 1 / 0"
NAN = "import numpy as np\n\ndef control(obs, J):\n    return np.full(8, np.nan)"
OUT_OF_RANGE = "import numpy as np\n\ndef control(obs, J):\n    return np.append(obs['arm_ctrl'] + 5.0, 1.0)"
USES_SKILL = (
    "from skills.lift_height import H\nfrom skills.motion import hold\n\n"
    "def control(obs, J):\n    return hold(obs['arm_ctrl'], H)"
)

FAILURES = [  # (what the server does, what the next request must report)
    (Turn("I think we should move the arm."), "NoControlBlockError"),
    (Turn(control_reply(HOLD) + "\n# control\n```python\n" + HOLD + "\n```"), "MultipleControlBlocksError"),
    (Turn("# control\n```python\ndef control(obs, J)\n    return 0\n```"), "CodeSyntaxError"),
    (Turn(control_reply(INFINITE)), "took longer than 0.2 s"),
    (Turn(control_reply(RAISES)), "ZeroDivisionError"),
    (Turn(control_reply(NAN)), "non-finite values"),
    (Turn(control_reply(OUT_OF_RANGE)), "outside its range"),
    (Turn(control_reply(HOLD, {"Bad-Name": "X = 1"})), "BadSkillNameError"),
    (Turn(control_reply(HOLD, {"motion": "X = 1"})), "clashes with the seed skill"),
    (Turn(control_reply(HOLD, {"../escape": "X = 1"})), "outside the library"),
    (Turn(control_reply(HOLD, {"broken_skill": "raise RuntimeError('bad import')"})), "rejected and reverted"),
    (Turn(status=429), "RateLimitError"),
    (Turn(status=500), "InternalServerError"),
    (Turn(delay=1.5), "Timeout"),
]


def test_every_failure_is_survived_and_reported_at_the_next_replan(env, tmp_path):
    script = [turn for turn, _ in FAILURES]
    script += [Turn(control_reply(USES_SKILL, {"lift_height": "H = 0.5"})), Turn(control_reply(HOLD))]
    with (
        FakeModelServer("openai", script) as server,
        _agent(env, server, tmp_path, "openai/fake-coder", K=3, timeout=1.0) as agent,
    ):
        result = agent.run_episode(seed=2, max_steps=3 * (len(FAILURES) + 2))
    assert result.steps == 3 * (len(FAILURES) + 2) and len(server.requests) == len(FAILURES) + 2
    for i, (_, expected) in enumerate(FAILURES):
        assert expected in _live_text(server.requests[i + 1]), f"failure {i} ({expected}) was not reported"
    assert result.model_failures == 3 and result.usage.failed_calls == 3
    # endless loop, exception, NaN, out of range; the out-of-range program keeps running (and failing)
    # through the three replies rejected for their skill names
    assert result.runtime_errors == 7
    # the arm holds for whole blocks of K=3 steps: the 3 blocks before any program loaded, the 7 whose
    # program failed at its first step, and the 3 whose model call failed (429, 500, timeout); the
    # broken-skill reply's control and the last two replies run without a fallback
    assert result.fallback_steps == (3 + 7 + 3) * 3
    assert result.skill_errors == 1 and result.skills_written == 1
    assert not (tmp_path / "skills" / "broken_skill.py").exists()
    assert "skills/lift_height.py" in server.requests[-1]["messages"][0]["content"][1]["text"]  # Block B
    assert "Errors since the last replan\nnone" in _live_text(server.requests[-1])


def test_rate_limits_and_server_errors_are_retried_with_backoff(env, tmp_path):
    script = [Turn(status=429), Turn(status=500), Turn(control_reply(HOLD), prompt_tokens=500, cached_tokens=0)]
    with (
        FakeModelServer("anthropic", script) as server,
        _agent(env, server, tmp_path, "anthropic/claude-sonnet-4-5", K=5, retries=2) as agent,
    ):
        result = agent.run_episode(seed=0, max_steps=5)
    assert len(server.requests) == 3 and result.model_failures == 0
    assert result.usage.calls == 1 and result.usage.retries == 2 and result.usage.prompt_tokens == 500
    assert json.loads((tmp_path / "logs/alphabet_soup_seed0/replan_000/usage.json").read_text())["attempts"] == 3

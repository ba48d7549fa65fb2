"""Block A's worked examples really run; history and live-turn rules of the prompt."""

import itertools
import json
import re
import statistics
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from agents import ModelReply, ReplanWrapper
from agents.prompt import (
    History,
    UserTurn,
    block_a,
    block_b,
    block_c,
    build_messages,
    live_turn,
    robot_facts,
    seed_skills_text,
)
from agents.protocols import FULL, PAPER
from agents.state import numeric_summary, state_delta
from skills_lib.library import SkillLibrary
from tasks import all_tasks

OBJ = "alphabet_soup_1"


def test_block_a_documents_obs_actions_seed_skills_and_examples():
    text = block_a(0.25, FULL)
    for key in (
        "arm_qpos",
        "arm_ctrl",
        "gripper_opening",
        "ee_pos",
        "ee_quat",
        "ee_jacobian_rot",
        "objects",
        "object_extents",
        "block_step",
        "# control",
        "# skills/<snake_case_name>.py",
        "250 ms",
    ):
        assert key in text
    assert seed_skills_text(FULL) in text and "def move_to_target(" in text
    assert text.count("### Example") == 3
    assert len(text) / 4 > 2500  # comfortably above the providers' minimum cacheable prefix


def test_block_b_lists_learned_skills_and_block_c_pins_the_goal(tmp_path):
    lib = SkillLibrary(tmp_path)
    assert "empty" in block_b(lib)
    lib.write("hover", "def hover(p):\n    return p\n")
    assert "# skills/hover.py" in block_b(lib) and "def hover(p)" in block_b(lib)
    assert block_c("task_x", "put it there") == "## Your task\nTask id: task_x\nGoal: put it there"


def test_history_keeps_H_pairs_without_images_and_cache_markers(soup_env):
    obs, _ = soup_env.reset(seed=0)
    s = numeric_summary(obs, 0, 1.0, False)
    turn = live_turn(0, 500, 50, {"agentview": b"png1", "sideview": b"png2"}, s, state_delta(None, s), None, [])
    assert [b["type"] for b in turn.content()].count("image_url") == 2
    assert "images" not in turn.history_text().lower() and "agentview" not in turn.history_text()
    history = History(limit=2)
    for i in range(5):
        history.add(f"user {i}", f"reply {i}")
    assert history.pairs == [
        ([{"type": "text", "text": "user 3"}], "reply 3"),
        ([{"type": "text", "text": "user 4"}], "reply 4"),
    ]
    msgs = build_messages(["A", "B", "C"], history, turn, cache_markers=True)
    assert [m["role"] for m in msgs] == ["system", "user", "assistant", "user", "assistant", "user"]
    assert [("cache_control" in b) for b in msgs[0]["content"]] == [True, False, True]
    assert "cache_control" not in msgs[2]["content"][0] and "cache_control" in msgs[4]["content"][0]
    assert "cache_control" in msgs[5]["content"][0] and msgs[5]["content"][0]["text"] == turn.history_text()
    plain = build_messages(["A", "B", "C"], history, UserTurn(), cache_markers=False)
    assert "cache_control" not in str(plain)


# ---------------------------------------------------------------- what the model sees (issue 11)

SECTIONS = (
    "## The robot",
    "Joint ranges (rad): joint1 [",
    "Home pose",
    "## The hand",
    "## The cameras",
    "## What the goal predicates mean",
    "Open at >= 0.95 rad",
)


def _system_text(messages) -> str:
    return "\n".join(b["text"] for b in messages[0]["content"])


def test_the_first_request_of_every_task_holds_what_the_model_needs():
    for task in all_tasks():
        env = gym.make(f"VLCP/{task.family}-v0", task=task.name)
        obs, _ = env.reset(seed=0)
        assert obs["gripper_ctrl"].shape == (1,), task.name
        instances = {*task.objects, *task.fixtures}
        named = {arg for p in task.goal for arg in p[2:] if arg not in instances}
        assert named <= set(obs.get("regions", {})), (task.name, named - set(obs.get("regions", {})))
        with ReplanWrapper(env, model=None, K=50) as agent:
            _, info = agent.reset(seed=0)
            system = _system_text(info["messages"])
        assert all(s in system for s in SECTIONS), task.name
        assert "`gripper_ctrl`" in system and ("`regions`" in system or not named)
        env.close()


def test_block_a_states_the_cameras_and_the_hand_as_the_model_has_them(soup_env):
    system = block_a(0.25, PAPER, robot_facts(soup_env))
    assert "`agentview`: stands at (0.78, 0.00, 0.72)" in system and "In its image, right is world +y" in system
    assert "`sideview`: stands at (0.05, -0.88, 0.62)" in system and "In its image, right is world +x" in system
    obs, _ = soup_env.reset(seed=0)  # the hand's numbers in Block A, against the model (top-down home pose)
    m, d = soup_env.unwrapped.model, soup_env.unwrapped.data
    tcp_z = obs["ee_pos"][2]

    def lowest(body: str) -> float:
        z = []
        for g in range(m.ngeom):
            if m.geom_bodyid[g] == m.body(body).id and m.geom_contype[g]:
                half = m.geom_aabb[g][3:]
                corners = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)]) * half
                z.append(((d.geom_xmat[g].reshape(3, 3) @ (corners + m.geom_aabb[g][:3]).T).T + d.geom_xpos[g])[:, 2])
        return float(np.min(np.concatenate(z))) - tcp_z

    assert lowest("panda/finger_left") == pytest.approx(-0.018, abs=0.004)  # "tips reach 1.8 cm below"
    assert lowest("panda/link7") == pytest.approx(0.065, abs=0.005)  # "the palm ends 6.5 cm above"
    assert "1.8 cm below the tool centre" in system and "6.5 cm above the tool" in system


class _FixedReply:
    name = "fixed"

    def __init__(self, text: str):
        self.text, self.requests = text, []

    def complete(self, messages):
        self.requests.append(messages)
        return ModelReply(self.text)


def test_no_program_text_is_repeated_in_a_request(module_soup_env, tmp_path):
    marker = "x_unique_marker = 12345"
    coder = _FixedReply(
        f"# control\n```python\nimport numpy as np\n{marker}\n\ndef control(obs, J):\n"
        "    return np.append(obs['arm_ctrl'], 1.0)\n```"
    )
    with ReplanWrapper(module_soup_env, coder, K=5, log_dir=tmp_path) as agent:
        agent.run_episode(seed=0, max_steps=25)
    last = coder.requests[-1]
    text = json.dumps(last)
    assert text.count(marker) == sum(m["role"] == "assistant" for m in last)  # once per reply, never in a user turn
    assert "the `# control` block of your last reply (above)" in text


@pytest.mark.parametrize("protocol", ["paper", "full"])
def test_a_ten_replan_episode_grows_by_the_reply_and_reads_the_cache(module_soup_env, tmp_path, protocol):
    with ReplanWrapper(module_soup_env, "vlcp/hold", K=50, protocol=protocol, log_dir=tmp_path) as agent:
        result = agent.run_episode(seed=0)
    assert result.replans == 10
    usage = [json.loads(p.read_text()) for p in sorted(Path(result.log_dir).glob("replan_*/usage.json"))]
    prompts = [u["prompt_tokens"] for u in usage]
    growth = [b - a for a, b in itertools.pairwise(prompts)]
    assert all(0 < g <= usage[0]["output_tokens"] + 1000 for g in growth), growth
    later = usage[1:]  # caching pays from the second call on
    assert statistics.median(u["cached_tokens"] / u["prompt_tokens"] for u in later) >= 0.85
    uncached = [u["prompt_tokens"] - u["cached_tokens"] for u in later]
    # only the last reply and the new live turn are uncached: its text (~1k tokens) and four 224 px images
    assert max(uncached[1:]) <= usage[0]["output_tokens"] + 2000


def test_bottom_z_follows_the_tilt_of_the_box():
    from agents.state import bottom_z

    ext = np.array([0.06, 0.06, 0.03])
    upright = np.array([0.0, 0.0, 0.1, 1.0, 0.0, 0.0, 0.0])
    assert bottom_z(upright, ext) == pytest.approx(0.07)
    a = np.radians(24)  # a bowl hanging at 24 degrees about x
    tilted = np.array([0.0, 0.0, 0.1, np.cos(a / 2), np.sin(a / 2), 0.0, 0.0])
    assert bottom_z(tilted, ext) == pytest.approx(0.1 - 0.06 * np.sin(a) - 0.03 * np.cos(a))


def test_the_block_summary_shows_the_hand_path_and_what_the_program_printed(module_soup_env, tmp_path):
    lines = "".join(f"    print('line', {i}, obs['step'])\n" for i in range(3))
    coder = _FixedReply(
        f"# control\n```python\nimport numpy as np\n\ndef control(obs, J):\n{lines}"
        "    return np.append(obs['arm_ctrl'] + [0.01, 0, 0, 0, 0, 0, 0], 1.0)\n```"
    )
    with ReplanWrapper(module_soup_env, coder, K=10, log_dir=tmp_path) as agent:
        agent.run_episode(seed=0, max_steps=20)
    live = "\n".join(b.get("text", "") for b in coder.requests[1][-1]["content"])
    assert "What your program reported (its last printed lines):\nline 1 3\n" in live  # the last 20 of 30 lines
    assert "line 0 9\nline 1 9\nline 2 9" in live and live.count("line ") == 20
    rows = [r for r in live.splitlines() if re.match(r"^\s*\d+ g=", r)]
    assert len(rows) == 8 and all(" tcp [" in r and " open " in r for r in rows)
    assert rows[0].split("tcp ")[1] != rows[-1].split("tcp ")[1]  # the hand moved along the block

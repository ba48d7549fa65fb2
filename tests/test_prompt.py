"""Block A's worked examples really run; history and live-turn rules of the prompt."""

import numpy as np
import pytest

from agents.prompt import (
    History,
    UserTurn,
    block_a,
    block_b,
    block_c,
    build_messages,
    live_turn,
    seed_skills_text,
)
from agents.state import numeric_summary, state_delta
from agents.protocols import FULL
from skills_lib.library import SkillLibrary

OBJ = "alphabet_soup_1"


def test_block_a_documents_obs_actions_seed_skills_and_examples():
    text = block_a(0.25, FULL)
    for key in ("arm_qpos", "arm_ctrl", "gripper_opening", "ee_pos", "ee_quat", "ee_jacobian_rot", "objects",
                "object_extents", "block_step", "# control", "# skills/<snake_case_name>.py", "250 ms"):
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
    assert history.pairs == [("user 3", "reply 3"), ("user 4", "reply 4")]
    msgs = build_messages(["A", "B", "C"], history, turn, cache_markers=True)
    assert [m["role"] for m in msgs] == ["system", "user", "assistant", "user", "assistant", "user"]
    assert [("cache_control" in b) for b in msgs[0]["content"]] == [True, False, True]
    assert "cache_control" not in msgs[2]["content"][0] and "cache_control" in msgs[4]["content"][0]
    plain = build_messages(["A", "B", "C"], history, UserTurn(), cache_markers=False)
    assert "cache_control" not in str(plain)

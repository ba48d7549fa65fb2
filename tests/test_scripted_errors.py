"""The scripted coder's error model: each error belongs to the grasp that drew it."""

from __future__ import annotations

import re
from pathlib import Path

import gymnasium as gym
import numpy as np

import vlcp_gym  # noqa: F401 - registers the ids
from agents import ReplanWrapper
from agents.scripted_coder import SLIP_LOOSEN
from agents.scripted_errors import ErrorModel

TWO_PICKS = "long_living2_put_both_alphabet_soup_tomato_sauce_basket"


def test_a_slip_loosens_only_the_grip_of_the_machine_that_drew_it(tmp_path):
    env = gym.make("VLCP/Long-v0", task=TWO_PICKS)
    try:
        obs, _ = env.reset(seed=0)
        with ReplanWrapper(
            env, "vlcp/scripted", K=500, log_dir=tmp_path, error_rate=1.0, error_kinds=["slip"]
        ) as agent:
            result = agent.run_episode(seed=0, max_steps=1)
    finally:
        env.close()
    code = next(Path(tmp_path).rglob("replan_000/control.py")).read_text()
    plan = re.search(r"PLAN = \[\n(.*?)\n\]", code, re.DOTALL).group(1).splitlines()
    objects = [re.search(r"obj='(\w+)'", line).group(1) for line in plan]
    assert objects == ["alphabet_soup_1", "tomato_sauce_1"]
    assert result.reply_errors == 0, next(Path(tmp_path).rglob("replan_000/errors.json")).read_text()
    grips = eval(re.search(r"^GRIP = (\{.*?\})", code, re.MULTILINE).group(1), {})  # noqa: S307 - our own log
    ext = obs["object_extents"]
    want = {i: round(min(1.0, (2 * min(ext[o][:2]) + SLIP_LOOSEN) / 0.08), 3) for i, o in enumerate(objects)}
    assert grips == want and len(set(want.values())) == 2  # each its own object's width, not one for all
    assert "grip=GRIP.get(STATE['i'], 0.0)" in code  # applied to the machine being run only


def test_a_lateral_miss_depends_on_where_the_object_lies():
    model = ErrorModel(1.0, kinds=("lateral",), seed=4)
    here, there = "[0.1, 0.2, 0.03]", "[-0.05, 0.1, 0.03]"
    a = model.lateral_shift("task", 50, "soup", here, 0.03)
    assert np.array_equal(a, model.lateral_shift("task", 50, "soup", here, 0.03))  # seeded
    assert 0.04 <= np.linalg.norm(a) <= 0.05  # half width plus 1-2 cm
    shifts = [model.lateral_shift("task", 50, "soup", f"[{x / 100}, 0.2, 0.03]", 0.03) for x in range(8)]
    assert len({tuple(np.round(s, 6)) for s in shifts}) == 8  # another resting place, another miss
    assert not np.allclose(a, model.lateral_shift("task", 50, "soup", there, 0.03))
    assert not np.allclose(a, model.lateral_shift("task", 50, "milk", here, 0.03))

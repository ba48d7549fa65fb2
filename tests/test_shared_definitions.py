"""Definitions that several packages share: each has one source, and the one copy that the
sandbox boundary forces (the seed skills' ``yaw_of``) agrees with the env's. No env, no model."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import vlcp_gym  # noqa: F401 - registers the ids
from skills_lib.skills.pick_place import yaw_of
from tasks import ARTICULATED_HEADS, CLOSING_HEADS, OPENING_HEADS
from vlcp_bench.analysis import summarize, summary_markdown
from vlcp_bench.jobs import Condition, parse_K
from vlcp_bench.stats import Rate, wilson
from vlcp_gym.articulation import BUILDERS
from vlcp_gym.placement import quat_yaw, yaw_quat
from vlcp_gym.registration import HORIZON


def test_the_seed_skills_yaw_of_agrees_with_the_envs_quat_yaw():
    rng = np.random.default_rng(0)
    for yaw in rng.uniform(-np.pi, np.pi, 50):
        q = yaw_quat(float(yaw))
        assert quat_yaw(q) == pytest.approx(float(yaw), abs=1e-9) and yaw_of(q) == pytest.approx(quat_yaw(q), abs=1e-12)
    for q in rng.normal(size=(50, 4)):  # tilted bodies too: the heading of the x axis
        q /= np.linalg.norm(q)
        assert yaw_of(q) == pytest.approx(quat_yaw(q), abs=1e-12)


def test_every_articulated_head_has_one_builder_and_opens_or_closes():
    assert set(BUILDERS) == set(ARTICULATED_HEADS)
    assert not set(OPENING_HEADS) & set(CLOSING_HEADS)
    from vlcp_gym.predicates import _BUILDERS

    assert set(ARTICULATED_HEADS) <= set(_BUILDERS) and {"In", "On", "Lifted"} <= set(_BUILDERS)


def test_every_registered_id_and_the_T_of_K_use_the_one_horizon():
    ids = [spec for name, spec in gym.registry.items() if name.startswith("VLCP/")]
    assert len(ids) > 100 and {spec.max_episode_steps for spec in ids} == {HORIZON}
    assert parse_K(["T"]) == [HORIZON]


def test_a_rate_is_written_one_way_in_the_summary_table():
    rate = wilson(20, 57)
    assert str(rate) == "35.1% [24.0, 48.1] (20/57)" and Rate.from_dict(rate.to_dict()) == rate
    assert str(wilson(0, 0)) == "—"
    cond = Condition("vlcp/scripted", 50)
    rows = [
        {**cond.to_dict(), "condition": cond.key, "family": "ObjectPicks", "seed": i, "success": i < 20, "steps": 1}
        for i in range(57)
    ]
    table = summary_markdown(summarize(rows)).split("## Recovery")[0]
    assert f"| ObjectPicks | {rate} |" in table and f"| pooled | {rate} |" in table

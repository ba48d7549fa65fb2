"""Limits that keep an episode finite: reset's settling and the per-step rollout loop."""

from __future__ import annotations

import gymnasium as gym
import pytest

import vlcp_gym  # noqa: F401 - registers the ids
from agents.policy import run_policy_episode
from skills_lib.skills.gripper import OPEN
from skills_lib.skills.motion import hold
from vlcp_gym import env as env_module
from vlcp_gym.env import VLCPEnv
from vlcp_gym.registration import HORIZON


@pytest.fixture
def soup():
    env = gym.make("VLCP/ObjectPicks-v0", task="alphabet_soup")
    yield env
    env.close()


def test_settling_at_reset_lasts_at_most_settle_max_s_of_simulated_time(soup, monkeypatch):
    base = soup.unwrapped
    soup.reset(seed=0)
    assert 0 < base.data.time < env_module.SETTLE_MAX_S  # every scene comes to rest well before the cap
    monkeypatch.setattr(env_module, "SETTLE_SPEED", -1.0)  # props that never come to rest
    soup.reset(seed=0)
    check_every = (base.n_substeps // 2) * base.model.opt.timestep
    assert base.data.time == pytest.approx(env_module.SETTLE_MAX_S, abs=check_every)


class _Hold:
    """A policy that never solves anything: it holds the arm where it is."""

    def reset(self, obs, info):
        pass

    def act(self, obs):
        return hold(obs["arm_ctrl"], OPEN)


def test_a_failing_policy_ends_at_the_horizon_on_an_env_made_without_gym_make(soup):
    bare = VLCPEnv(task="alphabet_soup")
    try:
        assert bare.spec is None  # no TimeLimit, no registered limit: the env itself never truncates
        result = run_policy_episode(bare, _Hold(), seed=0)
        assert not result.success and result.steps == HORIZON
        assert run_policy_episode(bare, _Hold(), seed=0, max_steps=7).steps == 7
    finally:
        bare.close()
    assert run_policy_episode(soup, _Hold(), seed=0, max_steps=7).steps == 7
    assert soup.spec.max_episode_steps == HORIZON

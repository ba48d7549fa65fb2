import gymnasium as gym
import pytest

import vlcp_gym  # noqa: F401  (registers the environments)


@pytest.fixture
def soup_env():
    env = gym.make("VLCP/ObjectPicks-v0", task="alphabet_soup", render_mode="rgb_array")
    yield env
    env.close()


@pytest.fixture(scope="module")
def module_soup_env():
    """One alphabet_soup env for a whole test module (agents reset it per episode)."""
    env = gym.make("VLCP/ObjectPicks-v0", task="alphabet_soup")
    yield env
    env.close()

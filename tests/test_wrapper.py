"""ReplanWrapper is a Gymnasium wrapper: a block is a step, code is an action."""

import json
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import RecordEpisodeStatistics, TimeLimit
from llm_fakes import HOLD, control_reply

from agents import ReplanWrapper

sys.path.insert(0, str(Path(__file__).parents[1] / "examples"))
import code_as_action  # noqa: E402


def _logs(log_dir: str) -> dict[str, str]:
    root = Path(log_dir)
    return {
        str(p.relative_to(root)): p.read_text()
        for p in sorted(root.glob("replan_*/*"))
        if p.name in ("response.txt", "control.py", "actions.txt", "errors.json")
    }


def test_it_is_a_gym_wrapper_with_a_program_action_and_the_model_view_as_observation():
    env = gym.make("VLCP/Kitchen-v0")
    with ReplanWrapper(env, model="vlcp/scripted", K=50) as agent:
        assert isinstance(agent, gym.Wrapper)
        obs, info = agent.reset(seed=0)
        assert agent.observation_space.contains(obs) and agent.action_space.contains("# control\n...")
        assert obs["images"]["agentview"].shape == (224, 224, 3) and obs["images"]["agentview"].dtype == np.uint8
        assert json.loads(obs["state"])["step"] == 0 and obs["errors"] == ""
        assert info["messages"][0]["role"] == "system" and info["messages"][-1]["role"] == "user"


def test_step_none_gives_the_same_result_and_logs_as_run_episode(module_soup_env, tmp_path):
    with ReplanWrapper(module_soup_env, "vlcp/scripted", K=50, log_dir=tmp_path / "a") as agent:
        expected = agent.run_episode(seed=1)
    with ReplanWrapper(module_soup_env, "vlcp/scripted", K=50, log_dir=tmp_path / "b") as agent:
        obs, info = agent.reset(seed=1)
        blocks, total = [], 0.0
        while True:
            obs, reward, terminated, truncated, info = agent.step(None)
            blocks.append(info["block"])
            total += reward
            if terminated or truncated:
                break
        got = agent.result
    assert expected.success and got.success and total == 1.0
    keep = ("success", "steps", "replans", "reply_errors", "runtime_errors", "skills_written", "fallback_steps")
    assert [getattr(got, k) for k in keep] == [getattr(expected, k) for k in keep]
    assert got.usage.prompt_tokens == expected.usage.prompt_tokens
    assert _logs(got.log_dir) == _logs(expected.log_dir)
    assert [b["start"] for b in blocks] == list(range(0, got.steps, 50)) and blocks[-1]["end"] == got.steps
    assert all(b["reply_ok"] and b["code"] and "actions" in b for b in blocks)


def test_it_composes_with_time_limit_record_episode_statistics_and_check_env(module_soup_env, tmp_path):
    agent = ReplanWrapper(module_soup_env, model=None, K=10, log_dir=tmp_path)
    wrapped = RecordEpisodeStatistics(TimeLimit(agent, max_episode_steps=3))
    wrapped.reset(seed=0)
    reply = control_reply(HOLD)
    done, n = False, 0
    while not done:
        _, _, terminated, truncated, info = wrapped.step(reply)
        done, n = terminated or truncated, n + 1
    assert n == 3 and truncated and info["episode"]["l"] == 3 and info["step"] == 30
    # check_env: spaces, seeding determinism, step API. Skipped: the render check (the wrapper
    # renders the views into its observation instead) -- a Text action has nothing else to skip.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(agent, skip_render_check=True)
    agent.close()


def test_a_caller_written_program_solves_an_object_picks_task(tmp_path):
    env = gym.make("VLCP/ObjectPicks-v0", task="alphabet_soup")
    with ReplanWrapper(env, model=None, K=500, log_dir=tmp_path) as agent:
        obs, info = agent.reset(seed=0)
        obs, reward, terminated, truncated, info = agent.step(code_as_action.write_program(obs, info))
    assert terminated and info["success"] and reward == 1.0
    assert agent.result.replans == 1 and agent.result.model == "caller"

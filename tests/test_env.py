"""The foundation: spaces, determinism, observations, Jacobians, rendering, the expert."""

import subprocess
import sys

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from agents import ScriptedExpert, run_policy_episode
from skills_lib.skills.pick_place import PickPlace
from vlcp_gym.task_lookup import UnknownTaskError


def test_check_env_passes(soup_env):
    check_env(soup_env.unwrapped, skip_render_check=False)


def test_quickstart_from_the_issue(soup_env):
    obs, info = soup_env.reset(seed=0)
    assert soup_env.observation_space.contains(obs)
    obs, reward, terminated, truncated, info = soup_env.step(soup_env.action_space.sample())
    views = soup_env.unwrapped.render_views()
    assert set(views) == {"agentview", "sideview", "wrist"}
    assert all(v.shape == (224, 224, 3) and v.dtype == np.uint8 for v in views.values())
    assert info["instruction"] == "pick up the alphabet soup and place it in the basket"
    assert info["predicates"] == {"In(alphabet_soup_1, basket_1_contain_region)": False}
    assert soup_env.spec.max_episode_steps == 500


def _rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    states = [env.unwrapped.data.qpos.copy()]
    for action in actions:
        env.step(action)
        states.append(env.unwrapped.data.qpos.copy())
    return np.array(states)


def test_same_seed_same_trajectory_and_different_seeds_differ(soup_env):
    rng = np.random.default_rng(3)
    home = soup_env.reset(seed=0)[0]["arm_qpos"]
    actions = [np.append(home + rng.normal(0, 0.05, 7), rng.uniform()) for _ in range(20)]
    first, again = _rollout(soup_env, 7, actions), _rollout(soup_env, 7, actions)
    np.testing.assert_array_equal(first, again)
    other = _rollout(soup_env, 8, actions)
    assert not np.allclose(first[0], other[0]), "a different seed must give different placements"


def test_initial_states_are_randomized_and_at_rest(soup_env):
    positions = []
    for seed in range(5):
        obs, _ = soup_env.reset(seed=seed)
        positions.append(obs["objects"]["alphabet_soup_1"][:3])
        speeds = np.abs(soup_env.unwrapped.data.qvel[9:]).max()
        assert speeds < 0.05
    assert np.ptp(np.array(positions)[:, :2], axis=0).min() > 0.01


def test_observation_arrays_do_not_share_memory_with_the_simulator(soup_env):
    obs, _ = soup_env.reset(seed=0)
    data = soup_env.unwrapped.data
    sim_arrays = [data.qpos, data.qvel, data.ctrl, data.site_xpos, data.site_xmat, data.xpos, data.xquat, data.xmat]
    flat = [obs[k] for k in obs if not isinstance(obs[k], dict)]
    flat += list(obs["objects"].values()) + list(obs["object_extents"].values()) + list(obs["regions"].values())
    for arr in flat:
        assert not any(np.shares_memory(arr, other) for other in flat if other is not arr)
        assert not any(np.shares_memory(arr, sim) for sim in sim_arrays)
    before = data.qpos.copy()
    for arr in flat:
        arr[...] = 123.0
    np.testing.assert_array_equal(data.qpos, before)
    again = soup_env.unwrapped._observation()
    for key in ("ee_jacobian", "arm_qvel", "arm_ctrl", "gripper_ctrl"):
        assert not np.shares_memory(again[key], obs[key])
    assert not np.shares_memory(again["regions"]["basket_1_contain_region"], obs["regions"]["basket_1_contain_region"])


def test_observations_are_not_constant(soup_env):
    obs0, _ = soup_env.reset(seed=0)
    action = np.append(obs0["arm_qpos"] + 0.1, 0.0)
    for _ in range(5):
        obs, *_ = soup_env.step(action)
    for key in ("arm_qpos", "arm_qvel", "ee_pos", "ee_jacobian", "gripper_opening"):
        assert not np.allclose(obs[key], obs0[key]), key


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ee_jacobian_matches_finite_differences(soup_env, seed):
    env = soup_env.unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(seed)
    model, data = env.model, env.data
    lo, hi = env._arm_lo, env._arm_hi
    q = rng.uniform(lo + 0.2, hi - 0.2)
    data.qpos[env._arm_qadr] = q
    mujoco.mj_forward(model, data)
    obs = env._observation()

    def tcp(qa):
        data.qpos[env._arm_qadr] = qa
        mujoco.mj_kinematics(model, data)
        return data.site_xpos[env._tcp].copy(), data.site_xmat[env._tcp].reshape(3, 3).copy()

    eps = 1e-6
    jac_p, jac_r = np.zeros((3, 7)), np.zeros((3, 7))
    _, rot0 = tcp(q)
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = eps
        (p_plus, r_plus), (p_minus, _) = tcp(q + dq), tcp(q - dq)
        jac_p[:, i] = (p_plus - p_minus) / (2 * eps)
        skew = (r_plus @ rot0.T - np.eye(3)) / eps  # small rotation = I + [w]x
        jac_r[:, i] = [skew[2, 1], skew[0, 2], skew[1, 0]]
    np.testing.assert_allclose(obs["ee_jacobian"], jac_p, atol=1e-6)
    np.testing.assert_allclose(obs["ee_jacobian_rot"], jac_r, atol=1e-4)


def test_ee_quat_is_the_tcp_orientation(soup_env):
    obs, _ = soup_env.reset(seed=0)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, obs["ee_quat"])
    rot = rot.reshape(3, 3)
    np.testing.assert_allclose(rot[:, 2], [0, 0, -1], atol=0.02)  # pointing down at home
    np.testing.assert_allclose(abs(rot[1, 1]), 1.0, atol=0.02)  # fingers travel along y


def test_images_differ_between_cameras_and_are_upright(soup_env):
    soup_env.reset(seed=0)
    views = soup_env.unwrapped.render_views()
    for name, image in views.items():
        assert image.std() > 10, f"{name} looks constant"
    names = list(views)
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            assert np.abs(views[names[i]].astype(int) - views[names[j]]).mean() > 10
    agent = views["agentview"].astype(float)
    # Upright: the pale wall is at the top of the frame, the brown floor at the bottom.
    assert agent[:10].mean() > agent[-10:].mean() + 30
    assert soup_env.render().shape == (224, 224, 3)
    small = soup_env.unwrapped.render_views(["sideview"], width=96, height=64)
    assert small["sideview"].shape == (64, 96, 3)
    with pytest.raises(ValueError, match="unknown camera"):
        soup_env.unwrapped.render_views(["frontview"])


def test_actions_are_validated_and_clipped(soup_env):
    obs, _ = soup_env.reset(seed=0)
    with pytest.raises(ValueError, match="8 finite numbers"):
        soup_env.step(np.zeros(7))
    with pytest.raises(ValueError, match="8 finite numbers"):
        soup_env.step(np.full(8, np.nan))
    soup_env.step(np.full(8, 100.0))
    ctrl = soup_env.unwrapped.data.ctrl
    np.testing.assert_allclose(ctrl[:7], soup_env.unwrapped._arm_hi)
    np.testing.assert_allclose(ctrl[7:9], 0.04)


def test_expert_solves_alphabet_soup_in_ten_of_ten_seeds():
    """docs/tasks.md (benchmarks/expert_solvability.py) records 10/10 for alphabet_soup."""
    env = gym.make("VLCP/ObjectPicks-v0", task="alphabet_soup")
    expert = ScriptedExpert(env.unwrapped.task)
    results = [run_policy_episode(env, expert, seed) for seed in range(10)]
    assert [seed for seed, r in enumerate(results) if not r.success] == []
    for r in results:
        assert r.info["predicates"]["In(alphabet_soup_1, basket_1_contain_region)"]
        assert r.steps < 200  # 97-121 steps today; the horizon is 500


def test_a_grasp_that_misses_is_detected_and_retried(soup_env):
    obs, info = soup_env.reset(seed=0)
    pick = PickPlace("alphabet_soup_1", place_pos=[0.0, -0.2, 0.2], grasp_offset=(0.0, 0.09, 0.0))
    for _ in range(120):
        action = pick.step(obs)
        if pick.misses:
            break
        obs, *_ = soup_env.step(action)
    assert pick.misses == 1 and pick.phase == "approach"
    assert obs["gripper_opening"][0] < 0.004  # the closed fingers met: nothing between them
    assert obs["objects"]["alphabet_soup_1"][2] < 0.06  # still on the floor


def test_held_object_is_lifted_and_does_not_slip(soup_env):
    obs, _ = soup_env.reset(seed=1)
    pick = PickPlace("alphabet_soup_1", place_pos=[0.0, -0.2, 0.2])
    while pick.phase not in ("carry",):
        obs, *_ = soup_env.step(pick.step(obs))
    z0 = obs["objects"]["alphabet_soup_1"][2] - obs["ee_pos"][2]
    hold = np.append(obs["arm_ctrl"], 0.0)
    for _ in range(40):  # two seconds holding still
        obs, *_ = soup_env.step(hold)
    assert obs["objects"]["alphabet_soup_1"][2] > 0.15
    slip = z0 - (obs["objects"]["alphabet_soup_1"][2] - obs["ee_pos"][2])
    assert abs(slip) < 0.005


def test_unknown_task_suggests_the_closest_name():
    with pytest.raises(UnknownTaskError, match="did you mean 'alphabet_soup'"):
        gym.make("VLCP/ObjectPicks-v0", task="alphabet_soupp")


def test_import_is_light():
    """``import vlcp_gym`` registers and loads nothing heavy; its time is measured by
    benchmarks/import_time.py (docs/benchmarks.md), not asserted here: timings flake under load."""
    code = (
        "import sys; import vlcp_gym; "
        "print([m for m in ('litellm', 'agents', 'skills_lib', 'mujoco') if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["[]"]


def test_composes_with_gymnasium_vector_envs():
    envs = gym.make_vec("VLCP/ObjectPicks-v0", num_envs=2, vectorization_mode="sync", task="alphabet_soup")
    obs, info = envs.reset(seed=[0, 1])
    assert obs["ee_jacobian"].shape == (2, 3, 7)
    assert not np.allclose(obs["objects"]["alphabet_soup_1"][0], obs["objects"]["alphabet_soup_1"][1])
    obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
    assert reward.shape == (2,) and info["success"].shape == (2,)
    envs.close()

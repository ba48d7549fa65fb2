"""The Kitchen family: all 46 tasks build, reset, step and are solved by the expert;
drawers, doors and knobs move, stay put and flip their predicates at the thresholds."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import vlcp_gym  # noqa: F401
from agents import ScriptedExpert, run_policy_episode
from skills_lib.skills.articulated import HandleMove, handle_axis, slide_path, turn_path
from vlcp_gym.articulation import UnknownPartError
from vlcp_gym.fixtures import UnknownFixtureError, all_fixtures, get_fixture
from vlcp_gym.task_lookup import tasks_of

KITCHEN = tasks_of("Kitchen")
SCENES = sorted({t.scene for t in KITCHEN})
FIRST_OF_SCENE = [next(t for t in KITCHEN if t.scene == s) for s in SCENES]


def make(task: str, **kw) -> gym.Env:
    return gym.make("VLCP/Kitchen-v0", task=task, **kw)


def test_family_has_46_tasks_30_in_the_sweep():
    assert len(KITCHEN) == 46 and len(SCENES) == 10
    assert sum(t.vlcp57 for t in KITCHEN) == 30


@pytest.mark.parametrize("task", KITCHEN, ids=lambda t: t.name)
def test_task_resets_unsolved_and_steps(task):
    env = make(task.name)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert info["success"] is False
    goal_names = {f"{p[0]}({', '.join(p[1:])})" for p in task.goal}
    assert set(info["predicates"]) == goal_names
    unwrapped = env.unwrapped
    for instance in task.objects:  # everything rests where it was put
        assert obs["objects"][instance][2] > 0.0, f"{instance} fell through"
        assert unwrapped.scene_state.speed(unwrapped.scene_state.body_id(instance)) < 0.05
    obs, _, _, _, info = env.step(np.append(obs["arm_ctrl"], 1.0))
    assert env.observation_space.contains(obs) and set(info["predicates"]) == goal_names
    env.close()


@pytest.mark.parametrize("task", FIRST_OF_SCENE, ids=lambda t: t.scene)
def test_check_env_and_render(task):
    env = make(task.name, render_mode="rgb_array", width=96, height=96)
    check_env(env.unwrapped, skip_render_check=True)
    env.reset(seed=1)
    image = env.render()
    assert image.shape == (96, 96, 3) and image.std() > 10
    env.close()


def test_initial_joint_states_follow_init():
    obs, info = make("KITCHEN_SCENE10_close_the_top_drawer_of_the_cabinet").reset(seed=3)
    assert 0.19 <= obs["fixtures"]["wooden_cabinet_1_top_drawer"][0] <= 0.21
    assert obs["fixtures"]["wooden_cabinet_1_bottom_drawer"][0] == pytest.approx(0.0, abs=1e-3)
    obs, _ = make("KITCHEN_SCENE8_turn_off_the_stove").reset(seed=0)
    assert obs["fixtures"]["flat_stove_1_knob"][0] >= 0.9
    obs, _ = make("KITCHEN_SCENE6_close_the_microwave").reset(seed=0)
    assert obs["fixtures"]["microwave_1_door"][0] >= 1.3


@pytest.mark.parametrize(
    "task, joint",
    [
        ("KITCHEN_SCENE1_open_the_top_drawer_of_the_cabinet", "wooden_cabinet_1_top_drawer"),
        ("KITCHEN_SCENE5_close_the_top_drawer_of_the_cabinet", "white_cabinet_1_top_drawer"),
        ("KITCHEN_SCENE7_open_the_microwave", "microwave_1_door"),
        ("KITCHEN_SCENE6_close_the_microwave", "microwave_1_door"),
        ("KITCHEN_SCENE3_turn_on_the_stove", "flat_stove_1_knob"),
        ("KITCHEN_SCENE8_turn_off_the_stove", "flat_stove_1_knob"),
    ],
)
def test_predicates_flip_at_documented_thresholds(task, joint):
    env = make(task).unwrapped
    env.reset(seed=0)
    name = next(iter(env.goal.checks))
    head = name.split("(")[0]
    part = next(p for j, p in env.fixtures.parts(name[len(head) + 1 : -1]) if j == joint)
    adr = env.model.joint(joint).qposadr[0]
    bound = part.open_at if head in ("Open", "Turnon") else part.closed_at
    below, above = bound - 1e-3, bound + 1e-3
    for q, expected in [(below, head in ("Close", "Turnoff")), (above, head in ("Open", "Turnon"))]:
        env.data.qpos[adr] = q
        mujoco.mj_forward(env.model, env.data)
        assert env.goal.evaluate()[name] is expected, (q, name)


def test_parts_stay_where_they_are_left():
    env = make("KITCHEN_SCENE1_open_the_top_drawer_of_the_cabinet").unwrapped
    obs, _ = env.reset(seed=0)
    adr = env.model.joint("wooden_cabinet_1_middle_drawer").qposadr[0]
    env.data.qpos[adr] = 0.1
    for _ in range(40):
        obs, *_ = env.step(np.append(obs["arm_ctrl"], 1.0))
    assert obs["fixtures"]["wooden_cabinet_1_middle_drawer"][0] == pytest.approx(0.1, abs=2e-3)


@pytest.mark.parametrize(
    "task, part, path, moved",
    [
        (
            "KITCHEN_SCENE1_open_the_bottom_drawer_of_the_cabinet",
            "wooden_cabinet_1_bottom_drawer",
            lambda obs: slide_path(handle_axis(obs, "wooden_cabinet_1_bottom_drawer"), 0.08),
            lambda q: q > 0.06,
        ),
        ("KITCHEN_SCENE3_turn_on_the_stove", "flat_stove_1_knob", lambda obs: turn_path(0.7), lambda q: q > 0.5),
    ],
)
def test_handle_move_drives_the_joint(task, part, path, moved):
    env = make(task)
    obs, _ = env.reset(seed=2)
    skill = HandleMove(part, steps=40, make_path=path)
    for _ in range(250):
        if skill.phase == "done":
            break
        obs, *_ = env.step(skill.step(obs))
    assert skill.phase == "done" and moved(obs["fixtures"][part][0])


@pytest.mark.parametrize("task", KITCHEN, ids=lambda t: t.name)
def test_expert_solves(task):
    env = make(task.name)
    for seed in (0, 1):
        result = run_policy_episode(env, ScriptedExpert(env.unwrapped.task), seed=seed)
        assert result.success, (seed, result.info["predicates"])
    env.close()


def test_sites_and_errors():
    obs, _ = make("KITCHEN_SCENE7_open_the_microwave").reset(seed=0)
    sites = obs["fixture_sites"]
    assert {
        "microwave_1_door_handle",
        "microwave_1_door_handle_end",
        "microwave_1_door_hinge",
        "microwave_1_top_side",
    } <= set(sites)
    assert sites["microwave_1_top_side"][2] == pytest.approx(2 * get_fixture("microwave").half_extents[2], abs=1e-6)
    assert set(all_fixtures()) >= {
        "wooden_cabinet",
        "white_cabinet",
        "microwave",
        "flat_stove",
        "wine_rack",
        "wooden_two_layer_shelf",
    }
    with pytest.raises(UnknownFixtureError, match="not in the fixture library"):
        get_fixture("fridge")
    env = make("KITCHEN_SCENE7_open_the_microwave").unwrapped
    with pytest.raises(UnknownPartError, match="neither a fixture nor a region"):
        env.fixtures.parts("microwave_1_top_side")


def test_reset_is_deterministic_and_randomized():
    env = make("KITCHEN_SCENE10_put_the_black_bowl_in_the_top_drawer_of_the_cabinet")
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    c, _ = env.reset(seed=6)
    for key in ("fixtures", "objects"):
        for name in a[key]:
            np.testing.assert_array_equal(a[key][name], b[key][name])
    assert not np.allclose(a["objects"]["akita_black_bowl_1"], c["objects"]["akita_black_bowl_1"])
    assert a["fixtures"]["wooden_cabinet_1_top_drawer"][0] != c["fixtures"]["wooden_cabinet_1_top_drawer"][0]


def test_observation_carries_the_fixture_geometry_the_planner_reads():
    """Parts, thresholds, extents, riding regions and the robot's base are obs keys (exact under
    noise, absent under vision), and the prompt's JSON state carries them to the scripted coder."""
    from agents.expert import ScriptedExpert
    from agents.scripted_reading import pseudo_obs
    from agents.state import numeric_summary
    from vlcp_gym.scene import ROBOT_BASE

    task = "KITCHEN_SCENE10_put_the_black_bowl_in_the_top_drawer_of_the_cabinet"
    env = make(task)
    obs, _ = env.reset(seed=0)
    cabinet = get_fixture("wooden_cabinet")
    part = obs["fixture_parts"]["wooden_cabinet_1_top_drawer"]
    library = next(p for p in cabinet.parts if p.name == "top_drawer")
    assert part["kind"] == "drawer" and part["open_at"][0] == library.open_at
    assert part["closed_at"][0] == library.closed_at and list(part["range"]) == [0.0, library.travel]
    assert obs["fixture_regions"]["wooden_cabinet_1_top_region"] == "wooden_cabinet_1_top_drawer"
    np.testing.assert_array_equal(obs["fixture_extents"]["wooden_cabinet_1"], cabinet.half_extents)
    np.testing.assert_array_equal(obs["robot_base"], ROBOT_BASE)
    noisy, _ = make(task, perception="noisy").reset(seed=0)
    for key in ("robot_base", "fixture_extents", "fixture_parts", "fixture_regions"):
        assert str(noisy[key]) == str(obs[key]), key
    vision, _ = make(task, perception="vision").reset(seed=0)
    assert not {"robot_base", "fixture_extents", "fixture_parts", "fixture_regions"} & set(vision)

    # The planner on the pseudo-observation rebuilt from the prompt's JSON plans what it plans on obs.
    expert = ScriptedExpert(env.unwrapped.task)
    expert.reset(obs, {})
    rebuilt = pseudo_obs(numeric_summary(obs, 0, 1.0, False))
    for goal in expert.goals:
        a, b = expert.subtask(goal, obs).spec(), expert.subtask(goal, rebuilt).spec()
        assert a.keys() == b.keys()
        for key, value in a.items():
            if isinstance(value, (str, tuple)) or value is None:
                assert value == b[key], key
            else:
                np.testing.assert_allclose(np.asarray(value, float), np.asarray(b[key], float), atol=2e-3)
    env.close()

"""Task suite III: Study, LIBERO-10 (``Long``), LIBERO-Goal and LIBERO-Spatial.

Their families and ids, the new objects and fixtures, the layouts (Spatial's relations
hold at reset, objects started on others settle there), the goals' predicates and the
expert on a few seeds (the benchmark runs ten: ``docs/tasks.md``).
"""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import vlcp_gym  # noqa: F401
from agents import ScriptedExpert, run_policy_episode
from vlcp_gym.fixtures import get_fixture
from vlcp_gym.task_lookup import resolve_task, tasks_of

NEW = ("Study", "Long", "Goal", "Spatial")


def make(task: str, **kw) -> gym.Env:
    spec = resolve_task(task)
    return gym.make(f"VLCP/{spec.family}-v0", task=spec.name, **kw)


def test_families_have_libero_s_tasks():
    study, long, goal, spatial = (tasks_of(f) for f in NEW)
    assert len(study) == 17 and {t.scene for t in study} == {f"STUDY_SCENE{i}" for i in range(1, 5)}
    # LIBERO-10 is two subgoals a task but for the caddy task, whose BDDL goal is one predicate.
    single = [t.alias for t in long if len(t.goal) < 2]
    assert len(long) == 10 and single == ["long_study1_pick_book_place_back_compartment_caddy"]
    assert len(goal) == 10 and len({t.scene for t in goal}) == 1 and len({t.init for t in goal}) == 1
    assert len({t.goal for t in goal}) == 10
    assert len(spatial) == 10 and len({t.scene for t in spatial}) == 1
    assert len({tuple(t.objects.items()) for t in spatial}) == 1
    assert len({t.init for t in spatial}) == 10
    assert {t.goal for t in spatial} == {(("On", "akita_black_bowl_1", "plate_1"),)}
    assert resolve_task("spatial_on_cookie_box").family == "Spatial"
    assert gym.make("VLCP/put_the_bowl_on_the_plate-v0").unwrapped.task.alias == "goal_put_bowl_plate"


@pytest.mark.parametrize("family", NEW)
def test_check_env_one_task_per_family(family):
    env = gym.make(f"VLCP/{family}-v0", width=64, height=64)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_desk_caddy_compartments_are_walled_regions():
    caddy = get_fixture("desk_caddy")
    keys = {f"{side}_contain_region" for side in ("front", "back", "left", "right")}
    assert keys <= set(caddy.regions)
    env = make("study1_pick_book_place_front_compartment_caddy").unwrapped
    env.reset(seed=0)
    m, d = env.model, env.data
    sites = {k: d.site_xpos[m.site(f"desk_caddy_1_{k}").id].copy() for k in keys}
    # A ray down each compartment's middle meets its floor; one between two compartments meets a wall.
    geom = np.zeros(1, np.int32)
    for key, floor in sites.items():
        hit = 0.2 - mujoco.mj_ray(m, d, np.array([*floor[:2], 0.2]), np.array([0.0, 0, -1]), None, 1, -1, geom)
        assert hit == pytest.approx(floor[2], abs=2e-3), key
    between = (sites["left_contain_region"] + sites["right_contain_region"]) / 2
    hit = 0.2 - mujoco.mj_ray(m, d, np.array([*between[:2], 0.2]), np.array([0.0, 0, -1]), None, 1, -1, geom)
    assert hit > floor[2] + 0.05, "no divider between the left and right compartments"


def _put(env, name, xyz, settle=1.0):
    u = env.unwrapped
    m, d = u.model, u.data
    adr, dof = u._object_qadr[name], m.jnt_dofadr[m.body(name).jntadr[0]]
    d.qpos[adr : adr + 7] = [*xyz, 1, 0, 0, 0]
    d.qvel[dof : dof + 6] = 0
    mujoco.mj_step(m, d, nstep=int(settle / m.opt.timestep))
    mujoco.mj_forward(m, d)
    return u.goal.evaluate()


def test_book_in_a_compartment_and_mug_beside_the_caddy():
    env = make("study1_pick_book_place_left_compartment_caddy")
    env.reset(seed=0)
    u = env.unwrapped
    site = u.data.site_xpos[u.model.site("desk_caddy_1_left_contain_region").id]
    other = u.data.site_xpos[u.model.site("desk_caddy_1_right_contain_region").id]
    key = "In(black_book_1, desk_caddy_1_left_contain_region)"
    assert _put(env, "black_book_1", site + [0, 0, 0.02])[key]
    assert not _put(env, "black_book_1", other + [0, 0, 0.02])[key]
    env = make("study1_pick_yellow_white_mug_place_right_caddy")
    env.reset(seed=0)
    region = env.unwrapped.layout.regions["study_table_desk_caddy_right_region"]
    key = "On(white_yellow_mug_1, study_table_desk_caddy_right_region)"
    assert _put(env, "white_yellow_mug_1", (*region.center, 0.05))[key]


def test_stacking_and_front_of_the_stove():
    env = make("goal_put_cream_cheese_bowl")
    env.reset(seed=0)
    bowl = env.unwrapped.data.xpos[env.unwrapped._object_ids["akita_black_bowl_1"]].copy()
    assert _put(env, "cream_cheese_1", bowl + [0, 0, 0.06])["On(cream_cheese_1, akita_black_bowl_1)"]
    env = make("goal_push_plate_front_stove")
    env.reset(seed=0)
    front = env.unwrapped.layout.regions["main_table_stove_front_region"]
    key = "On(plate_1, main_table_stove_front_region)"
    assert _put(env, "plate_1", (*front.center, 0.01))[key]
    assert not _put(env, "plate_1", (front.center[0] + 0.2, front.center[1] + 0.2, 0.01))[key]


def _xy(obs, name):
    return obs["objects"][name][:2]


def _nearest(obs, name, among):
    return min(among, key=lambda other: np.linalg.norm(_xy(obs, name) - _xy(obs, other)))


SPATIAL_CHECKS = {
    "spatial_between_plate_ramekin": lambda o, u: _between(o, "plate_1", "glazed_rim_porcelain_ramekin_1"),
    "spatial_next_to_ramekin": lambda o, u: _next_to(o, "glazed_rim_porcelain_ramekin_1"),
    "spatial_next_to_cookie_box": lambda o, u: _next_to(o, "cookies_1"),
    "spatial_next_to_plate": lambda o, u: _next_to(o, "plate_1"),
    "spatial_on_cookie_box": lambda o, u: _on(o, "cookies_1"),
    "spatial_on_ramekin": lambda o, u: _on(o, "glazed_rim_porcelain_ramekin_1"),
    "spatial_from_table_center": lambda o, u: (
        np.linalg.norm(_xy(o, "akita_black_bowl_1") - u.layout.regions["main_table_table_center"].center) < 0.02
    ),
    "spatial_on_stove": lambda o, u: _on_fixture(o, u, "flat_stove_1_cook_region"),
    "spatial_on_wooden_cabinet": lambda o, u: _on_fixture(o, u, "wooden_cabinet_1_top_side"),
    "spatial_in_top_drawer_of_wooden_cabinet": lambda o, u: _on_fixture(o, u, "wooden_cabinet_1_top_region"),
}
OTHERS = ("akita_black_bowl_2", "cookies_1", "glazed_rim_porcelain_ramekin_1", "plate_1")


def _between(obs, a, b):
    p, qa, qb = _xy(obs, "akita_black_bowl_1"), _xy(obs, a), _xy(obs, b)
    t = float((p - qa) @ (qb - qa)) / float((qb - qa) @ (qb - qa))
    return 0.2 < t < 0.8 and np.linalg.norm(p - (qa + t * (qb - qa))) < 0.03


def _next_to(obs, what):
    return (
        _nearest(obs, "akita_black_bowl_1", OTHERS) == what
        and np.linalg.norm(_xy(obs, "akita_black_bowl_1") - _xy(obs, what)) < 0.25
    )


def _on(obs, what):
    bowl, below = obs["objects"]["akita_black_bowl_1"], obs["objects"][what]
    return np.linalg.norm(bowl[:2] - below[:2]) < 0.02 and bowl[2] > below[2] + obs["object_extents"][what][2]


def _on_fixture(obs, u, region):
    from vlcp_gym.predicates import _in_box, _owner_region

    owner, box = _owner_region(u.scene_state, u.task, region)
    return _in_box(u.scene_state, u.scene_state.body_id("akita_black_bowl_1"), u.scene_state.body_id(owner), box)


@pytest.mark.parametrize("alias", sorted(SPATIAL_CHECKS))
def test_spatial_bowl_stands_where_its_name_says(alias):
    env = make(alias)
    u = env.unwrapped
    for seed in (0, 7):
        obs, _ = env.reset(seed=seed)
        where = {k: np.round(v[:3], 3) for k, v in obs["objects"].items()}
        assert SPATIAL_CHECKS[alias](obs, u), f"seed {seed}: {where}"
        # Both bowls upright: an object started on another settled there, level.
        for bowl in ("akita_black_bowl_1", "akita_black_bowl_2"):
            assert np.hypot(*obs["objects"][bowl][4:6]) < 0.05, f"seed {seed}: {bowl} tilts"


def test_drawer_started_open_holds_its_bowl():
    env = make("spatial_in_top_drawer_of_wooden_cabinet")
    obs, _ = env.reset(seed=3)
    assert obs["fixtures"]["wooden_cabinet_1_top_drawer"][0] > 0.18
    assert obs["objects"]["akita_black_bowl_1"][2] > 0.25  # in the drawer, not on the table


@pytest.mark.parametrize(
    "alias",
    [
        "study2_pick_book_place_back_compartment_caddy",
        "study4_pick_book_right_place_under_cabinet_shelf",
        "long_kitchen4_put_black_bowl_bottom_drawer_cabinet_close",
        "long_living2_put_both_alphabet_soup_tomato_sauce_basket",
        "goal_push_plate_front_stove",
        "goal_open_top_drawer_put_bowl_inside",
        "spatial_on_cookie_box",
        "spatial_in_top_drawer_of_wooden_cabinet",
    ],
)
def test_expert_solves_new_goal_types(alias):
    env = make(alias)
    result = run_policy_episode(env, ScriptedExpert(env.unwrapped.task), seed=2)
    assert result.success, result.info["predicates"]
    env.close()


def test_book_into_the_shelf_s_top_layer_with_a_leaning_hand():
    """The upright wrist would meet the board over the layer: the plan leans the hand."""
    env = make("study4_pick_book_middle_place_cabinet_shelf")
    expert = ScriptedExpert(env.unwrapped.task)
    obs, info = env.reset(seed=3)
    expert.reset(obs, info)
    machine = expert.subtask(expert.goals[0], obs)
    assert abs(machine.tilt) == pytest.approx(0.5) and machine.insert.any()
    assert run_policy_episode(env, ScriptedExpert(env.unwrapped.task), seed=3).success
    env.close()


def test_a_leaning_move_resumed_every_50_steps_still_fills_the_top_layer():
    """A new program every 50 steps re-plans the move and resumes it from the observation (the
    scripted coder's replans): the slide in at about the carry height is picked up, not redone."""
    from skills_lib.skills.pick_place import PickPlace

    env = make("study4_pick_book_middle_place_cabinet_shelf")
    obs, info = env.reset(seed=0)
    expert = ScriptedExpert(env.unwrapped.task)
    expert.reset(obs, info)
    for step in range(500):
        if step % 50 == 0:
            machine = PickPlace(**expert.subtask(expert.goals[0], obs).spec(), resume=step > 0)
        obs, _, done, _, info = env.step(machine.step(obs))
        if done:
            break
    assert info["success"], info["predicates"]
    env.close()


def test_bench_suites_take_the_new_families_and_libero130():
    from vlcp_bench.jobs import SUITES, resolve_suite

    assert {"libero130", *NEW} <= set(SUITES)
    assert len(resolve_suite(["libero130"])) == 130 and len(resolve_suite(["vlcp57"])) == 57
    assert {t.family for t in resolve_suite(["Long", "Spatial"])} == {"Long", "Spatial"}

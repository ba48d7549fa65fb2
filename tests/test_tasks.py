"""The task suite: every task of every family makes, resets and steps (one cheap test each);
the Object Picks and Living Room tasks in depth (objects, predicates, ids, the expert)."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import vlcp_gym
from agents import ScriptedExpert, run_policy_episode
from tasks import FAMILIES as ALL_FAMILIES
from tasks import all_tasks, predicate_name
from vlcp_gym.objects import all_objects, get_object
from vlcp_gym.placement import sample_placements
from vlcp_gym.task_lookup import UnknownTaskError, reframed_instruction, resolve_task, task_env_id, tasks_of

FAMILIES = ("ObjectPicks", "LivingRoom")
TASKS = [t for family in FAMILIES for t in tasks_of(family)]
ALL_TASKS = list(all_tasks())
ONE_PER_SCENE = list({t.scene: t for t in reversed(TASKS)}.values())
MAX_PENETRATION = 0.002
"""Deepest contact (m) allowed between two props at reset."""


def _ids(tasks):
    return [t.alias for t in tasks]


@pytest.fixture(scope="module")
def envs():
    made = {}
    yield lambda task: made.setdefault(task.name, gym.make(task_env_id(task), render_mode="rgb_array"))
    for env in made.values():
        env.close()


def _prop_contacts(env):
    u = env.unwrapped
    m, d = u.model, u.data
    props = set(u._object_ids.values())
    for c in d.contact[: d.ncon]:
        b1, b2 = (int(m.geom_bodyid[g]) for g in c.geom)
        if b1 in props and b2 in props:
            yield m.body(b1).name, m.body(b2).name, float(c.dist)


@pytest.mark.parametrize("task", ALL_TASKS, ids=_ids(ALL_TASKS))
def test_every_task_makes_resets_steps_and_has_distinct_views(task):
    """All 130 tasks: the family id and the task's own id make it; it resets unsolved, with
    every goal predicate in ``info``, its props at rest; it steps; its two fixed cameras
    see different pictures."""
    env = gym.make(f"VLCP/{task.family}-v0", task=task.alias, width=48, height=48)
    assert env.unwrapped.task == task and task_env_id(task) in gym.registry
    obs, info = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    assert info["success"] is False and set(info["predicates"]) == {predicate_name(p) for p in task.goal}
    u = env.unwrapped
    assert max(u.scene_state.speed(i) for i in u._object_ids.values()) < 0.05, "props still moving after reset"
    assert all(obs["objects"][name][2] > 0.0 for name in task.objects), "a prop fell through"
    obs, reward, terminated, truncated, info = env.step(np.append(obs["arm_ctrl"], 1.0))
    assert env.observation_space.contains(obs) and reward == 0.0 and not terminated
    views = u.render_views(("agentview", "sideview"))
    a, b = (views[c].astype(float) for c in ("agentview", "sideview"))
    assert a.std() > 10 and b.std() > 10 and np.abs(a - b).mean() > 10, "the fixed views look alike"
    env.close()


@pytest.mark.parametrize("task", TASKS, ids=_ids(TASKS))
def test_task_resets_at_rest_without_interpenetration_and_steps(task, envs):
    env = envs(task)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert set(obs["objects"]) == set(task.objects)
    assert info["success"] is False
    assert set(info["predicates"]) == {predicate_name(p) for p in task.goal}
    assert not any(info["predicates"].values()), f"a goal holds at reset: {info['predicates']}"
    u = env.unwrapped
    speeds = {name: u.scene_state.speed(i) for name, i in u._object_ids.items()}
    assert max(speeds.values()) < 0.01, f"props still moving after reset: {speeds}"
    deep = [c for c in _prop_contacts(env) if c[2] < -MAX_PENETRATION]
    assert not deep, f"props interpenetrate at reset: {deep}"
    for name, category in task.objects.items():  # each prop stands upright where it was put
        z = obs["objects"][name][2]
        assert abs(z - get_object(category).half_extents[2]) < 0.01, f"{name} rests at z={z:.3f}"
    obs, reward, terminated, truncated, info = env.step(np.append(obs["arm_ctrl"], 1.0))
    assert env.observation_space.contains(obs) and reward == 0.0 and not terminated


@pytest.mark.parametrize("task", ONE_PER_SCENE, ids=[t.scene for t in ONE_PER_SCENE])
def test_check_env_and_render_one_task_per_scene(task, envs):
    env = envs(task)
    check_env(env.unwrapped, skip_render_check=True)
    env.reset(seed=0)
    image = env.render()
    assert image.shape == (224, 224, 3) and image.dtype == np.uint8
    assert image.std() > 20, "the agentview image is nearly uniform"


@pytest.mark.parametrize("task", TASKS, ids=_ids(TASKS))
def test_expert_solves_task(task, envs):
    env = envs(task)
    first = TASKS.index(task) % 5  # two seeds per task in CI; the benchmark runs ten
    for seed in (first, first + 5):
        result = run_policy_episode(env, ScriptedExpert(task), seed=seed)
        assert result.success, f"seed {seed}: {result.info['predicates']} after {result.steps} steps"


def test_reset_is_seeded_and_randomized():
    task = tasks_of("LivingRoom")[0]
    layout = vlcp_gym.env.LAYOUTS[task.scene]
    first = sample_placements(task, layout, np.random.default_rng(5))
    again = sample_placements(task, layout, np.random.default_rng(5))
    other = sample_placements(task, layout, np.random.default_rng(6))
    assert all(np.array_equal(first[k][0], again[k][0]) for k in first)
    assert not all(np.allclose(first[k][0], other[k][0]) for k in first)


@pytest.mark.parametrize(
    "category", ["basket", "wooden_tray", "akita_black_bowl", "porcelain_mug", "glazed_rim_porcelain_ramekin"]
)
def test_containers_are_hollow(category):
    """A ray down the middle of the container meets its floor, far below its rim."""
    from vlcp_gym.layouts import LAYOUTS
    from vlcp_gym.scene import build_scene

    model = get_object(category)
    m = build_scene(LAYOUTS["LIVING_ROOM_SCENE1"], {"box": category}).compile()
    d = mujoco.MjData(m)
    adr = m.jnt_qposadr[m.body("box").jntadr[0]]
    d.qpos[adr : adr + 7] = [0, 0, model.half_extents[2], 1, 0, 0, 0]
    mujoco.mj_forward(m, d)
    inside = model.regions["contain_region"].center
    start = np.array([inside[0], inside[1], 0.5])
    geom = np.zeros(1, np.int32)
    distance = mujoco.mj_ray(m, d, start, np.array([0.0, 0, -1]), None, 1, -1, geom)
    hit_z = 0.5 - distance
    assert m.body(m.geom_bodyid[geom[0]]).name == "box"
    assert hit_z < 0.4 * 2 * model.half_extents[2], f"the ray stops at z={hit_z:.3f}: not hollow"


def test_every_object_fits_the_gripper_or_has_a_rim():
    used = {category for t in TASKS for category in t.objects.values()}
    assert used <= set(all_objects())
    for category in sorted(used):
        model = get_object(category)
        narrow = 2 * min(model.half_extents[:2])
        assert narrow < 0.072 or "contain_region" in model.regions or category == "plate", category


def test_alias_and_libero_name_and_task_id_make_the_same_task():
    by_alias = gym.make("VLCP/ObjectPicks-v0", task="ketchup")
    by_name = gym.make("VLCP/ObjectPicks-v0", task="pick_up_the_ketchup_and_place_it_in_the_basket")
    by_id = gym.make("VLCP/pick_up_the_ketchup_and_place_it_in_the_basket-v0")
    assert by_alias.unwrapped.task == by_name.unwrapped.task == by_id.unwrapped.task
    living = gym.make("VLCP/LivingRoom-v0")
    assert living.unwrapped.task == tasks_of("LivingRoom")[0]


def test_unknown_task_lists_the_closest_names():
    with pytest.raises(UnknownTaskError, match="did you mean 'ketchup'"):
        gym.make("VLCP/ObjectPicks-v0", task="ketchupp")
    with pytest.raises(UnknownTaskError, match="LIVING_ROOM_SCENE2_pick_up_the_butter"):
        gym.make("VLCP/LivingRoom-v0", task="LIVING_ROOM_SCENE2_pick_up_the_buter_and_put_it_in_the_basket")


def test_list_tasks_filters_by_family_and_sweep():
    assert len(vlcp_gym.list_tasks()) == 130
    counts = {family: len(vlcp_gym.list_tasks(family)) for family in ALL_FAMILIES}
    assert counts == {
        "ObjectPicks": 10,
        "Kitchen": 46,
        "LivingRoom": 27,
        "Study": 17,
        "Long": 10,
        "Goal": 10,
        "Spatial": 10,
    }
    assert len(vlcp_gym.list_tasks(vlcp57=True)) == 57
    assert len(vlcp_gym.list_tasks("ObjectPicks")) == 10
    assert len(vlcp_gym.list_tasks("LivingRoom")) == 27
    assert len(vlcp_gym.list_tasks("LivingRoom", vlcp57=True)) == 17
    entry = vlcp_gym.list_tasks("ObjectPicks")[4]
    assert entry["alias"] == "ketchup" and entry["env_id"] in gym.registry


def test_instruction_reframing_and_override():
    env = gym.make("VLCP/ObjectPicks-v0", task="bbq_sauce", reframe_instruction=True)
    assert env.reset(seed=0)[1]["instruction"] == "put the bbq sauce in the basket"
    env = gym.make("VLCP/LivingRoom-v0", instruction="tidy up the table")
    assert env.reset(seed=0)[1]["instruction"] == "tidy up the table"
    with pytest.raises(ValueError, match="Object Picks"):
        reframed_instruction(tasks_of("LivingRoom")[0])


def _put(env, name, xy, lift=0.003):
    """Teleport ``name`` upright over ``xy``, just above whatever is below, and let it settle."""
    u = env.unwrapped
    m, d = u.model, u.data
    adr, dof = u._object_qadr[name], m.jnt_dofadr[m.body(name).jntadr[0]]
    top = max([0.0] + [p[2] + e[2] for n, (p, e) in _boxes(u).items() if n != name and np.hypot(*(p[:2] - xy)) < e[0]])
    d.qpos[adr : adr + 7] = [xy[0], xy[1], top + u._object_extents[name][2] + lift, 1, 0, 0, 0]
    d.qvel[dof : dof + 6] = 0
    mujoco.mj_step(m, d, nstep=int(1.5 / m.opt.timestep))
    mujoco.mj_forward(m, d)
    return u.goal.evaluate()


def _boxes(u):
    return {n: (u.data.xpos[i].copy(), u._object_extents[n]) for n, i in u._object_ids.items()}


def _task(family, fragment):
    return next(t for t in tasks_of(family) if fragment in t.name)


def test_on_object_needs_contact_and_a_centred_stack():
    env = gym.make(task_env_id(_task("LivingRoom", "SCENE5_put_the_red_mug_on_the_left")))
    env.reset(seed=0)
    plate = env.unwrapped.data.xpos[env.unwrapped._object_ids["plate_1"]][:2].copy()
    assert _put(env, "red_coffee_mug_1", plate) == {"On(red_coffee_mug_1, plate_1)": True}
    assert _put(env, "red_coffee_mug_1", plate + [0.0, 0.05]) == {"On(red_coffee_mug_1, plate_1)": False}


def test_on_table_region_needs_the_region_and_the_table():
    env = gym.make(task_env_id(_task("LivingRoom", "pudding_to_the_left")))
    env.reset(seed=0)
    u = env.unwrapped
    left = np.array(u.layout.regions["living_room_table_plate_left_region"].center)
    right = np.array(u.layout.regions["living_room_table_plate_right_region"].center)
    key = "On(chocolate_pudding_1, living_room_table_plate_left_region)"
    assert _put(env, "chocolate_pudding_1", left)[key]
    assert not _put(env, "chocolate_pudding_1", right)[key]


def test_stacked_bowls_nest_and_count_as_on():
    env = gym.make(task_env_id(_task("LivingRoom", "stack_the_left_bowl_on_the_right")))
    env.reset(seed=0)
    u = env.unwrapped
    below = u.data.xpos[u._object_ids["akita_black_bowl_2"]].copy()
    result = _put(env, "akita_black_bowl_1", below[:2], lift=0.01)
    assert result["On(akita_black_bowl_1, akita_black_bowl_2)"]
    above = u.data.xpos[u._object_ids["akita_black_bowl_1"]]
    assert above[2] - below[2] < get_object("akita_black_bowl").half_extents[2], "the bowls do not nest"


def test_lifted_and_gripper_contacts_at_rest():
    env = gym.make("VLCP/ObjectPicks-v0", task="milk")
    env.reset(seed=0)
    state = env.unwrapped.scene_state
    milk = state.body_id("milk_1")
    assert not state.lifted(milk) and not state.grasped(milk)
    assert state.gripper_contacts() == set() and state.resting(milk)


def test_every_task_has_a_unique_short_alias():
    aliases = [t.alias for t in all_tasks()]
    assert len(set(aliases)) == len(aliases) == 130
    spec = resolve_task("living1_pick_ketchup_put_basket")
    assert spec.name == "LIVING_ROOM_SCENE1_pick_up_the_ketchup_and_put_it_in_the_basket"
    assert all(len(t.alias) < len(t.name) for t in all_tasks())

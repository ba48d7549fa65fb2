"""The ``perception=`` option: noisy poses, vision (RGB, depth, camera geometry), masks;
goal regions and the gripper command in the observation."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import vlcp_gym  # noqa: F401
from skills_lib.skills.vision import depth_to_points, mask_points, pixel_to_world, world_to_pixel
from vlcp_gym.layouts import LAYOUTS
from vlcp_gym.perception import NOISE_POSITION_BIAS, NoiseModel, UnknownPerceptionError
from vlcp_gym.placement import quat_yaw, split_region
from vlcp_gym.task_lookup import task_env_id, tasks_of

WORLD_KEYS = {"objects", "object_extents", "fixtures", "fixture_sites"}


def soup(**kw) -> gym.Env:
    return gym.make("VLCP/ObjectPicks-v0", task="alphabet_soup", disable_env_checker=True, **kw)


def _rot(quat) -> np.ndarray:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


# ----------------------------------------------------------------------- options
def test_bad_options_are_named():
    with pytest.raises(UnknownPerceptionError, match="did you mean 'vision'"):
        soup(perception="visoin")
    with pytest.raises(ValueError, match="perception_noise is for perception='noisy'"):
        soup(perception_noise=NoiseModel())
    with pytest.raises(ValueError, match="yaw_bias"):
        NoiseModel(yaw_bias=-1.0)
    with pytest.raises(ValueError, match="unknown field"):
        soup(perception="noisy", perception_noise={"yaw": 0.1})
    with pytest.raises(ValueError, match="obs_cameras"):
        soup(perception="vision", obs_cameras=("frontview",))


@pytest.mark.parametrize("perception", ["vision", "vision+masks", "noisy"])
def test_kitchen_passes_check_env(perception):
    env = gym.make("VLCP/Kitchen-v0", perception=perception)
    check_env(env.unwrapped)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    if perception.startswith("vision"):
        assert not WORLD_KEYS & set(obs)
        assert set(obs.get("regions", {})) <= set(LAYOUTS[env.unwrapped.task.scene].regions)
    env.close()


# ----------------------------------------------------------------------- regions and gripper command
SCENE_TASKS = [
    next(t for t in tasks_of() if t.scene == s) for s in sorted({t.scene for t in tasks_of()}) if s in LAYOUTS
]


@pytest.mark.parametrize("task", SCENE_TASKS, ids=lambda t: t.scene)
def test_every_goal_region_is_in_the_observation(task):
    env = gym.make(task_env_id(task), disable_env_checker=True)
    u = env.unwrapped
    layout = u.layout
    models = {*task.objects, *u.fixtures.placed}
    named = set()
    for predicate in task.goal:
        for arg in predicate[1:]:
            owner = split_region(arg, models)[0]
            if arg in layout.regions or owner:
                named.add(arg)
    regions = u.observation_space.spaces.get("regions")
    assert named <= set(regions.spaces if regions else ()), named
    env.close()


def test_regions_locate_the_goal_box():
    env = soup()
    obs, info = env.reset(seed=0)
    row = obs["regions"]["basket_1_contain_region"]
    basket = obs["objects"]["basket_1"]
    np.testing.assert_allclose(row[6:], basket[3:])
    assert np.all(row[3:6] > 0) and np.linalg.norm(row[:2] - basket[:2]) < 0.02
    # Drop the soup at the region's centre: it comes to rest inside, and In holds.
    u = env.unwrapped
    adr = u._object_qadr["alphabet_soup_1"]
    u.data.qpos[adr : adr + 3] = row[:3] + [0, 0, 0.02]
    u.data.qvel[:] = 0
    hold = np.append(obs["arm_ctrl"], 1.0)
    for _ in range(20):
        obs, _, terminated, _, info = env.step(hold)
        if terminated:
            break
    assert info["predicates"]["In(alphabet_soup_1, basket_1_contain_region)"]
    centre = _rot(row[6:]).T @ (obs["objects"]["alphabet_soup_1"][:3] - row[:3])
    assert np.all(np.abs(centre) <= row[3:6])


def test_drawer_region_rides_on_the_drawer():
    env = gym.make(
        "VLCP/Kitchen-v0", task="KITCHEN_SCENE10_close_the_top_drawer_of_the_cabinet", disable_env_checker=True
    )
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    row = obs["regions"]["wooden_cabinet_1_top_region"]
    site = obs["fixture_sites"]["wooden_cabinet_1_top_region"]  # centre of the region's floor
    np.testing.assert_allclose(site, row[:3] - _rot(row[6:])[:, 2] * row[5], atol=1e-9)
    joint = u.model.joint("wooden_cabinet_1_top_drawer").qposadr[0]
    u.data.qpos[joint] += 0.05
    mujoco.mj_forward(u.model, u.data)
    moved = u.privileged_state()["regions"]["wooden_cabinet_1_top_region"]
    assert np.linalg.norm(moved[:3] - row[:3]) == pytest.approx(0.05, abs=1e-6)
    env.close()


def test_fixed_fixture_region_stays_right_across_resets():
    task = next(t for t in tasks_of("Kitchen") if any("flat_stove_1_cook_region" in p for p in t.goal))
    env = gym.make(task_env_id(task), disable_env_checker=True)
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        row = obs["regions"]["flat_stove_1_cook_region"]
        floor = obs["fixture_sites"]["flat_stove_1_cook_region"]
        np.testing.assert_allclose(floor, row[:3] - _rot(row[6:])[:, 2] * row[5], atol=1e-9)
    env.close()


def test_gripper_ctrl_is_the_last_command():
    env = soup()
    obs, _ = env.reset(seed=0)
    assert obs["gripper_ctrl"].shape == (1,) and obs["gripper_ctrl"][0] == 1.0
    obs, *_ = env.step(np.append(obs["arm_ctrl"], 0.3))
    assert obs["gripper_ctrl"][0] == pytest.approx(0.3)
    obs, *_ = env.step(np.append(obs["arm_ctrl"], -2.0))
    assert obs["gripper_ctrl"][0] == 0.0
    assert env.reset(seed=1)[0]["gripper_ctrl"][0] == 1.0


# ----------------------------------------------------------------------- noisy
def _errors(env, seeds):
    """Per object and seed: horizontal offset (2,), yaw offset, extent ratio (3,)."""
    pos, yaw, scale = [], [], []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        truth = env.unwrapped.privileged_state()
        for name, pose in truth["objects"].items():
            pos.append(obs["objects"][name][:3] - pose[:3])
            yaw.append(np.angle(np.exp(1j * (quat_yaw(obs["objects"][name][3:]) - quat_yaw(pose[3:])))))
            scale.append(obs["object_extents"][name] / truth["object_extents"][name])
    return np.array(pos), np.array(yaw), np.array(scale)


def test_noisy_poses_have_the_documented_bias_and_are_seeded():
    env = soup(perception="noisy")
    pos, yaw, scale = _errors(env, range(12))  # 7 objects x 12 episodes
    horizontal = np.linalg.norm(pos[:, :2], axis=1).mean()
    assert 0.011 < horizontal < 0.02  # documented: 1.2 cm an axis, a mean of 1.5 cm
    assert 0.003 < np.std(pos[:, 2]) < 0.007
    assert np.deg2rad(3) < np.std(yaw) < np.deg2rad(7.5)
    assert 0.06 < np.std(scale) < 0.14 and np.all(np.abs(scale - 1) <= 0.25 + 1e-9)
    again = _errors(env, range(12))
    np.testing.assert_array_equal(pos, again[0])
    other = _errors(env, range(12, 24))[0]
    assert np.abs(pos - other).mean() > 0.005


def test_noise_is_a_bias_plus_jitter_and_leaves_the_truth_alone():
    noisy, exact = soup(perception="noisy"), soup()
    obs, _ = noisy.reset(seed=5)
    ref, _ = exact.reset(seed=5)
    truth = noisy.unwrapped.privileged_state()
    for name in truth["objects"]:  # the same true scene as the privileged env's
        np.testing.assert_array_equal(truth["objects"][name], ref["objects"][name])
    first = {n: obs["objects"][n][:3] - truth["objects"][n][:3] for n in truth["objects"]}
    action = np.append(obs["arm_ctrl"], 1.0)
    for _ in range(5):
        obs, *_ = noisy.step(action)
        ref, *_ = exact.step(action)
    truth = noisy.unwrapped.privileged_state()
    for name in truth["objects"]:  # the bias stays; the jitter is a few mm
        drift = obs["objects"][name][:3] - truth["objects"][name][:3] - first[name]
        assert np.linalg.norm(drift) < 0.015
    for key in ("arm_qpos", "arm_qvel", "ee_pos", "ee_jacobian", "gripper_opening", "gripper_ctrl"):
        np.testing.assert_array_equal(obs[key], ref[key])  # proprioception is truthful
    row, true_row = obs["regions"]["basket_1_contain_region"], truth["regions"]["basket_1_contain_region"]
    assert 0 < np.linalg.norm(row[:3] - true_row[:3]) < 0.1
    np.testing.assert_allclose(row[6:], obs["objects"]["basket_1"][3:])  # rides on the reported basket


def test_noise_can_be_switched_off_and_covers_fixtures():
    zero = {f: 0.0 for f in NoiseModel.__dataclass_fields__ if f != "extent_clip"}
    env = gym.make(
        "VLCP/Kitchen-v0",
        task="KITCHEN_SCENE10_close_the_top_drawer_of_the_cabinet",
        perception="noisy",
        perception_noise=zero,
        disable_env_checker=True,
    )
    obs, _ = env.reset(seed=0)
    truth = env.unwrapped.privileged_state()
    for key in ("objects", "fixtures", "fixture_sites", "regions"):
        for name, value in truth[key].items():
            np.testing.assert_allclose(obs[key][name], value, atol=1e-12)
    env = gym.make(
        "VLCP/Kitchen-v0",
        task="KITCHEN_SCENE10_close_the_top_drawer_of_the_cabinet",
        perception="noisy",
        disable_env_checker=True,
    )
    obs, _ = env.reset(seed=0)
    truth = env.unwrapped.privileged_state()
    for key in ("fixtures", "fixture_sites"):
        offsets = [np.linalg.norm(obs[key][n] - v) for n, v in truth[key].items()]
        assert 0 < np.mean(offsets) < 0.1, key
    assert NoiseModel().position_bias == NOISE_POSITION_BIAS


# ----------------------------------------------------------------------- vision
@pytest.fixture(scope="module")
def vision_env():
    env = soup(perception="vision+masks")
    env.reset(seed=0)
    yield env
    env.close()


def test_vision_observation_holds_cameras_and_no_world_state(vision_env):
    obs, _ = vision_env.reset(seed=0)
    assert not WORLD_KEYS & set(obs) and "regions" not in obs
    assert set(obs["rgb"]) == {"agentview", "sideview"}
    assert obs["rgb"]["agentview"].shape == (64, 64, 3) and obs["rgb"]["agentview"].dtype == np.uint8
    assert obs["depth"]["sideview"].shape == (64, 64) and obs["depth"]["sideview"].dtype == np.float32
    assert set(obs["masks"]["agentview"]) == set(vision_env.unwrapped.task.objects)
    assert vision_env.observation_space.contains(obs)
    again = vision_env.unwrapped.camera_observation(width=64, height=64)
    np.testing.assert_array_equal(again["depth"]["agentview"], obs["depth"]["agentview"])
    big = vision_env.unwrapped.camera_observation(["sideview"], width=128, height=96)
    fx, fy, cx, cy = big["camera_intrinsics"]["sideview"]
    assert big["depth"]["sideview"].shape == (96, 128) and (cx, cy) == (63.5, 47.5) and fx == fy
    assert obs["camera_intrinsics"]["sideview"][0] == pytest.approx(fx * 64 / 96)
    wrist = soup(perception="vision", obs_cameras=("agentview", "wrist")).reset(seed=0)[0]
    assert set(wrist["rgb"]) == {"agentview", "wrist"}
    np.testing.assert_allclose(np.linalg.det(wrist["camera_rot"]["wrist"]), 1.0)


def test_a_pixel_back_projects_onto_the_known_point(vision_env):
    u = vision_env.unwrapped
    views = u.camera_observation(width=224, height=224)
    truth = u.privileged_state()
    name = "butter_1"  # a flat-topped box
    pose, half = truth["objects"][name], truth["object_extents"][name]
    top = pose[:3] + _rot(pose[3:])[:, 2] * half[2]
    for cam in ("agentview", "sideview"):
        K, pos, rot = (views[k][cam] for k in ("camera_intrinsics", "camera_pos", "camera_rot"))
        uu, vv, z = world_to_pixel(top, K, pos, rot)
        depth = views["depth"][cam][int(round(vv)), int(round(uu))]
        assert abs(depth - z) < 0.004, cam
        np.testing.assert_allclose(pixel_to_world(uu, vv, depth, K, pos, rot), top, atol=0.004)
        assert views["masks"][cam][name][int(round(vv)), int(round(uu))] == 1
        # Every pixel agrees with a ray cast through it (floor, walls, props, robot).
        points = depth_to_points(views["depth"][cam], K, pos, rot)
        errors = []
        for v in range(8, 224, 24):
            for col in range(8, 224, 24):
                ray = points[v, col] - pos
                ray /= np.linalg.norm(ray)
                geom = np.zeros(1, np.int32)
                dist = mujoco.mj_ray(u.model, u.data, pos, ray, np.array([1, 1, 1, 0, 0, 0], np.uint8), 1, -1, geom)
                if dist > 0:
                    errors.append(abs(np.linalg.norm(points[v, col] - pos) - dist))
        assert len(errors) > 50 and np.median(errors) < 0.001 and np.percentile(errors, 90) < 0.003, cam


def test_masks_cover_their_instances_only(vision_env):
    u = vision_env.unwrapped
    views = u.camera_observation(width=160, height=160)
    truth = u.privileged_state()
    for cam, masks in views["masks"].items():
        stack = np.array(list(masks.values()), dtype=int)
        assert stack.sum(axis=0).max() <= 1  # disjoint
        for name, mask in masks.items():
            if not mask.any():
                continue
            points = mask_points(
                mask,
                views["depth"][cam],
                views["camera_intrinsics"][cam],
                views["camera_pos"][cam],
                views["camera_rot"][cam],
            )
            pose, half = truth["objects"][name], truth["object_extents"][name]
            local = (points - pose[:3]) @ _rot(pose[3:])
            inside = np.all(np.abs(local) <= half + 0.01, axis=1).mean()
            assert inside > 0.95, (cam, name, inside)


def test_vision_steps_and_is_deterministic(vision_env):
    first, _ = vision_env.reset(seed=3)
    action = np.append(first["arm_ctrl"] + 0.05, 0.5)
    obs, *_ = vision_env.step(action)
    again, _ = vision_env.reset(seed=3)
    np.testing.assert_array_equal(first["rgb"]["agentview"], again["rgb"]["agentview"])
    assert np.abs(obs["depth"]["agentview"] - first["depth"]["agentview"]).max() > 0.001  # the arm moved


# ----------------------------------------------------------------------- the scripted coder's localization
def _learned_skill(name: str):
    """A learned skill of the scripted coder (``agents/prompts/skills``), imported beside the seed skills
    (its relative imports, ``.vision`` say, resolve there as in the sandbox's ``skills`` package)."""
    import importlib.util
    import sys
    from pathlib import Path

    full = f"skills_lib.skills.{name}"
    if full not in sys.modules:
        path = Path(__file__).resolve().parents[1] / "agents" / "prompts" / "skills" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(full, path)
        assert spec is not None and spec.loader is not None, path
        module = importlib.util.module_from_spec(spec)
        sys.modules[full] = module
        spec.loader.exec_module(module)
    return sys.modules[full]


@pytest.mark.parametrize(
    "task, moved",
    [
        ("KITCHEN_SCENE1_open_the_bottom_drawer_of_the_cabinet", None),  # every drawer closed
        ("KITCHEN_SCENE4_close_the_bottom_drawer_of_the_cabinet", "white_cabinet_1_bottom_drawer"),  # one open
        ("KITCHEN_SCENE3_turn_on_the_stove", None),  # a knob
    ],
)
def test_handles_are_localized_from_masks_and_depth(task, moved):
    """The scripted coder's handle estimates (64x64 masks and depth) against the true sites and joints."""
    _learned_skill("scripted_perception")
    handles = _learned_skill("scripted_handles")
    env = gym.make(f"VLCP/{task}-v0", perception="vision+masks", disable_env_checker=True)
    try:
        obs, _ = env.reset(seed=0)
        u = env.unwrapped
        truth = u.privileged_state()
        assert set(u.handle_masks) == {f"{j}_handle" for j in u.fixtures.joints}
        assert set(u.handle_masks) <= set(obs["masks"]["agentview"]) and env.observation_space.contains(obs)
        parts = []
        for joint in u.fixtures.joints:
            fixture = next(f for f in u.fixtures.placed if joint.startswith(f + "_"))
            kind = "knob" if joint.endswith("knob") else "drawer"
            parts.append((joint, fixture, kind, 0.0))
        memory: dict = {}
        handles.perceive_parts(obs, memory, parts)
        seen = [j for j, *_ in parts if f"{j}_handle" in obs["fixture_sites"]]
        assert moved is None or moved in seen
        assert len(seen) >= max(1, len(parts) - 1)  # an open drawer may hide the one under it
        for joint, fixture, kind, _ in parts:
            if joint not in seen:
                continue
            site, true_site = obs["fixture_sites"][f"{joint}_handle"], truth["fixture_sites"][f"{joint}_handle"]
            assert np.linalg.norm(site - true_site) < 0.025, joint
            axis = obs["fixture_sites"][f"{joint}_handle_end"] - site
            true_axis = truth["fixture_sites"][f"{joint}_handle_end"] - true_site
            cos = abs(axis[:2] @ true_axis[:2]) / np.linalg.norm(axis[:2]) / np.linalg.norm(true_axis[:2])
            assert cos > np.cos(np.deg2rad(12)), (joint, cos)  # (a knob's grip: either way along it)
            if kind == "drawer":
                assert axis[:2] @ true_axis[:2] > 0, joint  # a drawer's handle points out of the front
                assert abs(obs["fixtures"][joint][0] - truth["fixtures"][joint][0]) < 0.03, joint
                top = handles.fixture_top(memory, joint)
                assert abs(top[2] - truth["fixture_sites"][f"{fixture}_top_side"][2]) < 0.03, joint
    finally:
        env.close()


@pytest.mark.parametrize(
    "task, part",
    [
        ("KITCHEN_SCENE10_close_the_top_drawer_of_the_cabinet", "wooden_cabinet_1_top_drawer"),  # open
        ("KITCHEN_SCENE4_close_the_bottom_drawer_of_the_cabinet", "white_cabinet_1_bottom_drawer"),  # open
        ("KITCHEN_SCENE1_open_the_top_drawer_of_the_cabinet", "wooden_cabinet_1_top_drawer"),  # closed
    ],
)
def test_a_lone_drawer_is_placed_from_the_cabinet_front(task, part):
    """A drawer the program is told of alone (no other handle to compare with): its opening comes from how far
    its handle stands out of the cabinet's front, within 3 cm of the true joint; its handle points out."""
    _learned_skill("scripted_perception")
    handles = _learned_skill("scripted_handles")
    env = gym.make(f"VLCP/{task}-v0", perception="vision+masks", disable_env_checker=True)
    try:
        obs, _ = env.reset(seed=0)
        truth = env.unwrapped.privileged_state()
        handles.perceive_parts(obs, {}, [(part, part.rsplit("_", 2)[0], "drawer", 0.2)])
        assert abs(obs["fixtures"][part][0] - truth["fixtures"][part][0]) < 0.03
        axis = obs["fixture_sites"][f"{part}_handle_end"] - obs["fixture_sites"][f"{part}_handle"]
        true_axis = truth["fixture_sites"][f"{part}_handle_end"] - truth["fixture_sites"][f"{part}_handle"]
        assert axis[:2] @ true_axis[:2] > 0.9 * np.linalg.norm(axis[:2]) * np.linalg.norm(true_axis[:2])
    finally:
        env.close()


def test_a_pan_body_and_handle_are_found_from_its_masks():
    """The pan's round body (7.5 cm from its origin away from the handle, its +x; the expert's side-rim grasp
    is 2 cm toward the handle from there) within 2 cm, its handle's direction within 15 degrees; a bowl and a
    plate have no handle."""
    perception = _learned_skill("scripted_perception")
    env = gym.make(
        "VLCP/KITCHEN_SCENE3_put_the_frying_pan_on_the_stove-v0", perception="vision+masks", disable_env_checker=True
    )
    try:
        for seed in (0, 1):
            obs, _ = env.reset(seed=seed)
            pose = env.unwrapped.privileged_state()["objects"]["chefmate_8_frypan_1"]
            yaw = 2 * np.arctan2(pose[6], pose[3])
            handle = np.array([np.cos(yaw), np.sin(yaw)])
            body, direction, radius = perception.handled_body(obs, "chefmate_8_frypan_1")
            assert np.linalg.norm(body - (pose[:2] - 0.075 * handle)) < 0.02
            assert direction @ handle > np.cos(np.deg2rad(15))
            assert 0.08 < radius < 0.11
    finally:
        env.close()
    env = gym.make(
        "VLCP/KITCHEN_SCENE2_put_the_black_bowl_at_the_back_on_the_plate-v0",
        perception="vision+masks",
        disable_env_checker=True,
    )
    try:
        obs, _ = env.reset(seed=0)
        assert perception.handled_body(obs, "akita_black_bowl_1") is None
        assert perception.handled_body(obs, "plate_1") is None
    finally:
        env.close()

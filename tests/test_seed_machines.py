"""The seed phase machines: a new program resumes a half-done move; the lift goes straight up."""

import gymnasium as gym
import numpy as np
import pytest

from agents import ScriptedExpert
from skills_lib.skills.articulated import HandleMove


def _until(env, obs, machine, phase, limit=400):
    for _ in range(limit):
        if machine.phase == phase:
            return obs
        obs, *_ = env.step(machine.step(obs))
    raise AssertionError(f"{machine.phase!r} never became {phase!r}")


def test_a_new_pick_place_resumes_a_held_object_and_lifts_straight_up(module_soup_env):
    env = module_soup_env
    obs, _ = env.reset(seed=2)
    expert = ScriptedExpert(env.unwrapped.task)
    expert.reset(obs)
    first = expert.subtask(expert.goals[0], obs)
    obs = _until(env, obs, first, "lift")
    start = obs["ee_pos"].copy()
    drift = 0.0
    for _ in range(12):  # part of the lift
        obs, *_ = env.step(first.step(obs))
        drift = max(drift, float(np.linalg.norm(obs["ee_pos"][:2] - start[:2])))
    assert obs["ee_pos"][2] > start[2] + 0.03 and drift < 0.01  # straight up above the grasp
    second = expert.subtask(expert.goals[0], obs)  # a new program: planned afresh, told to resume
    assert second.resume(obs) == "lift"
    info = {}
    for _ in range(300):
        obs, _, terminated, _, info = env.step(second.step(obs))
        if terminated:
            break
    assert info["success"] and second.misses == 0


def test_a_new_handle_move_resumes_on_the_handle():
    env = gym.make("VLCP/Kitchen-v0", task="KITCHEN_SCENE1_open_the_top_drawer_of_the_cabinet")
    obs, _ = env.reset(seed=0)
    expert = ScriptedExpert(env.unwrapped.task)
    expert.reset(obs)
    first = expert.subtask(expert.goals[0], obs)
    assert isinstance(first, HandleMove)
    obs = _until(env, obs, first, "move")
    for _ in range(10):
        obs, *_ = env.step(first.step(obs))
    fresh = expert.subtask(expert.goals[0], obs)
    assert fresh.resume(obs) == "close"
    info = {}
    for _ in range(400):
        obs, _, terminated, _, info = env.step(fresh.step(obs))
        if terminated:
            break
    assert info["success"] and fresh.misses == 0
    env.close()


def test_an_untouched_scene_resumes_at_approach(module_soup_env):
    obs, _ = module_soup_env.reset(seed=0)
    expert = ScriptedExpert(module_soup_env.unwrapped.task)
    expert.reset(obs)
    assert expert.subtask(expert.goals[0], obs).resume(obs) == "approach"
    with pytest.raises(KeyError):
        expert.subtask(expert.goals[0], obs).resume({**obs, "gripper_ctrl": None} | {"objects": {}})


def test_machines_are_written_back_as_code_from_their_spec_alone():
    from agents.codegen import CodegenError, constructor_source
    from skills_lib.skills.pick_place import PickPlace

    pick = PickPlace("bowl_1", [0.1, 0.2, 0.05], carry_height=0.3, grasp_offset=(0.01, 0.0, 0.0), yaw=0.5)
    imports, expr = constructor_source(pick, resume=True)
    assert imports == ["from skills.pick_place import PickPlace"] and expr.endswith("resume=True)")
    assert eval(expr, {"PickPlace": PickPlace}).spec()["grasp_offset"].tolist() == [0.01, 0.0, 0.0]
    move = HandleMove("cabinet_1_top_drawer", steps=40, path_spec=("drawer", 0.18), clear_z=0.4)
    assert constructor_source(move)[1] == (
        "HandleMove(part='cabinet_1_top_drawer', steps=40, clear_z=0.4, "
        "turn=0.0, path_spec=('drawer', 0.18), grasp_offset=[0.0, 0.0, 0.0])"
    )
    with pytest.raises(CodegenError, match="path function"):
        constructor_source(HandleMove("cabinet_1_top_drawer", make_path=lambda o: None))

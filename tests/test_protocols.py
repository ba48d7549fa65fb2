"""Protocols: what the model is given under ``paper`` and ``full``, and that it holds."""

import json

import gymnasium as gym
import numpy as np
import pytest

from agents import ModelReply, ReplanWrapper
from agents.prompt import block_a, example_files
from agents.protocols import FULL, PAPER, UnknownProtocolError, get_protocol, relevant_names
from agents.reply import parse_reply
from agents.sandbox import Sandbox, check_action

PHASE_MACHINES = ("class PickPlace", "class HandleMove", "def topdown_quat", "def grasp_yaw", "is_empty_grasp")


class Scripted:
    """A coder that answers from a list of reply texts and keeps every request."""

    name = "scripted-test"

    def __init__(self, *replies: str):
        self.replies, self.requests = list(replies), []

    def complete(self, messages):
        self.requests.append(messages)
        return ModelReply(self.replies.pop(0) if len(self.replies) > 1 else self.replies[0])


def _live_text(messages) -> str:
    return "\n".join(b.get("text", "") for b in messages[-1]["content"] if isinstance(b, dict))


def test_paper_block_a_has_no_phase_machine_and_full_has_them():
    paper, full = block_a(0.25, PAPER), block_a(0.25, FULL)
    assert not any(m in paper for m in PHASE_MACHINES) and all(m in full for m in PHASE_MACHINES)
    assert (
        "def move_to_target(arm_q, J, ee_pos, target, gripper, lam=0.02, max_step=0.05, null_gain=0.0, "
        "dq_cap=0.05" in paper
    )
    assert "`ee_jacobian_rot`" not in paper and "`ee_jacobian_rot`" in full
    assert "a single success flag" in paper and "goal_predicates" in full
    assert paper.count("### Example") == full.count("### Example") == 3
    assert len(paper) / 4 > 2048  # above the providers' minimum cacheable prefix
    assert get_protocol(None) is PAPER
    with pytest.raises(UnknownProtocolError, match="'fancy' is not one of"):
        get_protocol("fancy")


@pytest.mark.parametrize("protocol", [PAPER, FULL])
def test_the_worked_examples_run_and_do_what_they_say(soup_env, protocol):
    files = {p.stem: p.read_text() for p in example_files(protocol)}
    assert sorted(files) == ["approach_above", "close_on_object", "lift_straight_up"]
    obs, _ = soup_env.reset(seed=3)
    low, high = soup_env.action_space.low, soup_env.action_space.high
    obj = "alphabet_soup_1"
    with Sandbox(seed_root=protocol.seed_root()) as sb:

        def run(name, steps):
            nonlocal obs
            parse_reply(f"# control\n```python\n{files[name]}\n```")
            assert sb.load(files[name]) is None, name
            for i in range(steps):
                action = sb.call(obs, obs["ee_jacobian"], i, i)
                assert check_action(action, low, high) is None
                obs, *_ = soup_env.step(np.clip(action, low, high))

        run("approach_above", 60)
        pose, ext = obs["objects"][obj], obs["object_extents"][obj]
        np.testing.assert_allclose(obs["ee_pos"], pose[:3] + [0, 0, ext[2] + 0.10], atol=0.01)
        before = obs["ee_pos"].copy()
        run("close_on_object", 12)
        assert obs["gripper_opening"][0] < 0.004  # closed (on air: the hand was above the can)
        assert np.linalg.norm(obs["ee_pos"] - before) < 0.01  # the hand held still
        run("lift_straight_up", 40)
        assert obs["ee_pos"][2] == pytest.approx(0.25, abs=0.01)
        np.testing.assert_allclose(obs["ee_pos"][:2], before[:2], atol=0.01)


def test_under_paper_an_import_of_a_full_module_is_an_import_error_shown_at_the_next_replan(module_soup_env, tmp_path):
    reply = (
        "# control\n```python\nfrom skills.pick_place import PickPlace\nM = PickPlace('alphabet_soup_1', [0, 0, 0.1])"
        "\n\ndef control(obs, J):\n    return M.step(obs)\n```"
    )
    coder = Scripted(reply)
    with ReplanWrapper(module_soup_env, coder, K=5, log_dir=tmp_path) as agent:
        result = agent.run_episode(seed=0, max_steps=10)
    assert result.reply_errors == 2 and result.fallback_steps == 10
    live = _live_text(coder.requests[1])
    assert "ModuleNotFoundError: No module named 'skills.pick_place'" in live
    assert "skills.pick_place belongs to the 'full' protocol only" in live and "skills.motion" in live


def test_paper_control_sees_only_the_goal_objects_and_no_rotational_jacobian(tmp_path):
    env = gym.make("VLCP/Kitchen-v0", task="KITCHEN_SCENE2_put_the_middle_black_bowl_on_the_plate")
    task = env.unwrapped.task
    relevant = relevant_names(task.goal, task.objects, task.fixtures)
    assert relevant == {"akita_black_bowl_2", "plate_1"}
    obs, _ = env.reset(seed=0)
    assert "wooden_cabinet_1_top_drawer" in obs["fixture_parts"]
    seen = PAPER.obs_filter(relevant)(obs)  # the cabinet is in the scene, not in the goal: its geometry is hidden
    assert all(not seen[k] for k in ("fixture_parts", "fixture_regions", "fixture_extents")), seen
    probe = (
        "# control\n```python\nimport numpy as np\n\ndef control(obs, J):\n"
        "    assert 'ee_jacobian_rot' not in obs, 'rotational Jacobian leaked'\n"
        "    assert sorted(obs['objects']) == ['akita_black_bowl_2', 'plate_1'], sorted(obs['objects'])\n"
        "    assert J.shape == (3, 7)\n"
        "    return np.append(obs['arm_ctrl'], 1.0)\n```"
    )
    coder = Scripted(probe)
    with ReplanWrapper(env, coder, K=5, log_dir=tmp_path) as agent:
        result = agent.run_episode(seed=0, max_steps=10)
    assert result.runtime_errors == 0 and result.reply_errors == 0
    live = _live_text(coder.requests[0])
    assert "akita_black_bowl_1" not in live and "akita_black_bowl_2" in live  # the distractor is in the images only
    assert "goal_predicates" not in live and '"goal_satisfied":false' in live
    env.close()


def test_under_vision_the_prompt_holds_no_number_that_only_the_simulator_knows():
    env = gym.make(
        "VLCP/LivingRoom-v0",
        task="LIVING_ROOM_SCENE1_pick_up_the_ketchup_and_put_it_in_the_basket",
        perception="vision+masks",
    )
    with ReplanWrapper(env, model=None, K=50, protocol="full") as agent:
        obs, info = agent.reset(seed=0)
    state = json.loads(obs["state"])
    assert "objects" in state and state["objects"] == {} and "fixture_sites" not in state
    truth = env.unwrapped.privileged_state()
    text = json.dumps(info["messages"][1:])  # the live turn (Block A is the robot's static documentation)
    for name, pose in truth["objects"].items():  # no true coordinate, as the prompt rounds them (0.1 mm)
        for value in pose[:3]:
            number = f"{round(float(value), 4)}"
            if abs(float(value)) > 0.02:
                assert number not in text, (name, number)
    system = "\n".join(b["text"] for b in info["messages"][0]["content"])
    assert "Perception `vision+masks`" in system and "pixel ticks every 32 px" in system
    env.close()


def test_importing_the_reply_parser_loads_neither_mujoco_nor_litellm():
    import subprocess
    import sys

    code = "import sys, agents.reply, agents.protocols; print('mujoco' in sys.modules, 'litellm' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]

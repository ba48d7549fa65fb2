"""Code as the action: a non-LLM agent writes the control program itself from the observation.

    python examples/code_as_action.py [--task alphabet_soup] [--seed 0]

``ReplanWrapper(env, model=None)`` is a Gymnasium env whose action is a program (the reply
text under the output contract) and whose observation is what a model would see: the
two camera views and the JSON numeric state. This agent reads the goal object and the
basket from the state and writes one pick-and-place program with the paper protocol's
only seed helper, ``move_to_target`` (K = T: one program for the episode).
"""

from __future__ import annotations

import argparse
import json

import gymnasium as gym  # noqa: E402

import vlcp_gym  # noqa: F401  (registers the envs, picks a headless GL backend)
from agents import ReplanWrapper  # noqa: E402

PROGRAM = """
import numpy as np
from skills.gripper import CLOSED, OPEN
from skills.motion import move_to_target

OBJ, PLACE = {obj!r}, np.array({place!r})
S = {{"phase": "above", "t": 0}}


def go(obs, J, target, gripper, step=0.015):
    return move_to_target(obs["arm_ctrl"], J, obs["ee_pos"], target, gripper, max_step=step)


def control(obs, J):
    pos = obs["objects"][OBJ][:3]
    top = pos[2] + obs["object_extents"][OBJ][2]
    near = lambda target, tol=0.01: np.linalg.norm(obs["ee_pos"] - target) < tol
    phases = {{  # phase: (target, gripper, next phase when reached)
        "above": (np.r_[pos[:2], top + 0.1], OPEN, "down"),
        "down": (np.r_[pos[:2], max(pos[2], top - 0.03)], OPEN, "close"),
        "close": (obs["ee_pos"], CLOSED, "lift"),
        "lift": (np.r_[obs["ee_pos"][:2], 0.3], CLOSED, "carry"),
        "carry": (np.r_[PLACE[:2], 0.3], CLOSED, "lower"),
        "lower": (np.r_[PLACE[:2], PLACE[2] + 0.15], CLOSED, "open"),
        "open": (obs["ee_pos"], OPEN, "done"),
        "done": (obs["ee_pos"], OPEN, "done"),
    }}
    target, gripper, after = phases[S["phase"]]
    S["t"] += 1
    waited = S["phase"] in ("close", "open") and S["t"] > 10
    if waited or (S["phase"] not in ("close", "open") and near(target)):
        S["phase"], S["t"] = after, 0
    return go(obs, J, target, gripper)
"""


def write_program(obs: dict, info: dict) -> str:
    """The reply: one ``# control`` block that picks the goal object and drops it over its container."""
    state = json.loads(obs["state"])
    objects = state["objects"]  # under the paper protocol: only the objects the goal names
    container = max(objects, key=lambda n: objects[n]["half_extents"][0] * objects[n]["half_extents"][1])
    obj = next(n for n in objects if n != container)
    source = PROGRAM.format(obj=obj, place=objects[container]["pos"])
    return f"# control\n```python\n{source.strip()}\n```"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="alphabet_soup")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    env = gym.make("VLCP/ObjectPicks-v0", task=args.task)
    with ReplanWrapper(env, model=None, K=500) as agent:  # K = T: one program, written once
        obs, info = agent.reset(seed=args.seed)
        obs, reward, terminated, truncated, info = agent.step(write_program(obs, info))
        print(
            f"{info['instruction']}: success={info['success']} after {info['step']} steps; logs in "
            f"{agent.result.log_dir}"
        )


if __name__ == "__main__":
    main()

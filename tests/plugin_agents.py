"""Agents that the benchmark loads with ``--model py:tests.plugin_agents:<factory>``."""

import numpy as np

from agents import ModelReply

HOLD = "# control\n```python\nfrom skills.motion import hold\n\ndef control(obs, J):\n    return hold(obs['arm_ctrl'])\n```"


class HoldStillCoder:
    name = "hold-still"

    def complete(self, messages):
        return ModelReply(HOLD)


class OpenGripperPolicy:
    def reset(self, obs, info):
        pass

    def act(self, obs):
        return np.append(obs["arm_ctrl"], 1.0)


def hold_still_coder(task):
    return HoldStillCoder()


def open_gripper_policy(task):
    return OpenGripperPolicy()

"""Agents that the benchmark loads with ``--model py:tests.plugin_agents:<factory>``."""

import numpy as np

from agents import ModelReply

HOLD = (
    "# control\n```python\nimport numpy as np\n\ndef control(obs, J):\n    return np.append(obs['arm_ctrl'], 1.0)\n```"
)


class HoldStillCoder:
    name = "hold-still"

    def complete(self, messages):
        return ModelReply(HOLD)


class OpenGripperPolicy:
    def reset(self, obs, info):
        pass

    def act(self, obs):
        return np.append(obs["arm_ctrl"], 1.0)


def hold_still_writer(task):
    """A code-as-action agent: a callable from (obs, info) to the reply text."""
    return lambda obs, info: HOLD


def hold_still_coder(task):
    return HoldStillCoder()


def open_gripper_policy(task):
    return OpenGripperPolicy()

"""The pieces of one ReplanWrapper episode: the action space, a block's runner and the result.

:class:`ProgramText` is the wrapper's action space (a program under the output
contract); :class:`ControlBlock` runs the loaded program for one block and holds the
arm on any failure; :class:`ReplanResult` is what an episode came to.
"""

from __future__ import annotations

import logging
import string
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from gymnasium import spaces

from agents.llm import UsageTotals
from agents.sandbox import ControlError, Sandbox, check_action

log = logging.getLogger(__name__)


class ProgramText(spaces.Text):
    """A :class:`gymnasium.spaces.Text` of any characters: the reply text under the output contract.

    ``sample()`` draws printable ASCII; ``contains`` accepts any ``str`` up to ``max_length``.
    """

    def __init__(self, max_length: int, seed: int | None = None):
        super().__init__(max_length=max_length, min_length=0, charset=string.printable, seed=seed)

    def contains(self, x: Any) -> bool:
        return isinstance(x, str) and len(x) <= self.max_length


@dataclass
class ReplanResult:
    """What one episode came to; ``to_dict()`` for JSON."""

    task: str
    model: str
    seed: int
    K: int
    protocol: str
    success: bool
    steps: int
    replans: int
    usage: UsageTotals
    log_dir: str
    reply_errors: int = 0
    runtime_errors: int = 0
    model_failures: int = 0
    model_error: str | None = None
    """The last model-call error (with ``model_failures == replans``: no call succeeded)."""
    skill_errors: int = 0
    skills_written: int = 0
    fallback_steps: int = 0
    trace: list[dict[str, Any]] = field(default_factory=list)

    @property
    def every_call_failed(self) -> bool:
        return self.replans > 0 and self.model_failures == self.replans

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "usage": self.usage.to_dict()}


class ControlBlock:
    """Runs the loaded program for one block; on any failure the arm holds position."""

    def __init__(
        self, sandbox: Sandbox, low: np.ndarray, high: np.ndarray, start: int, gripper: float, use_program: bool
    ):
        self.sandbox, self.low, self.high = sandbox, low, high
        self.start, self.gripper = start, gripper
        self.use_program = use_program and sandbox.has_control
        self.actions: list[np.ndarray] = []
        self.hand: list[np.ndarray] = []
        """Per step: the tool centre (3) and the gripper opening when the action was chosen."""
        self.errors: list[str] = []
        self.fallback_from: int | None = None if self.use_program else start
        self._hold: np.ndarray | None = None

    def act(self, obs: dict[str, Any], control_obs: dict[str, Any], step: int) -> np.ndarray:
        action = None
        if self.fallback_from is None:
            try:
                action = self.sandbox.call(control_obs, control_obs["ee_jacobian"], step, step - self.start)
                problem = check_action(action, self.low, self.high)
            except ControlError as e:
                problem = str(e)
            if problem is not None:
                log.warning(
                    "control program failed at step %d; holding position for the rest of the block: %s",
                    step,
                    problem.splitlines()[-1] if problem else problem,
                )
                self.errors.append(
                    f"step {step}: {problem}\n-> the arm held its position from step {step} to the end of the block"
                )
                self.fallback_from, action = step, None
        if action is None:
            if self._hold is None:
                self._hold = np.append(np.array(obs["arm_ctrl"], dtype=float), self.gripper)
            action = self._hold
        action = np.clip(action, self.low, self.high)
        self.gripper = float(action[7])
        self.actions.append(action)
        self.hand.append(np.append(obs["ee_pos"], obs["gripper_opening"][0]))
        return action

    @property
    def fallback_steps(self) -> int:
        return 0 if self.fallback_from is None else self.start + len(self.actions) - self.fallback_from

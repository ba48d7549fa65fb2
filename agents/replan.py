"""ReplanWrapper: the VLCP loop of closed-loop code replanning around any VLCP env.

At step 0 and every K steps the wrapper renders the two fixed views, builds the request
(Blocks A/B/C, history, live turn), asks the coder, parses the reply, writes its skills
to the library and loads its control program in the sandbox; then it calls
``control(obs, J)`` once per step. ``K`` equal to the horizon is the open-loop
(Code-as-Policies) baseline; nothing else changes.
"""

from __future__ import annotations

import logging
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.coder import Coder, make_coder
from agents.llm import ModelCallError, ModelReply, UsageTotals, count_tokens
from agents.logs import EpisodeLog, scene_facts
from agents.prompt import (
    HISTORY_PAIRS,
    VIEWS,
    BlockReport,
    History,
    block_a,
    block_b,
    block_c,
    build_messages,
    live_turn,
    png_bytes,
    wants_cache_markers,
)
from agents.reply import ControlReply, ReplyError, parse_reply
from agents.sandbox import (
    CALL_TIME_LIMIT_S,
    LOAD_TIME_LIMIT_S,
    ControlError,
    Sandbox,
    check_action,
)
from agents.state import compact_actions, numeric_summary, state_delta
from skills_lib.library import SkillLibrary

DEFAULT_K = 50
log = logging.getLogger(__name__)


@dataclass
class ReplanResult:
    """What one episode came to; ``to_dict()`` for JSON."""

    task: str
    model: str
    seed: int
    K: int
    success: bool
    steps: int
    replans: int
    usage: UsageTotals
    log_dir: str
    reply_errors: int = 0
    runtime_errors: int = 0
    model_failures: int = 0
    skill_errors: int = 0
    skills_written: int = 0
    fallback_steps: int = 0
    trace: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "usage": self.usage.to_dict()}


class ControlBlock:
    """Runs the loaded program for one block; on any failure the arm holds position."""

    def __init__(self, sandbox: Sandbox, low: np.ndarray, high: np.ndarray, start: int, gripper: float,
                 use_program: bool):
        self.sandbox, self.low, self.high = sandbox, low, high
        self.start, self.gripper = start, gripper
        self.use_program = use_program and sandbox.has_control
        self.actions: list[np.ndarray] = []
        self.errors: list[str] = []
        self.fallback_from: int | None = None if self.use_program else start
        self._hold: np.ndarray | None = None

    def act(self, obs: dict[str, Any], step: int) -> np.ndarray:
        action = None
        if self.fallback_from is None:
            try:
                action = self.sandbox.call(obs, obs["ee_jacobian"], step, step - self.start)
                problem = check_action(action, self.low, self.high)
            except ControlError as e:
                problem = str(e)
            if problem is not None:
                log.warning("control program failed at step %d; holding position for the rest of the block: %s",
                            step, problem.splitlines()[-1] if problem else problem)
                self.errors.append(f"step {step}: {problem}\n-> the arm held its position from step {step} "
                                   "to the end of the block")
                self.fallback_from, action = step, None
        if action is None:
            if self._hold is None:
                self._hold = np.append(np.array(obs["arm_ctrl"], dtype=float), self.gripper)
            action = self._hold
        action = np.clip(action, self.low, self.high)
        self.gripper = float(action[7])
        self.actions.append(action)
        return action

    @property
    def fallback_steps(self) -> int:
        return 0 if self.fallback_from is None else self.start + len(self.actions) - self.fallback_from


@dataclass
class _Episode:
    """Mutable state of one episode."""

    log: EpisodeLog
    history: History
    start_heights: dict[str, float]
    summary: dict | None = None
    report: BlockReport | None = None
    errors: list[str] = field(default_factory=list)
    code: str | None = None
    block_images: dict[str, bytes] = field(default_factory=dict)
    gripper: float = 1.0
    replans: int = 0


class ReplanWrapper:
    """The VLCP agent around ``env`` (any ``VLCP/<Family>-v0`` env).

    Args:
        env: the environment (a ``gym.make`` result).
        model: a litellm model string or a :class:`~agents.coder.Coder`.
        K: steps per block (``K`` >= horizon: open loop, one program per episode).
        H: history pairs kept (oldest dropped first).
        skill_dir: the learned-skill directory or a :class:`SkillLibrary` (default: a fresh
            temporary directory per wrapper); processes may share one.
        reset_skills: empty the library before every episode (independent trials).
        log_dir: episode folders go to ``<log_dir>/<task alias>_seed<seed>/`` (default: a
            temporary directory); ``ReplanResult.log_dir`` names the folder.
        image_size: (width, height) of the images in the prompt (default: the env's).
        call_time_limit, load_time_limit: sandbox limits (s) per call and per program load.
        cache_markers: ``cache_control`` breakpoints; default: on for Anthropic-style models.
        **llm_kwargs: passed to :class:`~agents.llm.LiteLLMCoder` and on to litellm
            (``api_base``, ``api_key``, ``temperature``, ``retries``, ``backoff_s``, ``timeout``...).
    """

    def __init__(self, env: gym.Env, model: str | Coder, K: int = DEFAULT_K, H: int = HISTORY_PAIRS,
                 skill_dir: str | Path | SkillLibrary | None = None, reset_skills: bool = False,
                 log_dir: str | Path | None = None, image_size: tuple[int, int] | None = None,
                 call_time_limit: float = CALL_TIME_LIMIT_S, load_time_limit: float = LOAD_TIME_LIMIT_S,
                 cache_markers: bool | None = None, **llm_kwargs: Any):
        if K < 1 or H < 0:
            raise ValueError(f"K must be >= 1 and H >= 0; got K={K}, H={H}")
        self.env, self.K, self.H = env, int(K), int(H)
        self.coder = make_coder(model, **llm_kwargs)
        if isinstance(skill_dir, SkillLibrary):
            self.library = skill_dir
        else:
            self.library = SkillLibrary(skill_dir or tempfile.mkdtemp(prefix="vlcp_skills_"))
        self.reset_skills = reset_skills
        self.log_root = Path(log_dir or tempfile.mkdtemp(prefix="vlcp_logs_"))
        self.image_size = image_size
        self.cache_markers = wants_cache_markers(self.coder.name) if cache_markers is None else cache_markers
        self.sandbox = Sandbox(self.library.root, call_time_limit, load_time_limit)
        space = env.action_space
        self._low, self._high = np.asarray(space.low, float), np.asarray(space.high, float)
        self.task = env.unwrapped.task

    def close(self) -> None:
        self.sandbox.close()

    def __enter__(self) -> ReplanWrapper:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ episode
    def _episode_dir(self, seed: int) -> Path:
        base = self.log_root / f"{self.task.alias}_seed{seed}"
        path, n = base, 1
        while path.exists():
            n += 1
            path = base.with_name(f"{base.name}_{n}")
        return path

    def run_episode(self, seed: int, max_steps: int | None = None) -> ReplanResult:
        """Reset with ``seed`` and run until success, the time limit or ``max_steps``."""
        obs, info = self.env.reset(seed=seed)
        if self.reset_skills:
            self.library.reset()
        self.sandbox.close()  # a fresh worker: no program, no module state from the last episode
        self.sandbox.start()
        limit = (self.env.spec.max_episode_steps if self.env.spec else None) or 500
        horizon = min(limit, max_steps) if max_steps else limit
        ep = _Episode(EpisodeLog(self._episode_dir(seed)), History(self.H),
                      {n: float(p[2]) for n, p in obs["objects"].items()})
        result = ReplanResult(self.task.name, self.coder.name, seed, self.K, False, 0, 0, UsageTotals(),
                              str(ep.log.root))
        step, done, block = 0, False, None
        while step < horizon and not done:
            if step % self.K == 0:
                if block is not None:
                    self._end_block(ep, block, result, step)
                block = self._replan(ep, obs, info, step, horizon, result)
            obs, _, terminated, truncated, info = self.env.step(block.act(obs, step))
            step += 1
            done = terminated or truncated
        if block is not None:
            self._end_block(ep, block, result, step)
        result.success, result.steps, result.replans = bool(info["success"]), step, ep.replans
        ep.log.add_trace(self._trace(ep, obs, info, step, final=True))
        result.trace = ep.log.trace
        ep.log.write_episode({k: v for k, v in result.to_dict().items() if k != "trace"})
        return result

    def _end_block(self, ep: _Episode, block: ControlBlock, result: ReplanResult, step: int) -> None:
        result.runtime_errors += len(block.errors)
        result.fallback_steps += block.fallback_steps
        ep.errors += block.errors
        ep.gripper = block.gripper
        code = ep.code if block.use_program else None
        actions = compact_actions(np.array(block.actions), block.start, block.fallback_from)
        ep.log.write_actions(ep.replans - 1, actions)
        ep.report = BlockReport(block.start, step, ep.block_images, code, actions, block.errors)

    def _images(self) -> dict[str, bytes]:
        w, h = self.image_size or (None, None)
        views = self.env.unwrapped.render_views(VIEWS, width=w, height=h)
        return {v: png_bytes(views[v]) for v in VIEWS}

    def _replan(self, ep: _Episode, obs: dict, info: dict, step: int, horizon: int,
                result: ReplanResult) -> ControlBlock:
        n = ep.replans
        ep.replans += 1
        images = self._images()
        summary = numeric_summary(obs, step, ep.gripper, info["success"], info.get("predicates"))
        turn = live_turn(step, horizon, self.K, images, summary, state_delta(ep.summary, summary), ep.report,
                         ep.errors)
        system = [block_a(self.sandbox.call_time_limit), block_b(self.library),
                  block_c(self.task.name, info["instruction"])]
        messages = build_messages(system, ep.history, turn, self.cache_markers)
        ep.summary, ep.errors = summary, []
        reply: ModelReply | None = None
        parsed: ControlReply | None = None
        try:
            reply = self.coder.complete(messages)
            result.usage.add(reply.usage)
        except ModelCallError as e:
            result.usage.add(None, failed=True, attempts=e.attempts, latency_s=e.latency_s)
            result.model_failures += 1
            log.warning("replan at step %d: the model call failed; the arm holds for this block: %s", step, e)
            ep.errors.append(f"replan at step {step}: the model call failed, so the arm held still: {e}")
        if reply is not None:
            try:
                parsed = parse_reply(reply.text)
            except ReplyError as e:
                result.reply_errors += 1
                keeps = "the previous control kept running" if self.sandbox.has_control else "the arm held still"
                ep.errors.append(f"your reply at step {step} was rejected ({type(e).__name__}): {e}; {keeps}")
                log.warning("replan at step %d: reply rejected (%s): %s", step, type(e).__name__, e)
            ep.history.add(turn.history_text(), reply.text)
        if parsed is not None:
            self._install(ep, parsed, step, result)
        log_errors = list(ep.errors)
        request = getattr(self.coder, "request_kwargs", lambda: {"model": self.coder.name})()
        usage = None
        if reply is not None:  # the static prefix (Blocks A, B, C) is what caching can always reuse
            usage = {**reply.usage.to_dict(), "static_prefix_tokens": count_tokens("\n".join(system))}
        ep.log.write_replan(n, request, messages, turn.named_images(), reply.text if reply else None,
                            parsed.control if parsed else None, parsed.skills if parsed else {}, log_errors, usage)
        block = ControlBlock(self.sandbox, self._low, self._high, step, ep.gripper, use_program=reply is not None)
        ep.block_images = images
        ep.log.add_trace(self._trace(ep, obs, info, step, replan=n, reply_ok=parsed is not None,
                                     errors=log_errors))
        return block

    def _install(self, ep: _Episode, parsed: ControlReply, step: int, result: ReplanResult) -> None:
        for name, source in parsed.skills.items():
            written = self.library.write(name, source, check=self.sandbox.check_import)
            if written.ok:
                result.skills_written += 1
            else:
                result.skill_errors += 1
                ep.errors.append(f"replan at step {step}: {written.error}")
                log.warning("replan at step %d: %s", step, written.error.splitlines()[0])
        error = self.sandbox.load(parsed.control)
        if error is not None:
            result.reply_errors += 1
            keeps = "the previous control kept running" if self.sandbox.has_control else "the arm held still"
            ep.errors.append(f"replan at step {step}: {error}\n-> {keeps}")
            log.warning("replan at step %d: the control block did not load; %s", step, keeps)
        else:
            ep.code = parsed.control

    def _trace(self, ep: _Episode, obs: dict, info: dict, step: int, **extra: Any) -> dict[str, Any]:
        return {
            "step": step,
            "ee_pos": np.round(obs["ee_pos"], 4).tolist(),
            "gripper_opening": round(float(obs["gripper_opening"][0]), 4),
            "gripper_command": round(ep.gripper, 3),
            "objects": scene_facts(self.env, obs, ep.start_heights),
            "success": bool(info["success"]),
            "predicates": dict(info["predicates"]),
            **extra,
        }

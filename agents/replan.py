"""ReplanWrapper: the VLCP loop as a Gymnasium wrapper, where a block is a step and code is an action.

``reset(seed=...)`` starts an episode and returns what a model would see at its first
replan. ``step(reply)`` parses the reply under the output contract, writes its skills to
the library, loads its control program in the sandbox and runs ``control(obs, J)`` for
one block of K low-level steps (fewer if the episode ends). ``step(None)`` asks the
wrapper's model for the reply. ``K`` equal to the horizon is the open-loop
(Code-as-Policies) baseline; nothing else changes.
"""

from __future__ import annotations

import json
import logging
import string
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agents.blocks import ControlBlock, ProgramText, ReplanResult
from agents.coder import Coder, make_coder
from agents.llm import ModelCallError, ModelReply, UsageTotals, count_tokens
from agents.logs import EpisodeLog, scene_facts
from agents.prompt import (
    HISTORY_PAIRS,
    VIEWS,
    BlockReport,
    History,
    UserTurn,
    block_a,
    block_b,
    block_c,
    build_messages,
    live_turn,
    png_bytes,
    robot_facts,
    wants_cache_markers,
    with_pixel_ticks,
)
from agents.protocols import Protocol, get_protocol, relevant_names
from agents.reply import MAX_REPLY_CHARS, ControlReply, ReplyError, bounded_reply_text, parse_reply
from agents.sandbox import CALL_TIME_LIMIT_S, LOAD_TIME_LIMIT_S, ControlError, Sandbox, clip_error
from agents.state import compact_actions, numeric_summary, state_delta
from agents.trace import BoundaryRecord
from agents.tracing import NOOP_TRACER, Tracer, TraceSpan
from agents.video import VIDEO_FILE, EpisodeVideo
from skills_lib.library import SkillLibrary
from vlcp_gym import HORIZON

if TYPE_CHECKING:
    from vlcp_gym import VLCPEnv

DEFAULT_K = 50
MAX_TEXT_CHARS = 1_000_000
log = logging.getLogger(__name__)


@dataclass
class _Episode:
    """Mutable state of one episode."""

    log: EpisodeLog
    history: History
    start_heights: dict[str, float]
    result: ReplanResult
    horizon: int
    obs: dict[str, Any]
    info: dict[str, Any]
    step: int = 0
    summary: dict | None = None
    report: BlockReport | None = None
    errors: list[str] = field(default_factory=list)
    code: str | None = None
    gripper: float = 1.0
    turn: UserTurn | None = None
    system: list[str] = field(default_factory=list)
    messages: list[dict] = field(default_factory=list)
    images: dict[str, bytes] = field(default_factory=dict)
    block_images: dict[str, bytes] = field(default_factory=dict)
    printed: list[str] = field(default_factory=list)
    """What the program printed in the last block (its last lines)."""
    last_reply_code: str | None = None
    """The control block of the last reply, if it loaded (the history then holds the running code)."""
    done: bool = False
    video: EpisodeVideo | None = None
    span: TraceSpan | None = None


class ReplanWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """The VLCP agent around ``env`` (any ``VLCP/<Family>-v0`` env), as a Gymnasium wrapper.

    **Action** :class:`ProgramText`: the reply text under the output contract (a
    ``# control`` block and optional ``# skills/<name>.py`` blocks). ``step(None)`` asks
    the wrapper's ``model`` for it.

    **Observation** ``Dict``, what the model sees at the block boundary:

    ==========  ===========================================================================
    ``images``  ``Dict``: view name (``agentview``, ``sideview``) -> ``Box(h, w, 3)`` uint8
    ``state``   ``Text``: the JSON numeric state of the prompt (fields set by the protocol)
    ``delta``   ``Text``: the JSON change since the last block boundary
    ``errors``  ``Text``: errors since the last boundary, one per line ("" when none)
    ==========  ===========================================================================

    **Reward** the base env's reward summed over the block; ``terminated`` and
    ``truncated`` as the base env reports them (``truncated`` also at ``max_steps``).
    **info** the base env's last info plus the block record (``block``): the code that
    ran, its errors, fallback steps, the actions summary and the call's usage; and
    ``messages``: the request that a model is (or would be) sent for the next block.

    Args:
        env: the environment (a ``gym.make`` result).
        model: a litellm model string, a :class:`~agents.coder.Coder`, or ``None`` (the
            caller passes every reply to ``step``).
        K: steps per block (``K`` >= horizon: open loop, one program per episode).
        protocol: ``"paper"`` (default) or ``"full"``: what the model is given
            (:mod:`agents.protocols`).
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

    def __init__(
        self,
        env: gym.Env,
        model: str | Coder | None = None,
        K: int = DEFAULT_K,
        protocol: str | Protocol | None = None,
        H: int = HISTORY_PAIRS,
        skill_dir: str | Path | SkillLibrary | None = None,
        reset_skills: bool = False,
        log_dir: str | Path | None = None,
        image_size: tuple[int, int] | None = None,
        call_time_limit: float = CALL_TIME_LIMIT_S,
        load_time_limit: float = LOAD_TIME_LIMIT_S,
        cache_markers: bool | None = None,
        video: bool = False,
        video_fps: float = 10.0,
        tracer: Tracer | None = None,
        **llm_kwargs: Any,
    ):
        if K < 1 or H < 0:
            raise ValueError(f"K must be >= 1 and H >= 0; got K={K}, H={H}")
        gym.utils.RecordConstructorArgs.__init__(
            self,
            model=model,
            K=K,
            protocol=protocol,
            H=H,
            skill_dir=skill_dir,
            reset_skills=reset_skills,
            log_dir=log_dir,
            image_size=image_size,
            call_time_limit=call_time_limit,
            load_time_limit=load_time_limit,
            cache_markers=cache_markers,
            video=video,
            video_fps=video_fps,
            **llm_kwargs,
        )
        gym.Wrapper.__init__(self, env)
        self.K, self.H = int(K), int(H)
        self.protocol = get_protocol(protocol)
        if model is None and llm_kwargs:
            raise TypeError(f"keyword arguments {sorted(llm_kwargs)} apply to a model; model is None")
        self.coder = None if model is None else make_coder(model, **llm_kwargs)
        self.model_name = "caller" if self.coder is None else self.coder.name
        if isinstance(skill_dir, SkillLibrary):
            self.library = skill_dir
        else:
            self.library = SkillLibrary(skill_dir or tempfile.mkdtemp(prefix="vlcp_skills_"))
        self.reset_skills = reset_skills
        self.log_root = Path(log_dir or tempfile.mkdtemp(prefix="vlcp_logs_"))
        from vlcp_gym import unwrap  # here, not at import: `import agents` stays free of MuJoCo

        self._base: VLCPEnv = unwrap(env)
        space = env.action_space
        if not isinstance(space, spaces.Box):
            raise TypeError(f"ReplanWrapper needs the env's Box action space; a wrapper made it {space}")
        self._low, self._high = np.asarray(space.low, np.float64), np.asarray(space.high, np.float64)
        w, h = image_size if image_size else (self._base.width, self._base.height)
        self.image_size = (int(w), int(h))
        self.cache_markers = wants_cache_markers(self.model_name) if cache_markers is None else cache_markers
        self.sandbox = Sandbox(self.library.root, call_time_limit, load_time_limit, seed_root=self.protocol.seed_root())
        self.task = self._base.task
        self._filter = self.protocol.obs_filter(
            relevant_names(self.task.goal, self.task.objects, self.task.fixtures, self.task.init)
        )
        self.action_space = ProgramText(MAX_REPLY_CHARS)
        self.observation_space = spaces.Dict(
            {
                "images": spaces.Dict({v: spaces.Box(0, 255, (h, w, 3), np.uint8) for v in VIEWS}),
                "state": spaces.Text(MAX_TEXT_CHARS, charset=string.printable),
                "delta": spaces.Text(MAX_TEXT_CHARS, charset=string.printable),
                "errors": ProgramText(MAX_TEXT_CHARS),
            }
        )
        self._robot = robot_facts(env)
        self._vision = self._robot.perception.startswith("vision")
        self._ep: _Episode | None = None
        self.video, self.video_fps = bool(video), float(video_fps)
        self.tracer = tracer or NOOP_TRACER

    def close(self) -> None:
        if self._ep is not None and not self._ep.done:
            self._close_episode(self._ep)
        self.sandbox.close()
        super().close()

    @property
    def result(self) -> ReplanResult:
        """The running (or last) episode's result."""
        if self._ep is None:
            raise RuntimeError("no episode yet: call reset() first")
        return self._ep.result

    # ------------------------------------------------------------------ episode
    def _episode_dir(self, seed: int | None) -> Path:
        base = self.log_root / f"{self.task.alias}_seed{seed}"
        path, n = base, 1
        while path.exists():
            n += 1
            path = base.with_name(f"{base.name}_{n}")
        return path

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Start an episode; ``options={"max_steps": n}`` ends it after ``n`` low-level steps."""
        options = dict(options or {})
        max_steps = options.pop("max_steps", None)
        obs, info = self.env.reset(seed=seed, options=options or None)
        if self.reset_skills:
            self.library.reset()
        self.sandbox.close()  # a fresh worker: no program, no module state from the last episode
        self.sandbox.start()
        limit = (self.env.spec.max_episode_steps if self.env.spec else None) or HORIZON
        horizon = min(limit, int(max_steps)) if max_steps else limit
        log_dir = EpisodeLog(self._episode_dir(seed))
        result = ReplanResult(
            self.task.name,
            self.model_name,
            -1 if seed is None else int(seed),
            self.K,
            self.protocol.name,
            False,
            0,
            0,
            UsageTotals(),
            str(log_dir.root),
        )
        if self._ep is not None and not self._ep.done:  # an episode abandoned mid-way
            self._close_episode(self._ep)
        truth = self._base.privileged_state()["objects"]  # the trace's heights are the simulator's
        self._ep = _Episode(
            log_dir, History(self.H), {n: float(p[2]) for n, p in truth.items()}, result, horizon, obs, info
        )
        if self.video:
            control_hz = float(self._base.metadata.get("render_fps", 20))
            self._ep.video = EpisodeVideo(
                log_dir.root / VIDEO_FILE,
                fps=self.video_fps,
                control_hz=control_hz,
                horizon=horizon,
                title=info["instruction"],
            )
        self._ep.span = self.tracer.start_episode(
            self.task.name,
            seed,
            self.K,
            self.model_name,
            family=self.task.family,
            alias=self.task.alias,
            protocol=self.protocol.name,
        )
        return self._observe(), self._info()

    def step(self, action: str | None) -> tuple[dict[str, Any], SupportsFloat, bool, bool, dict[str, Any]]:
        """Run one block with the program in ``action`` (``None``: ask the model)."""
        ep = self._ep
        if ep is None or ep.done:
            raise RuntimeError("the episode is over (or never began): call reset() first")
        if action is None and self.coder is None:
            raise ValueError("step(None) asks the wrapper's model, but model=None: pass the reply text")
        if action is not None and not isinstance(action, str):
            raise TypeError(f"the action is the reply text (a str); got {type(action).__name__}")
        with self.tracer.replan(ep.result.replans, ep.step, self.K, parent=ep.span) as span:
            block, record = self._replan(ep, action, span)
            reward, terminated, truncated = 0.0, False, False
            while ep.step < ep.horizon and not (terminated or truncated) and ep.step - block.start < self.K:
                act = block.act(ep.obs, self._filter(ep.obs), ep.step)  # the worker adds step and block_step
                if ep.video is not None:
                    ep.video.maybe_capture(
                        self.env,
                        ep.step,
                        block=record["replan"],
                        gripper=float(act[7]),
                        errors=[*record["errors"], *block.errors],
                    )
                ep.obs, r, terminated, truncated, ep.info = self.env.step(act)
                reward += float(r)
                ep.step += 1
            truncated = truncated or (ep.step >= ep.horizon and not terminated)
            self._end_block(ep, block, record)
            for error in block.errors:
                span.sandbox_error(error, step=block.fallback_from, kind="runtime")
            span.success(bool(ep.info["success"]), end_step=ep.step, fallback_steps=block.fallback_steps)
        if terminated or truncated:
            self._finish(ep)
        return self._observe(), reward, bool(terminated), bool(truncated), {**self._info(), "block": record}

    def run_episode(self, seed: int, max_steps: int | None = None) -> ReplanResult:
        """Reset with ``seed`` and run blocks (``step(None)``) until success, the time limit or ``max_steps``."""
        self.reset(seed=seed, options={"max_steps": max_steps} if max_steps else None)
        done = False
        while not done:
            _, _, terminated, truncated, _ = self.step(None)
            done = terminated or truncated
        return self.result

    # ------------------------------------------------------------------ the boundary
    def _observe(self) -> dict[str, Any]:
        """Render the views and build the live turn of the next replan; the wrapper's observation."""
        ep = self._ep
        assert ep is not None
        w, h = self.image_size
        views = self._base.render_views(VIEWS, width=w, height=h)
        if self._vision:  # no poses: ticks so that a model can name pixels
            views = {v: with_pixel_ticks(views[v]) for v in VIEWS}
        ep.images = {v: png_bytes(views[v]) for v in VIEWS}
        control_obs = self._filter(ep.obs)
        predicates = ep.info.get("predicates") if self.protocol.goal_predicates else None
        summary = numeric_summary(control_obs, ep.step, ep.gripper, ep.info["success"], predicates)
        delta = state_delta(ep.summary, summary)
        if not ep.done:
            ep.turn = live_turn(
                ep.step, ep.horizon, self.K, ep.images, summary, delta, ep.report, ep.errors, ep.printed
            )
            ep.system = [
                block_a(self.sandbox.call_time_limit, self.protocol, self._robot),
                block_b(self.library),
                block_c(self.task.name, ep.info["instruction"]),
            ]
            ep.messages = build_messages(ep.system, ep.history, ep.turn, self.cache_markers)
        ep.summary = summary
        return {
            "images": {v: np.asarray(views[v], dtype=np.uint8) for v in VIEWS},
            "state": json.dumps(summary, separators=(",", ":")),
            "delta": json.dumps(delta, separators=(",", ":")),
            "errors": "\n".join(ep.errors),
        }

    def messages(self) -> list[dict]:
        """The request of the next replan, as a model is sent it (OpenAI chat form)."""
        ep = self._ep
        if ep is None or ep.done:
            raise RuntimeError("no replan is pending: call reset() first")
        return ep.messages

    def _info(self) -> dict[str, Any]:
        ep = self._ep
        assert ep is not None
        info = {**ep.info, "step": ep.step, "horizon": ep.horizon, "protocol": self.protocol.name}
        if not ep.done:
            info["messages"] = self.messages()
        return info

    def _replan(self, ep: _Episode, text: str | None, span: TraceSpan) -> tuple[ControlBlock, dict[str, Any]]:
        result, n, step = ep.result, ep.result.replans, ep.step
        result.replans += 1
        assert ep.turn is not None
        system, messages = ep.system, ep.messages
        ep.errors = []
        reply: ModelReply | None = None
        parsed: ControlReply | None = None
        if text is not None:
            reply = ModelReply(text, model=self.model_name)
        else:
            assert self.coder is not None
            try:
                with self.tracer.model_call(self.model_name, messages) as call:
                    try:
                        reply = self.coder.complete(messages)
                    except ModelCallError as e:
                        call.failed(e)
                        raise
                    call.record(reply.usage, reply.text, reply.model or None)
                result.usage.add(reply.usage)
            except ModelCallError as e:
                result.usage.add(None, failed=True, attempts=e.attempts, latency_s=e.latency_s)
                result.model_failures += 1
                result.model_error = clip_error(str(e))
                log.warning("replan at step %d: the model call failed; the arm holds for this block: %s", step, e)
                ep.errors.append(
                    f"replan at step {step}: the model call failed, so the arm held still: {clip_error(str(e))}"
                )
        if reply is not None:
            try:
                parsed = parse_reply(reply.text)
            except ReplyError as e:
                result.reply_errors += 1
                keeps = "the previous control kept running" if self.sandbox.has_control else "the arm held still"
                ep.errors.append(f"your reply at step {step} was rejected ({type(e).__name__}): {e}; {keeps}")
                log.warning("replan at step %d: reply rejected (%s): %s", step, type(e).__name__, e)
            ep.history.add(ep.turn.history_content(), bounded_reply_text(reply.text))
        ep.last_reply_code = None
        loaded = parsed is not None and self._install(ep, parsed, step)
        if parsed is None:
            status: str | None = "model call failed" if reply is None else "reply rejected"
        else:
            status = None if loaded else "control block did not load"
        span.code(
            valid=loaded,
            status=status,
            code=parsed.control if parsed else None,
            skills=len(parsed.skills) if parsed else 0,
        )
        for error in ep.errors:
            span.sandbox_error(error, step=step, kind="replan")
        request = getattr(self.coder, "request_kwargs", lambda: {"model": self.model_name})()
        usage = None
        if reply is not None and text is None:  # the static prefix (Blocks A, B, C) is what caching can reuse
            usage = {**reply.usage.to_dict(), "static_prefix_tokens": count_tokens("\n".join(system))}
        ep.log.write_replan(
            n,
            request,
            messages,
            ep.turn.named_images(),
            bounded_reply_text(reply.text) if reply else None,
            parsed.control if parsed else None,
            parsed.skills if parsed else {},
            list(ep.errors),
            usage,
        )
        ep.log.add_trace(self._trace(ep, replan=n, reply_ok=parsed is not None, errors=list(ep.errors)))
        block = ControlBlock(self.sandbox, self._low, self._high, step, ep.gripper, use_program=reply is not None)
        record = {
            "replan": n,
            "start": step,
            "reply_ok": parsed is not None,
            "errors": list(ep.errors),
            "usage": usage or {},
        }
        ep.block_images = ep.images
        return block, record

    def _install(self, ep: _Episode, parsed: ControlReply, step: int) -> bool:
        """Write the reply's skills and load its program; whether the program loaded."""
        result = ep.result
        for name, source in parsed.skills.items():
            written = self.library.write(name, source, check=self.sandbox.check_import)
            if written.error is None:
                result.skills_written += 1
            else:
                result.skill_errors += 1
                ep.errors.append(f"replan at step {step}: {written.error}")
                log.warning("replan at step %d: %s", step, written.error.splitlines()[0])
        error = self.sandbox.load(parsed.control)
        if error is not None:
            result.reply_errors += 1
            keeps = "the previous control kept running" if self.sandbox.has_control else "the arm held still"
            hint = self.protocol.import_hint(error)
            ep.errors.append(f"replan at step {step}: {error}\n-> {keeps}" + (f"\n-> {hint}" if hint else ""))
            log.warning("replan at step %d: the control block did not load; %s", step, keeps)
            return False
        ep.code = ep.last_reply_code = parsed.control
        return True

    def _end_block(self, ep: _Episode, block: ControlBlock, record: dict[str, Any]) -> None:
        result = ep.result
        try:
            ep.printed = self.sandbox.printed() if block.use_program else []
        except ControlError as e:  # e.g. a frame forged by the program, found when its prints are read
            ep.printed = []
            block.errors.append(
                f"after step {ep.step - 1}: {e}\n-> the program is gone; the arm holds until the next program loads"
            )
        result.runtime_errors += len(block.errors)
        result.fallback_steps += block.fallback_steps
        ep.errors += block.errors
        ep.gripper = block.gripper
        code = ep.code if block.use_program else None
        actions = compact_actions(np.array(block.actions), block.start, block.fallback_from, np.array(block.hand))
        ep.log.write_actions(result.replans - 1, actions)
        in_history = code is not None and code == ep.last_reply_code and self.H > 0
        ep.report = BlockReport(block.start, ep.step, ep.block_images, code, actions, block.errors, in_history)
        result.steps, result.success = ep.step, bool(ep.info["success"])
        record.update(
            end=ep.step,
            code=code,
            fallback_steps=block.fallback_steps,
            actions=actions,
            runtime_errors=list(block.errors),
            printed=list(ep.printed),
        )

    def _close_episode(self, ep: _Episode) -> None:
        """Finish the episode's video and span (at its end, at a new reset, at close)."""
        if ep.video is not None:
            ep.video.maybe_capture(
                self.env,
                ep.step,
                block=ep.result.replans - 1,
                gripper=ep.gripper,
                errors=ep.report.errors if ep.report else (),
                force=True,
            )
            ep.video.close()
            ep.video = None
        if ep.span is not None:
            r = ep.result
            ep.span.result(r.success, r.steps, r.replans, r.usage)
            ep.span.end()
            ep.span = None

    def _finish(self, ep: _Episode) -> None:
        self._close_episode(ep)
        ep.done = True
        result = ep.result
        ep.log.add_trace(self._trace(ep, final=True))
        result.trace = ep.log.trace
        ep.log.write_episode({k: v for k, v in result.to_dict().items() if k != "trace"})

    def _trace(
        self,
        ep: _Episode,
        replan: int | None = None,
        reply_ok: bool | None = None,
        errors: list[str] | None = None,
        final: bool = False,
    ) -> BoundaryRecord:
        obs, info = ep.obs, ep.info
        return BoundaryRecord(
            step=ep.step,
            ee_pos=np.round(obs["ee_pos"], 4).tolist(),
            gripper_opening=round(float(obs["gripper_opening"][0]), 4),
            gripper_command=round(ep.gripper, 3),
            objects=scene_facts(self.env, obs, ep.start_heights),
            success=bool(info["success"]),
            predicates=dict(info["predicates"]),
            replan=replan,
            reply_ok=reply_ok,
            errors=errors,
            final=final,
        )

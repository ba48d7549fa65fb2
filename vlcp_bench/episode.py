"""Run one :class:`~vlcp_bench.jobs.EpisodeJob` and turn its outcome into a result row.

Runs in a thread of a worker process (or of a Ray actor), many episodes at once: it
builds the env and the agent itself and returns a plain dict, so nothing but the job
crosses the process boundary. A sweep that stops passes ``cancel`` (a
``threading.Event``): the episode then ends at its next step or model-call wait with
:class:`~agents.llm.Cancelled`, and is not recorded (a rerun runs it again).
"""

from __future__ import annotations

import json
import shutil
import threading
import time
import traceback
from pathlib import Path
from typing import Any

import gymnasium as gym

from agents.llm import CallGate, Cancelled
from vlcp_bench.jobs import EpisodeJob
from vlcp_bench.recovery import analyze, pick_targets

EXPERT_MODEL = "expert"
"""Model name that runs the privileged scripted expert instead of a coder."""
PLUGIN_PREFIX = "py:"
"""``py:package.module:factory``: ``factory(task)`` returns a Coder or a per-step Policy."""
SCRIPTED_PREFIX = "vlcp/scripted"
"""Results of the embedded scripted coder are always labelled scripted."""


def episode_dir(out_dir: Path, job: EpisodeJob) -> Path:
    return Path(out_dir) / "episodes" / job.slug


def skills_dir(out_dir: Path, job: EpisodeJob) -> Path:
    """``shared``: one library for the sweep; ``reset``: a fresh one per episode."""
    base = Path(out_dir) / "skills"
    return base / "shared" if job.skills == "shared" else base / job.slug


class CancellableEnv(gym.Wrapper):
    """Raises :class:`~agents.llm.Cancelled` at the first ``step`` after ``cancel`` is set."""

    def __init__(self, env: gym.Env, cancel: threading.Event):
        super().__init__(env)
        self.cancel = cancel

    def step(self, action):
        if self.cancel.is_set():
            raise Cancelled("the sweep was stopped")
        return self.env.step(action)


def run_job(
    job: EpisodeJob,
    out_dir: str,
    llm_kwargs: dict[str, Any] | None = None,
    recording: dict[str, Any] | None = None,
    *,
    cancel: threading.Event | None = None,
    gate: CallGate | None = None,
) -> dict[str, Any]:
    """Run the episode; any failure becomes a row with ``error`` set, never a lost episode.

    ``cancel`` and ``gate`` come from the sweep (:mod:`vlcp_bench.runner`): a stop raises
    :class:`~agents.llm.Cancelled` out of here (the episode's folder is removed), and
    every model call goes through the sweep's budget and limits.
    """
    import vlcp_gym  # noqa: F401  (first: registers envs, picks the GL backend)
    from vlcp_gym import unwrap

    log_dir = episode_dir(Path(out_dir), job)
    if log_dir.exists():  # an interrupted earlier attempt: start clean
        shutil.rmtree(log_dir)
    log_dir.mkdir(parents=True)
    row: dict[str, Any] = {"key": job.key, **job.to_dict(), "log_dir": str(log_dir.relative_to(out_dir))}
    start = time.perf_counter()
    env = None
    try:
        env_kwargs: dict[str, Any] = {"task": job.task}
        if job.reframe:
            env_kwargs["reframe_instruction"] = True
        if job.perception != "privileged":
            env_kwargs["perception"] = job.perception
        env = gym.make(f"VLCP/{job.family}-v0", **env_kwargs)
        if cancel is not None:
            env = CancellableEnv(env, cancel)
        base = unwrap(env)
        row["instruction"] = base.instruction
        if job.model == EXPERT_MODEL:
            row.update(_run_policy(env, job, None))
        elif job.model.startswith(PLUGIN_PREFIX):
            agent = load_plugin(job.model)(base.task)
            if hasattr(agent, "act"):
                row.update(_run_policy(env, job, agent))
            elif hasattr(agent, "complete"):
                row.update(_run_coder(env, job, Path(out_dir), log_dir, {}, coder=agent, recording=recording))
            elif callable(agent):
                row.update(_run_coder(env, job, Path(out_dir), log_dir, {}, writer=agent, recording=recording))
            else:
                raise TypeError(
                    f"--model {job.model}: the factory returned {type(agent).__name__}, which is "
                    "neither a Policy (act), a Coder (complete) nor a code-as-action callable"
                )
        else:
            kwargs = llm_kwargs or {}
            if cancel is not None or gate is not None:  # a coder that holds the sweep's handles
                from agents.coder import make_coder

                coder = make_coder(job.model, cancel=cancel, gate=gate, **kwargs)
                row.update(_run_coder(env, job, Path(out_dir), log_dir, {}, coder=coder, recording=recording))
            else:
                row.update(_run_coder(env, job, Path(out_dir), log_dir, kwargs, recording=recording))
        env.close()
        row.setdefault("error", None)
    except Cancelled:  # the sweep stopped: no row; the rerun starts this episode afresh
        if env is not None:
            env.close()
        shutil.rmtree(log_dir, ignore_errors=True)
        raise
    except Exception as err:  # recorded, so the sweep goes on and the episode is not lost
        row.update(success=False, error=f"{type(err).__name__}: {err}", traceback=traceback.format_exc())
    row["wall_s"] = round(time.perf_counter() - start, 3)
    return row


def load_plugin(model: str):
    """The factory named by ``py:package.module:factory``."""
    import importlib

    target = model[len(PLUGIN_PREFIX) :]
    module_name, sep, attr = target.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"--model {model!r}: write py:package.module:factory")
    factory = getattr(importlib.import_module(module_name), attr, None)
    if not callable(factory):
        raise ValueError(f"--model {model!r}: {module_name} has no callable {attr!r}")
    return factory


def _run_policy(env, job: EpisodeJob, policy) -> dict[str, Any]:
    """A per-step policy; ``None`` is the privileged scripted expert."""
    from agents import ScriptedExpert, run_policy_episode

    privileged = policy is None
    if privileged:  # the expert is the reference: it acts on the truth under every perception mode
        from vlcp_gym.perception import PrivilegedView

        env = PrivilegedView(env)
    policy = ScriptedExpert(env.unwrapped.task) if privileged else policy
    result = run_policy_episode(env, policy, seed=job.seed)
    row = {"success": result.success, "steps": result.steps, "replans": 0, "privileged": privileged}
    if privileged:
        row["failed_grasps"] = policy.misses
    return row


def _run_coder(
    env,
    job: EpisodeJob,
    out_dir: Path,
    log_dir: Path,
    llm_kwargs: dict[str, Any],
    coder=None,
    writer=None,
    recording: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The VLCP loop with a model string, a Coder, or a code-as-action ``writer(obs, info) -> reply``."""
    from agents import ReplanWrapper
    from agents.tracing import tracer_for

    rec = recording or {}
    tracer = tracer_for(rec.get("otel"), bool(rec.get("otel_text")), rec.get("traceparent"))

    image_size = tuple(int(v) for v in job.image_size.split("x")) if job.image_size else None
    model = None if writer is not None else coder or job.model
    with ReplanWrapper(
        env,
        model=model,
        K=job.K,
        protocol=job.protocol,
        H=job.H,
        image_size=image_size,
        skill_dir=skills_dir(out_dir, job),
        reset_skills=job.skills == "reset",
        log_dir=log_dir,
        video=bool(rec.get("video")),
        tracer=tracer,
        **(llm_kwargs if model == job.model else {}),
    ) as agent:
        if writer is None:
            result = agent.run_episode(seed=job.seed)
        else:
            obs, info = agent.reset(seed=job.seed)
            done = False
            while not done:
                obs, _, terminated, truncated, info = agent.step(writer(obs, info))
                done = terminated or truncated
            result = agent.result
    row = result.to_dict()
    if result.every_call_failed:  # a misconfigured or unreachable model, not a task failure
        row["error"] = f"ModelCallError: all {result.replans} model calls failed; last: {result.model_error}"
    trace = row.pop("trace", None) or []
    episode_log = Path(result.log_dir)
    row["log_dir"] = str(episode_log.relative_to(out_dir))
    task = env.unwrapped.task
    targets = pick_targets(task.goal, task.objects)
    row["recovery"] = analyze(trace, targets) if targets else None
    row["calls"] = call_records(episode_log, trace)
    row["scripted"] = job.model.startswith(SCRIPTED_PREFIX)
    return row


def call_records(episode_log: Path, trace: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One record per replan: its usage, latency, static-prefix size and code validity."""
    valid = {r["replan"]: r.get("reply_ok") for r in trace if "replan" in r}
    records = []
    for folder in sorted(episode_log.glob("replan_*")):
        n = int(folder.name.split("_")[-1])
        usage = json.loads((folder / "usage.json").read_text()) if (folder / "usage.json").exists() else {}
        record = {
            k: usage[k]
            for k in ("prompt_tokens", "cached_tokens", "output_tokens", "latency_s", "cost_usd")
            if k in usage
        }
        if "static_prefix_tokens" in usage:
            record["static_prefix_tokens"] = usage["static_prefix_tokens"]
        record["code_valid"] = valid.get(n)
        records.append(record)
    return records

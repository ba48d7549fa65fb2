"""Run one :class:`~vlcp_bench.jobs.EpisodeJob` and turn its outcome into a result row.

Runs in a worker process (or a Ray task): it builds the env and the agent itself and
returns a plain dict, so nothing but the job crosses the process boundary.
"""

from __future__ import annotations

import json
import shutil
import time
import traceback
from pathlib import Path
from typing import Any

from vlcp_bench.jobs import EpisodeJob
from vlcp_bench.recovery import analyze, pick_targets

EXPERT_MODEL = "expert"
"""Model name that runs the privileged scripted expert instead of a coder."""
SCRIPTED_PREFIX = "vlcp/scripted"
"""Results of the embedded scripted coder are always labelled scripted."""


def episode_dir(out_dir: Path, job: EpisodeJob) -> Path:
    return Path(out_dir) / "episodes" / job.slug


def skills_dir(out_dir: Path, job: EpisodeJob) -> Path:
    """``shared``: one library for the sweep; ``reset``: a fresh one per episode."""
    base = Path(out_dir) / "skills"
    return base / "shared" if job.skills == "shared" else base / job.slug


def run_job(job: EpisodeJob, out_dir: str, llm_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run the episode; any failure becomes a row with ``error`` set, never a lost episode."""
    import vlcp_gym  # noqa: F401  (first: registers envs, picks the GL backend)

    import gymnasium as gym

    log_dir = episode_dir(Path(out_dir), job)
    if log_dir.exists():  # an interrupted earlier attempt: start clean
        shutil.rmtree(log_dir)
    log_dir.mkdir(parents=True)
    row: dict[str, Any] = {"key": job.key, **job.to_dict(), "log_dir": str(log_dir.relative_to(out_dir))}
    start = time.perf_counter()
    try:
        env_kwargs: dict[str, Any] = {"task": job.task}
        if job.reframe:
            env_kwargs["reframe_instruction"] = True
        env = gym.make(f"VLCP/{job.family}-v0", **env_kwargs)
        row["instruction"] = env.unwrapped.instruction
        if job.model == EXPERT_MODEL:
            row.update(_run_expert(env, job))
        else:
            row.update(_run_coder(env, job, Path(out_dir), log_dir, llm_kwargs or {}))
        env.close()
        row["error"] = None
    except Exception as err:  # recorded, so the sweep goes on and the episode is not lost
        row.update(success=False, error=f"{type(err).__name__}: {err}", traceback=traceback.format_exc())
    row["wall_s"] = round(time.perf_counter() - start, 3)
    return row


def _run_expert(env, job: EpisodeJob) -> dict[str, Any]:
    from agents import ScriptedExpert, run_policy_episode

    expert = ScriptedExpert(env.unwrapped.task)
    result = run_policy_episode(env, expert, seed=job.seed)
    return {
        "success": result.success,
        "steps": result.steps,
        "replans": 0,
        "failed_grasps": expert.misses,
        "recovered": None,
        "privileged": True,
    }


def _run_coder(env, job: EpisodeJob, out_dir: Path, log_dir: Path, llm_kwargs: dict[str, Any]) -> dict[str, Any]:
    from agents import ReplanWrapper

    with ReplanWrapper(env, model=job.model, K=job.K, skill_dir=skills_dir(out_dir, job),
                       reset_skills=job.skills == "reset", log_dir=log_dir, **llm_kwargs) as agent:
        result = agent.run_episode(seed=job.seed)
    row = result.to_dict()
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
        record = {k: usage[k] for k in ("prompt_tokens", "cached_tokens", "output_tokens", "latency_s", "cost_usd")
                  if k in usage}
        if "static_prefix_tokens" in usage:
            record["static_prefix_tokens"] = usage["static_prefix_tokens"]
        record["code_valid"] = valid.get(n)
        records.append(record)
    return records

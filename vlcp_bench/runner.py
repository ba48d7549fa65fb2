"""Run a sweep's jobs, many episodes in flight on a few processes, appending rows as they finish.

Finished episodes (by key) in ``results.jsonl`` are skipped, so rerunning an interrupted
sweep with the same output directory runs exactly the missing ones.

**Episodes in flight.** ``workers`` episodes run at once, spread over at most one
process per core (``processes``); each process runs its share in threads, because an
episode mostly waits (for its model, or in MuJoCo and the sandbox, which release the
GIL). A process imports litellm and MuJoCo once and has one GL context, which the
renderers of its envs share (:mod:`vlcp_gym.rendering`); each episode keeps its own env
and its own sandbox worker. ``workers == 1`` runs in this process. Local processes are
started with ``forkserver`` (:mod:`vlcp_bench.processes`): forking a process that made
a GL context hangs. ``executor="ray"`` (:mod:`vlcp_bench.ray_backend`) is the same
design on a Ray cluster: one actor per core (``processes``, default: the cluster's
CPUs), many episodes each.

**Stopping.** :meth:`SweepControl.stop` (a signal handler may call it: it only sets a
field) cancels the episodes in flight at their next step or model-call wait; their
processes end, and a rerun runs them again. Only this process writes
``results.jsonl``, one complete row per finished episode.

**Budget and provider limits** (:class:`~vlcp_bench.gate.Limits`). Every model call of every episode
passes one gate shared by all processes: ``max_calls`` and ``max_cost`` (US dollars by
litellm's prices) bound the spend recorded in ``<out>/budget.json`` over every run in
that directory; ``max_concurrent_calls`` and ``rpm`` bound the calls in flight and the
requests per minute. When the budget is spent no episode starts; running episodes
finish, or end (unrecorded) at their first call that the budget refuses; a rerun with
a larger budget resumes.
"""

from __future__ import annotations

import json
import os
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vlcp_bench.episode import EXPERT_MODEL, PLUGIN_PREFIX
from vlcp_bench.gate import POLL_S, Limits, SharedGate
from vlcp_bench.hosting import CANCEL_GRACE_S, Backend, ThreadBackend
from vlcp_bench.jobs import EpisodeJob
from vlcp_bench.processes import ProcessBackend, die_with_parent, end_forkserver, start_forkserver
from vlcp_bench.ray_backend import RayBackend
from vlcp_bench.results import ResultsStore

__all__ = ["Limits", "SharedGate", "SweepControl", "die_with_parent", "load_ledger", "pending", "prestart", "run_sweep"]
OnRow = Callable[[dict[str, Any]], None]
LEDGER_FILE = "budget.json"


class SweepControl:
    """What the caller sees of a running sweep (spend, episodes) and how it stops it.

    Args:
        limits: the budget and provider limits.
        calls, cost: what earlier runs in the output directory spent (``budget.json``).
    """

    def __init__(self, limits: Limits | None = None, calls: int = 0, cost: float = 0.0):
        self.limits = limits or Limits()
        self.calls, self.cost, self.unpriced = int(calls), float(cost), 0
        self.finished = self.cancelled = self.lost = 0
        self.stop_reason: str | None = None
        """Set by :meth:`stop`: in-flight episodes are cancelled."""
        self.budget_reason: str | None = None
        """Set when the budget is spent: no episode starts any more."""
        self._backend: Backend | None = None
        self._saved_at = 0.0

    def stop(self, reason: str) -> None:
        """Cancel the episodes in flight and start no more (safe in a signal handler: it only sets a field)."""
        if self.stop_reason is None:
            self.stop_reason = reason

    def kill(self) -> None:
        """End every worker process of the sweep now (a second Ctrl-C; safe in a signal handler)."""
        if self._backend is not None:
            self._backend.kill()

    @property
    def starting(self) -> bool:
        """Whether new episodes may start."""
        return self.stop_reason is None and self.budget_reason is None


def load_ledger(out_dir: Path) -> tuple[int, float]:
    """``(calls, cost_usd)`` that earlier runs in ``out_dir`` spent (``budget.json``; zeros when absent)."""
    path = Path(out_dir) / LEDGER_FILE
    try:
        data = json.loads(path.read_text())
        return int(data.get("calls", 0)), float(data.get("cost_usd", 0.0))
    except (OSError, ValueError, TypeError, AttributeError):
        return 0, 0.0


def save_ledger(out_dir: Path, calls: int, cost: float, unpriced: int = 0) -> None:
    path = Path(out_dir) / LEDGER_FILE
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"calls": calls, "cost_usd": round(cost, 8), "unpriced_calls": unpriced}))
    os.replace(tmp, path)


def pending(jobs: list[EpisodeJob], store: ResultsStore) -> list[EpisodeJob]:
    done = store.done_keys()
    return [job for job in jobs if job.key not in done]


def run_sweep(
    jobs: list[EpisodeJob],
    out_dir: Path,
    workers: int = 1,
    executor: str = "local",
    ray_address: str | None = None,
    llm_kwargs: dict[str, Any] | None = None,
    on_row: OnRow | None = None,
    recording: dict[str, Any] | None = None,
    processes: int | None = None,
    control: SweepControl | None = None,
    on_spend: Callable[[SweepControl], None] | None = None,
) -> ResultsStore:
    """Run every job not yet in ``out_dir/results.jsonl``; ``on_row`` sees each new row.

    ``control`` stops the sweep and holds its budget and spend (default: no limits);
    ``on_spend`` sees it whenever the spend changes.
    """
    store = ResultsStore(out_dir)
    todo = pending(jobs, store)
    control = control or SweepControl()

    def finish(row: dict[str, Any]) -> None:
        store.append(row)
        control.finished += 1
        if on_row is not None:
            on_row(row)

    if not todo:
        end_forkserver()  # started early by prestart(), not needed
        return store
    needs_litellm = _needs_litellm(todo)
    if executor == "ray":
        backend: Backend = RayBackend(
            todo, workers, processes, ray_address, out_dir, llm_kwargs, recording, control, needs_litellm
        )
    elif not _local_processes(executor, workers, processes):
        backend = ThreadBackend(out_dir, llm_kwargs, recording, control)
    else:
        backend = ProcessBackend(len(todo), workers, processes, out_dir, llm_kwargs, recording, control, needs_litellm)
    control._backend = backend
    try:
        _drive(backend, todo, workers, finish, control, Path(out_dir), on_spend)
    finally:
        backend.shutdown()
        _account(backend, control, Path(out_dir), on_spend, force=True)
        control._backend = None
    return store


def _needs_litellm(jobs: list[EpisodeJob]) -> bool:
    return any(job.model != EXPERT_MODEL and not job.model.startswith(PLUGIN_PREFIX) for job in jobs)


def _local_processes(executor: str, workers: int, processes: int | None) -> bool:
    return executor == "local" and (workers > 1 or bool(processes))


def prestart(jobs: list[EpisodeJob], workers: int = 1, executor: str = "local", processes: int | None = None) -> None:
    """Start what :func:`run_sweep` with these arguments will need and can start early: the forkserver of
    its worker processes, whose imports then overlap the caller's work (the preflight call)."""
    if jobs and _local_processes(executor, workers, processes):
        start_forkserver(_needs_litellm(jobs))


# ---------------------------------------------------------------------- the driving loop
def _drive(
    backend: Backend, todo: list[EpisodeJob], workers: int, finish, control: SweepControl, out_dir: Path, on_spend
) -> None:
    waiting = deque(todo)
    in_flight: set[str] = set()
    deadline: float | None = None
    while True:
        _account(backend, control, out_dir, on_spend)
        if control.budget_reason is None:
            control.budget_reason = control.limits.exhausted(control.calls, control.cost)
        if control.stop_reason is not None and deadline is None:
            backend.cancel()
            deadline = time.monotonic() + CANCEL_GRACE_S
        while control.starting and waiting and len(in_flight) < workers:
            job = waiting.popleft()
            backend.submit(job)
            in_flight.add(job.key)
        if not in_flight:
            return
        if deadline is not None and time.monotonic() > deadline:
            control.lost += len(in_flight)  # cancelled but not yet closed: their processes are killed
            return
        for kind, key, payload in backend.poll(POLL_S):
            in_flight.discard(key)
            if kind == "row":
                finish(payload)
            elif kind == "cancelled":
                control.cancelled += 1
            else:  # "lost": the process that ran it died
                control.lost += 1


def _account(backend: Backend, control: SweepControl, out_dir: Path, on_spend, force: bool = False) -> None:
    """Copy the gate's spend into ``control``; save the ledger (at most twice a second, and at the end)."""
    spend = backend.spend()
    changed = spend != (control.calls, control.cost, control.unpriced)
    control.calls, control.cost, control.unpriced = spend
    now = time.monotonic()
    if force or (changed and now - control._saved_at > 0.5):
        save_ledger(out_dir, *spend)
        control._saved_at = now
    if changed and on_spend is not None:
        on_spend(control)

"""Run a sweep's jobs, many episodes in flight on a few processes, appending rows as they finish.

Finished episodes (by key) in ``results.jsonl`` are skipped, so rerunning an interrupted
sweep with the same output directory runs exactly the missing ones.

**Episodes in flight.** ``workers`` episodes run at once, spread over at most one
process per core (``processes``); each process runs its share in threads, because an
episode mostly waits (for its model, or in MuJoCo and the sandbox, which release the
GIL). A process imports litellm and MuJoCo once; each episode keeps its own env (and
its renderer) and its own sandbox worker. ``workers == 1`` runs in this process.
Local processes are started with ``forkserver``: forking a process that made a GL
context hangs. ``executor="ray"`` is the same design on a Ray cluster: one actor per
core (``processes``, default: the cluster's CPUs), many episodes each.

**Stopping.** :meth:`SweepControl.stop` (a signal handler may call it: it only sets a
field) cancels the episodes in flight at their next step or model-call wait; their
processes end, and a rerun runs them again. Only this process writes
``results.jsonl``, one complete row per finished episode.

**Budget and provider limits** (:class:`Limits`). Every model call of every episode
passes one gate shared by all processes: ``max_calls`` and ``max_cost`` (US dollars by
litellm's prices) bound the spend recorded in ``<out>/budget.json`` over every run in
that directory; ``max_concurrent_calls`` and ``rpm`` bound the calls in flight and the
requests per minute. When the budget is spent no episode starts; running episodes
finish, or end (unrecorded) at their first call that the budget refuses; a rerun with
a larger budget resumes.
"""

from __future__ import annotations

import faulthandler
import json
import multiprocessing as mp
import os
import queue as queue_mod
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.llm import BudgetExhausted, CallUsage, Cancelled
from vlcp_bench.episode import EXPERT_MODEL, PLUGIN_PREFIX, run_job
from vlcp_bench.jobs import EpisodeJob
from vlcp_bench.results import ResultsStore

OnRow = Callable[[dict[str, Any]], None]
CANCEL_GRACE_S = 2.0
"""After a stop, how long cancelled episodes get to close their envs and sandboxes before their process is killed."""
POLL_S = 0.1
LEDGER_FILE = "budget.json"


@dataclass(frozen=True)
class Limits:
    """The sweep's budget (over every run in its output directory) and its provider limits."""

    max_cost: float | None = None
    max_calls: int | None = None
    max_concurrent_calls: int | None = None
    rpm: float | None = None

    def exhausted(self, calls: int, cost: float) -> str | None:
        """Why no further call may start, or None."""
        if self.max_calls is not None and calls >= self.max_calls:
            return f"--max-calls {self.max_calls} reached ({calls} model calls made)"
        if self.max_cost is not None and cost >= self.max_cost:
            return f"--max-cost {self.max_cost:g} reached (${cost:.4f} spent)"
        return None

    @property
    def any(self) -> bool:
        return any(v is not None for v in (self.max_cost, self.max_calls, self.max_concurrent_calls, self.rpm))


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
        self._backend: _Backend | None = None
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
        return store
    needs_litellm = any(job.model != EXPERT_MODEL and not job.model.startswith(PLUGIN_PREFIX) for job in todo)
    if executor == "ray":
        backend: _Backend = _RayBackend(
            todo, workers, processes, ray_address, out_dir, llm_kwargs, recording, control, needs_litellm
        )
    elif workers <= 1 and not processes:
        backend = _ThreadBackend(out_dir, llm_kwargs, recording, control)
    else:
        backend = _ProcessBackend(len(todo), workers, processes, out_dir, llm_kwargs, recording, control, needs_litellm)
    control._backend = backend
    try:
        _drive(backend, todo, workers, finish, control, Path(out_dir), on_spend)
    finally:
        backend.shutdown()
        _account(backend, control, Path(out_dir), on_spend, force=True)
        control._backend = None
    return store


# ---------------------------------------------------------------------- the driving loop
def _drive(
    backend: _Backend, todo: list[EpisodeJob], workers: int, finish, control: SweepControl, out_dir: Path, on_spend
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


def _account(backend: _Backend, control: SweepControl, out_dir: Path, on_spend, force: bool = False) -> None:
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


# ---------------------------------------------------------------------- the gate
class SharedGate:
    """The :class:`~agents.llm.CallGate` of a local sweep: counters and a semaphore shared by its processes.

    Built from ``multiprocessing`` primitives of the ``forkserver`` context and handed to
    each worker process when it starts.
    """

    def __init__(self, limits: Limits, calls: int = 0, cost: float = 0.0, context=None):
        ctx = context or mp.get_context("forkserver")
        self.limits = limits
        self._lock = ctx.Lock()
        self._calls = ctx.Value("q", int(calls), lock=False)
        self._cost = ctx.Value("d", float(cost), lock=False)
        self._unpriced = ctx.Value("q", 0, lock=False)
        self._next = ctx.Value("d", 0.0, lock=False)
        n = limits.max_concurrent_calls
        self._slots = ctx.BoundedSemaphore(n) if n else None

    def acquire(self, cancel: threading.Event | None) -> None:
        if self._slots is not None:
            while not self._slots.acquire(timeout=POLL_S):
                if cancel is not None and cancel.is_set():
                    raise Cancelled("the sweep was stopped while a call waited for a slot")
        with self._lock:
            reason = self.limits.exhausted(self._calls.value, self._cost.value)
            if reason is None:
                self._calls.value += 1
        if reason is not None:
            if self._slots is not None:
                self._slots.release()
            raise BudgetExhausted(reason)

    def pace(self, cancel: threading.Event | None) -> None:
        if not self.limits.rpm:
            return
        with self._lock:
            now = time.monotonic()  # CLOCK_MONOTONIC: one clock for every process of the machine
            start = max(now, self._next.value)
            self._next.value = start + 60.0 / self.limits.rpm
        _wait(start - now, cancel)

    def release(self, usage: CallUsage | None) -> None:
        with self._lock:
            if usage is not None:
                if usage.cost_usd is None:
                    self._unpriced.value += 1
                else:
                    self._cost.value += float(usage.cost_usd)
        if self._slots is not None:
            self._slots.release()

    def spend(self) -> tuple[int, float, int]:
        with self._lock:
            return int(self._calls.value), float(self._cost.value), int(self._unpriced.value)


def _wait(seconds: float, cancel: threading.Event | None) -> None:
    if seconds <= 0:
        return
    if cancel is None:
        time.sleep(seconds)
    elif cancel.wait(seconds):
        raise Cancelled("the sweep was stopped while a call waited for its turn")


# ---------------------------------------------------------------------- one process's episodes
class _Episodes:
    """The episodes of one process, each in its own thread; results go to ``report(kind, key, payload)``."""

    def __init__(self, out_dir, llm_kwargs, recording, gate, cancel: threading.Event, report):
        self.out_dir, self.llm_kwargs, self.recording = str(out_dir), llm_kwargs, recording
        self.gate, self.cancel, self.report = gate, cancel, report
        self.threads: list[threading.Thread] = []

    def start(self, job: EpisodeJob) -> None:
        thread = threading.Thread(target=self._run, args=(job,), name=f"episode {job.task} {job.seed}", daemon=True)
        self.threads = [t for t in self.threads if t.is_alive()] + [thread]
        thread.start()

    def _run(self, job: EpisodeJob) -> None:
        try:
            row = run_job(job, self.out_dir, self.llm_kwargs, self.recording, cancel=self.cancel, gate=self.gate)
        except Cancelled as err:
            self.report("cancelled", job.key, err.reason)
        except BaseException as err:  # noqa: BLE001 - run_job records errors; this is a bug: say so, lose the row
            self.report("lost", job.key, f"{type(err).__name__}: {err}")
        else:
            self.report("row", job.key, row)

    def join(self, timeout: float) -> None:
        end = time.monotonic() + timeout
        for thread in self.threads:
            thread.join(max(0.0, end - time.monotonic()))


def _warm_up(llm_kwargs: dict[str, Any] | None, needs_litellm: bool, episodes: int = 1) -> None:
    """Import MuJoCo, the envs and (for model strings) litellm once per process, before any episode.

    With several episodes in one process, a sandbox request sleeps in ``poll`` at once
    instead of busy-waiting for its reply (``agents.sandbox.SPIN_S``): the spin saves a
    wake-up for one episode on an idle core, but many episodes on few cores spend the
    CPU that their sandboxes need to answer (20% of an episode's CPU, measured).
    """
    import vlcp_gym  # noqa: F401

    if episodes > 1:
        from agents import sandbox

        sandbox.SPIN_S = 0.0
    if needs_litellm:
        from agents.llm import import_litellm

        import_litellm()


MALLOC_ARENAS = 2


def _few_malloc_arenas() -> None:
    """At most :data:`MALLOC_ARENAS` glibc malloc arenas in this process (``M_ARENA_MAX``).

    glibc gives threads up to 8 arenas per core, each keeping its freed memory; with dozens
    of episode threads that is hundreds of MB of RSS (0.5 GB for 57 episodes, measured) for
    no speed, since the GIL serializes most allocations anyway.
    """
    import ctypes

    try:
        ctypes.CDLL(None).mallopt(-8, MALLOC_ARENAS)  # M_ARENA_MAX
    except (OSError, AttributeError):  # not glibc
        pass


class _Backend:
    """Where episodes run: ``submit`` one, ``poll`` for ``(kind, key, payload)`` messages, ``cancel`` all."""

    def submit(self, job: EpisodeJob) -> None: ...

    def poll(self, timeout: float) -> list[tuple[str, str, Any]]: ...

    def cancel(self) -> None: ...

    def spend(self) -> tuple[int, float, int]: ...

    def shutdown(self) -> None: ...

    def kill(self) -> None:
        """End every process of the sweep now (nothing to do when the episodes run in this process)."""


class _ThreadBackend(_Backend):
    """``workers`` episodes in threads of this process (``--workers 1``)."""

    def __init__(self, out_dir, llm_kwargs, recording, control: SweepControl):
        self.gate = SharedGate(control.limits, control.calls, control.cost)
        self._cancel = threading.Event()
        self._results: queue_mod.SimpleQueue = queue_mod.SimpleQueue()
        self._episodes = _Episodes(
            out_dir, llm_kwargs, recording, self.gate, self._cancel, lambda *msg: self._results.put(msg)
        )

    def submit(self, job):
        self._episodes.start(job)

    def poll(self, timeout):
        try:
            first = self._results.get(timeout=timeout)
        except queue_mod.Empty:
            return []
        out = [first]
        while not self._results.empty():
            out.append(self._results.get())
        return out

    def cancel(self):
        self._cancel.set()

    def spend(self):
        return self.gate.spend()

    def shutdown(self):
        self._cancel.set()
        self._episodes.join(CANCEL_GRACE_S)


def _host(
    slots: int,
    inbox,
    outbox,
    cancel_all,
    gate: SharedGate,
    out_dir: str,
    llm_kwargs,
    recording,
    main_pid: int,
    needs_litellm: bool,
) -> None:
    """A worker process: runs the episodes sent to ``inbox`` in threads until it reads ``None``."""
    die_with_parent(main_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group: the main process decides
    _few_malloc_arenas()
    faulthandler.register(signal.SIGUSR1, all_threads=True)  # `kill -USR1 <pid>`: every thread's stack on stderr
    cancel = threading.Event()

    def watch() -> None:
        cancel_all.wait()
        cancel.set()

    threading.Thread(target=watch, name="cancel-watch", daemon=True).start()
    _warm_up(llm_kwargs, needs_litellm, slots)
    episodes = _Episodes(out_dir, llm_kwargs, recording, gate, cancel, lambda *msg: outbox.put(msg))
    while True:
        job = inbox.get()
        if job is None:
            break
        episodes.start(job)
    episodes.join(CANCEL_GRACE_S if cancel_all.is_set() else 365 * 86400.0)
    outbox.close()
    outbox.join_thread()
    os._exit(0)  # abandoned model-call threads must not hold the exit


class _ProcessBackend(_Backend):
    """At most one process per core (or ``processes``), ``workers`` episodes over them in threads."""

    def __init__(
        self, n_jobs, workers, processes, out_dir, llm_kwargs, recording, control: SweepControl, needs_litellm: bool
    ):
        ctx = mp.get_context("forkserver")
        # The forkserver imports MuJoCo, the envs and litellm once; each worker process is a fork of it (no GL
        # context is ever made there), so it starts in milliseconds and shares those pages.
        os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
        ctx.set_forkserver_preload(["vlcp_bench.runner", *(["litellm"] if needs_litellm else [])])
        n = max(1, min(processes or os.cpu_count() or 1, workers, n_jobs))
        self.slots = [workers // n + (i < workers % n) for i in range(n)]
        self.gate = SharedGate(control.limits, control.calls, control.cost, ctx)
        self._cancel = ctx.Event()
        self._outbox = ctx.Queue()
        self._inboxes = [ctx.Queue() for _ in range(n)]
        self._load = [0] * n
        self._where: dict[str, int] = {}
        self._procs = [
            ctx.Process(
                target=_host,
                name=f"vlcp-bench host {i}",
                daemon=True,
                args=(
                    self.slots[i],
                    self._inboxes[i],
                    self._outbox,
                    self._cancel,
                    self.gate,
                    str(out_dir),
                    llm_kwargs,
                    recording,
                    os.getpid(),
                    needs_litellm,
                ),
            )
            for i in range(n)
        ]
        from multiprocessing import forkserver

        self._forkserver = getattr(forkserver, "_forkserver", None)
        ours = getattr(self._forkserver, "_forkserver_pid", 0) is None  # it starts with our first process
        for proc in self._procs:
            proc.start()
        self._forkserver_pid = getattr(self._forkserver, "_forkserver_pid", None) if ours else None
        self._dead: set[int] = set()

    def submit(self, job):
        live = [i for i in range(len(self._procs)) if i not in self._dead]
        if not live:
            raise RuntimeError("every worker process of the sweep died; see the messages above")
        i = min(live, key=lambda j: self._load[j] - self.slots[j])  # the most free slots
        self._load[i] += 1
        self._where[job.key] = i
        self._inboxes[i].put(job)

    def poll(self, timeout):
        out = []
        try:
            out.append(self._outbox.get(timeout=timeout))
            while True:
                out.append(self._outbox.get_nowait())
        except queue_mod.Empty:
            pass
        except (EOFError, OSError):
            pass
        for _, key, _ in out:
            i = self._where.pop(key, None)
            if i is not None:
                self._load[i] -= 1
        for i, proc in enumerate(self._procs):  # a dead process loses its episodes (a rerun runs them)
            if i not in self._dead and proc.exitcode is not None:
                self._dead.add(i)
                for key in [k for k, j in self._where.items() if j == i]:
                    del self._where[key]
                    out.append(("lost", key, f"worker process exited with {proc.exitcode}"))
        return out

    def cancel(self):
        self._cancel.set()

    def spend(self):
        return self.gate.spend()

    def shutdown(self):
        if self._where:
            self._cancel.set()
        for inbox in self._inboxes:
            try:
                inbox.put(None)
            except (OSError, ValueError):
                pass
        end = time.monotonic() + (1.0 if self._cancel.is_set() else 30.0)
        for proc in self._procs:
            proc.join(max(0.0, end - time.monotonic()))
        for proc in self._procs:
            if proc.is_alive():  # its sandboxes die with it (parent-death signal)
                proc.kill()
                proc.join()
        for q in (*self._inboxes, self._outbox):
            q.close()
            q.cancel_join_thread()
        self._end_forkserver()

    def _end_forkserver(self) -> None:
        """End the forkserver this sweep started: it holds litellm and MuJoCo, and its interpreter's
        teardown takes seconds when it is merely told to stop."""
        pid, self._forkserver_pid = self._forkserver_pid, None
        if pid is None:
            return
        try:
            os.kill(pid, signal.SIGKILL)
            self._forkserver._stop()  # reaps it and forgets it: a later sweep starts a fresh one
        except (OSError, AttributeError, TypeError):
            pass

    def kill(self) -> None:
        """End every worker process and the forkserver now (a second Ctrl-C; safe in a signal handler)."""
        for pid in (*(proc.pid for proc in self._procs if proc.exitcode is None), self._forkserver_pid):
            if pid is not None:
                try:
                    os.kill(pid, signal.SIGKILL)
                except OSError:
                    pass


def die_with_parent(main_pid: int | None = None) -> None:
    """Pool initializer: this worker dies with the sweep's main process, even when that was SIGKILLed.

    The worker's parent is the forkserver, which stays up while any worker holds its
    "alive" pipe, so the parent-death signal (``PR_SET_PDEATHSIG``, set too) alone is not
    enough: a daemon thread waits on a pidfd of the main process and exits the worker
    when it ends. The worker's sandboxes (bubblewrap ``--die-with-parent``) go with it.
    """
    import ctypes
    import select

    parent = os.getppid()
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux
        pass
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)
    if main_pid is None:
        return
    try:
        fd = os.pidfd_open(main_pid)
    except ProcessLookupError:
        os._exit(1)
    except (OSError, AttributeError):  # no pidfds (old kernel, not Linux): poll instead
        fd = None

    def watch() -> None:
        if fd is not None:
            select.select([fd], [], [])
        else:
            while True:
                try:
                    os.kill(main_pid, 0)
                except ProcessLookupError:
                    break
                except PermissionError:
                    pass
                threading.Event().wait(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="die-with-main", daemon=True).start()


# ---------------------------------------------------------------------- Ray
class _GateState:
    """The gate's counters in one Ray actor (the cluster-wide :class:`SharedGate`)."""

    def __init__(self, limits: Limits, calls: int, cost: float):
        self.limits, self.calls, self.cost, self.unpriced = limits, calls, cost, 0
        self.busy, self.next = 0, 0.0

    def try_acquire(self) -> str | None:
        """``"ok"``, ``"wait"`` (no free slot) or why the budget refuses."""
        n = self.limits.max_concurrent_calls
        if n and self.busy >= n:
            return "wait"
        reason = self.limits.exhausted(self.calls, self.cost)
        if reason is not None:
            return reason
        self.calls += 1
        self.busy += 1
        return "ok"

    def turn(self) -> float:
        now = time.monotonic()
        start = max(now, self.next)
        self.next = start + 60.0 / self.limits.rpm if self.limits.rpm else 0.0
        return start - now

    def release(self, cost: float | None, called: bool) -> None:
        self.busy = max(0, self.busy - 1)
        if called:
            if cost is None:
                self.unpriced += 1
            else:
                self.cost += cost

    def spend(self) -> tuple[int, float, int]:
        return self.calls, self.cost, self.unpriced


class RayGate:
    """The :class:`~agents.llm.CallGate` of a Ray sweep: a client of one :class:`_GateState` actor."""

    def __init__(self, actor, limits: Limits):
        self.actor, self.limits = actor, limits

    def acquire(self, cancel):
        import ray

        while True:
            answer = ray.get(self.actor.try_acquire.remote())
            if answer == "ok":
                return
            if answer != "wait":
                raise BudgetExhausted(answer)
            _wait(POLL_S, cancel)

    def pace(self, cancel):
        if self.limits.rpm:
            import ray

            _wait(ray.get(self.actor.turn.remote()), cancel)

    def release(self, usage):
        self.actor.release.remote(None if usage is None else usage.cost_usd, usage is not None)


class _RayHost:
    """A Ray actor that runs many episodes at once in threads (``max_concurrency``)."""

    def __init__(self, gate: RayGate, out_dir: str, llm_kwargs, recording, needs_litellm: bool, slots: int):
        _few_malloc_arenas()
        _warm_up(llm_kwargs, needs_litellm, slots)
        self.cancelled = threading.Event()
        self.gate, self.out_dir, self.llm_kwargs, self.recording = gate, out_dir, llm_kwargs, recording

    def run(self, job: EpisodeJob) -> tuple[str, str, Any]:
        try:
            return (
                "row",
                job.key,
                run_job(job, self.out_dir, self.llm_kwargs, self.recording, cancel=self.cancelled, gate=self.gate),
            )
        except Cancelled as err:
            return "cancelled", job.key, err.reason

    def cancel(self) -> None:
        self.cancelled.set()


class _RayBackend(_Backend):
    def __init__(
        self, todo, workers, processes, ray_address, out_dir, llm_kwargs, recording, control, needs_litellm: bool
    ):
        try:
            import ray
        except ImportError:
            raise RuntimeError("--executor ray needs Ray: pip install 'vlcp-gym[ray]'") from None
        self.ray = ray
        if not ray.is_initialized():
            ray.init(address=ray_address, include_dashboard=False, log_to_driver=False)
        cores = int(ray.cluster_resources().get("CPU", 1)) or 1
        n = max(1, min(processes or cores, workers, len(todo)))
        self.slots = [workers // n + (i < workers % n) for i in range(n)]
        self._gate_actor = ray.remote(num_cpus=0)(_GateState).remote(control.limits, control.calls, control.cost)
        gate = RayGate(self._gate_actor, control.limits)
        host = ray.remote(_RayHost)
        self._hosts = [
            host.options(num_cpus=1, max_concurrency=s + 1).remote(
                gate, str(out_dir), llm_kwargs, recording, needs_litellm, s
            )
            for s in self.slots
        ]
        self._load = [0] * n
        self._refs: dict[Any, tuple[str, int]] = {}
        self._final: tuple[int, float, int] | None = None

    def submit(self, job):
        i = min(range(len(self._hosts)), key=lambda j: self._load[j] - self.slots[j])
        self._load[i] += 1
        self._refs[self._hosts[i].run.remote(job)] = (job.key, i)

    def poll(self, timeout):
        if not self._refs:
            time.sleep(timeout)
            return []
        ready, _ = self.ray.wait(list(self._refs), num_returns=1, timeout=timeout)
        out = []
        for ref in ready:
            key, i = self._refs.pop(ref)
            self._load[i] -= 1
            try:
                out.append(self.ray.get(ref))
            except Exception as err:  # noqa: BLE001 - the actor died: the episode is lost, a rerun runs it
                out.append(("lost", key, f"{type(err).__name__}: {err}"))
        return out

    def cancel(self):
        for host in self._hosts:
            host.cancel.remote()

    def spend(self):
        if self._final is not None:
            return self._final
        return tuple(self.ray.get(self._gate_actor.spend.remote()))

    def shutdown(self):
        if self._refs:
            self.cancel()
            self.ray.wait(list(self._refs), num_returns=len(self._refs), timeout=CANCEL_GRACE_S)
        time.sleep(0.05)  # the last release() calls are asynchronous
        self._final = self.spend()
        for actor in (*self._hosts, self._gate_actor):
            self.ray.kill(actor)

    def kill(self) -> None:
        for host in self._hosts:
            self.ray.kill(host)

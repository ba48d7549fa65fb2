"""The local backend: at most one worker process per core, each running many episodes in threads;
processes that end with the sweep's main process, however it ends."""

from __future__ import annotations

import atexit
import faulthandler
import multiprocessing as mp
import os
import queue as queue_mod
import signal
import threading
import time
from typing import TYPE_CHECKING, Any

from vlcp_bench.gate import SharedGate
from vlcp_bench.hosting import CANCEL_GRACE_S, Backend, Episodes, few_malloc_arenas, warm_up

if TYPE_CHECKING:
    from vlcp_bench.runner import SweepControl


def host(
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
    few_malloc_arenas()
    faulthandler.register(signal.SIGUSR1, all_threads=True)  # `kill -USR1 <pid>`: every thread's stack on stderr
    cancel = threading.Event()

    def watch() -> None:
        cancel_all.wait()
        cancel.set()

    threading.Thread(target=watch, name="cancel-watch", daemon=True).start()
    warm_up(needs_litellm)
    episodes = Episodes(out_dir, llm_kwargs, recording, gate, cancel, lambda *msg: outbox.put(msg))
    while True:
        job = inbox.get()
        if job is None:
            break
        episodes.start(job)
    episodes.join(CANCEL_GRACE_S if cancel_all.is_set() else 365 * 86400.0)
    outbox.close()
    outbox.join_thread()
    os._exit(0)  # abandoned model-call threads must not hold the exit


PRELOAD = ("vlcp_bench.runner", "vlcp_gym", "agents.replan", "agents.coder")
"""What the forkserver imports for every worker process (none of it makes a GL context)."""
_STARTED: set[int] = set()
"""Pids of the forkservers that :func:`start_forkserver` started in this process (a sweep ends them)."""


def _server() -> Any:
    """multiprocessing's forkserver of this process (its private state: ``_forkserver_pid``, ``_stop``)."""
    from multiprocessing import forkserver

    return forkserver._forkserver


def start_forkserver(needs_litellm: bool) -> None:
    """Start the forkserver of the worker processes now (no-op when it runs).

    Its imports (MuJoCo, the envs and, for model strings, litellm: seconds of CPU) then
    run while the caller does other work, e.g. the preflight call, which imports litellm
    too. Each worker process is a fork of it (no GL context is ever made there), so it
    starts in milliseconds and shares those pages. The sweep that uses it ends it.
    """
    os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
    server = _server()
    before = server._forkserver_pid
    if before is None:
        server.set_forkserver_preload([*PRELOAD, *(["litellm"] if needs_litellm else [])])
    server.ensure_running()
    if server._forkserver_pid is not None and server._forkserver_pid != before:  # started here, not reused
        _STARTED.add(server._forkserver_pid)
        atexit.register(end_forkserver)  # an exit before any sweep (a spent budget) leaves none behind


def end_forkserver() -> None:
    """End the forkserver that :func:`start_forkserver` started, if it runs: it holds litellm and MuJoCo,
    and its interpreter's teardown takes seconds when it is merely told to stop."""
    server = _server()
    pid = server._forkserver_pid
    if pid is None or pid not in _STARTED:
        return
    _STARTED.discard(pid)
    try:
        os.kill(pid, signal.SIGKILL)
        server._stop()  # reaps it and forgets it: a later sweep starts a fresh one
    except (OSError, AttributeError, TypeError):
        pass


class ProcessBackend(Backend):
    """At most one process per core (or ``processes``), ``workers`` episodes over them in threads."""

    def __init__(
        self, n_jobs, workers, processes, out_dir, llm_kwargs, recording, control: SweepControl, needs_litellm: bool
    ):
        ctx = mp.get_context("forkserver")
        start_forkserver(needs_litellm)  # a no-op when the caller started it early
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
                target=host,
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
        for proc in self._procs:
            proc.start()
        pid = _server()._forkserver_pid
        self._forkserver_pid = pid if pid in _STARTED else None  # for kill(); shutdown() ends it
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
        self._forkserver_pid = None
        end_forkserver()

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

"""Where a sweep's episodes run: the interface of a backend, the episodes of one process (each in a
thread), and the backend that runs them in this process (``--workers 1``)."""

from __future__ import annotations

import abc
import queue as queue_mod
import threading
import time
from typing import TYPE_CHECKING, Any

from agents.llm import Cancelled
from vlcp_bench.episode import run_job
from vlcp_bench.gate import SharedGate
from vlcp_bench.jobs import EpisodeJob

if TYPE_CHECKING:
    from vlcp_bench.runner import SweepControl

CANCEL_GRACE_S = 2.0
"""After a stop, how long cancelled episodes get to close their envs and sandboxes before their process is killed."""


class Episodes:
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


def warm_up(needs_litellm: bool) -> None:
    """Import MuJoCo, the envs and (for model strings) litellm once per process, before any episode.

    (Each sandbox decides its own busy-wait: none while other sandboxes of its process run,
    see :class:`agents.sandbox.Sandbox`'s ``spin_s``.)
    """
    import vlcp_gym  # noqa: F401

    if needs_litellm:
        from agents.llm import import_litellm

        import_litellm()


MALLOC_ARENAS = 2


def few_malloc_arenas() -> None:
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


class Backend(abc.ABC):
    """Where episodes run: ``submit`` one, ``poll`` for ``(kind, key, payload)`` messages, ``cancel`` all."""

    @abc.abstractmethod
    def submit(self, job: EpisodeJob) -> None:
        """Start ``job``."""

    @abc.abstractmethod
    def poll(self, timeout: float) -> list[tuple[str, str, Any]]:
        """``(kind, key, payload)`` of the episodes that ended (``row``, ``cancelled`` or ``lost``), waiting up to
        ``timeout`` s for the first."""

    @abc.abstractmethod
    def cancel(self) -> None:
        """Cancel the episodes in flight."""

    @abc.abstractmethod
    def spend(self) -> tuple[int, float, int]:
        """``(calls, cost, unpriced calls)`` of the gate."""

    @abc.abstractmethod
    def shutdown(self) -> None:
        """Wait for (or end) the episodes and processes; the backend is not used afterwards."""

    def kill(self) -> None:  # noqa: B027 - a default, not an abstract method
        """End every process of the sweep now (nothing to do when the episodes run in this process)."""


class ThreadBackend(Backend):
    """``workers`` episodes in threads of this process (``--workers 1``)."""

    def __init__(self, out_dir, llm_kwargs, recording, control: SweepControl):
        self.gate = SharedGate(control.limits, control.calls, control.cost)
        self._cancel = threading.Event()
        self._results: queue_mod.SimpleQueue = queue_mod.SimpleQueue()
        self._episodes = Episodes(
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

"""The gate every model call of a sweep passes: its budget (calls, cost) and provider limits (calls in
flight, requests per minute), shared by the sweep's processes."""

from __future__ import annotations

import multiprocessing as mp
import threading
import time
from dataclasses import dataclass

from agents.llm import BudgetExhausted, CallUsage, Cancelled

POLL_S = 0.1
"""How often a waiting call checks whether the sweep was stopped (s)."""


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
        wait_or_cancel(start - now, cancel)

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


def wait_or_cancel(seconds: float, cancel: threading.Event | None) -> None:
    """Sleep ``seconds``; :class:`~agents.llm.Cancelled` if ``cancel`` is set meanwhile."""
    if seconds <= 0:
        return
    if cancel is None:
        time.sleep(seconds)
    elif cancel.wait(seconds):
        raise Cancelled("the sweep was stopped while a call waited for its turn")

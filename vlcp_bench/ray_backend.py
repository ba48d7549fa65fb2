"""The Ray backend: one actor per core, many episodes each, and the sweep's gate in one actor."""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Any

from agents.llm import BudgetExhausted, Cancelled
from vlcp_bench.episode import run_job
from vlcp_bench.gate import POLL_S, Limits, wait_or_cancel
from vlcp_bench.hosting import CANCEL_GRACE_S, Backend, few_malloc_arenas, warm_up
from vlcp_bench.jobs import EpisodeJob

if TYPE_CHECKING:
    pass


class GateState:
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
    """The :class:`~agents.llm.CallGate` of a Ray sweep: a client of one :class:`GateState` actor."""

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
            wait_or_cancel(POLL_S, cancel)

    def pace(self, cancel):
        if self.limits.rpm:
            import ray

            wait_or_cancel(ray.get(self.actor.turn.remote()), cancel)

    def release(self, usage):
        self.actor.release.remote(None if usage is None else usage.cost_usd, usage is not None)


class RayHost:
    """A Ray actor that runs many episodes at once in threads (``max_concurrency``)."""

    def __init__(self, gate: RayGate, out_dir: str, llm_kwargs, recording, needs_litellm: bool, slots: int):
        few_malloc_arenas()
        warm_up(needs_litellm)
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


class RayBackend(Backend):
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
        self._gate_actor = ray.remote(num_cpus=0)(GateState).remote(control.limits, control.calls, control.cost)
        gate = RayGate(self._gate_actor, control.limits)
        host = ray.remote(RayHost)
        self._hosts: list[Any] = [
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

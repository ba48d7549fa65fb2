"""Sweeps against slow remote models: signals stop them cleanly, budgets and provider limits hold.

The model is a fake OpenAI-compatible server on 127.0.0.1 (``llm_fakes``) that answers a
hold-still program after a delay; a sweep that gets a signal runs in a subprocess with its
own process group, as a user's shell runs it. Each sweep is small (2 replans per episode)
and the resumes run in this process through the API the CLI calls, so that few
interpreters import litellm.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from vlcp_bench.jobs import Condition, make_jobs, resolve_suite
from vlcp_bench.results import ResultsStore
from vlcp_bench.runner import Limits, SweepControl, load_ledger, pending, run_sweep

sys.path.insert(0, str(Path(__file__).parent))
from llm_fakes import HOLD, FakeModelServer, Turn, control_reply  # noqa: E402

BENCH = [sys.executable, "-m", "vlcp_bench.cli"]
ENV = {**os.environ, "OPENAI_API_KEY": "sk-fake", "LITELLM_LOCAL_MODEL_COST_MAP": "True"}


class CountingServer(FakeModelServer):
    """A fake server that counts requests in flight (``max_active``), stamps their arrival, and sends
    ``Retry-After`` with every 429."""

    def __init__(self, *args, retry_after: str = "1", **kwargs):
        super().__init__("openai", *args, **kwargs)
        self.active = self.max_active = 0
        self.arrivals: list[float] = []
        self.retry_after = retry_after

    def _handler(self):
        server, base = self, super()._handler()

        class Handler(base):
            def do_POST(self):
                with server._lock:
                    server.active += 1
                    server.max_active = max(server.max_active, server.active)
                    server.arrivals.append(time.monotonic())
                try:
                    super().do_POST()
                finally:
                    with server._lock:
                        server.active -= 1

            def send_response(self, code, message=None):
                super().send_response(code, message)
                if code == 429:
                    self.send_header("Retry-After", server.retry_after)

        return Handler


# ---------------------------------------------------------------------- the process tree, from /proc
def _stat(pid: int) -> tuple[int, str, int] | None:
    """``(parent pid, state, start time)`` of a live process, or None."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return int(fields[1]), fields[0], int(fields[19])


def descendants(root: int) -> dict[int, int]:
    """pid -> start time of every live descendant of ``root``."""
    parents: dict[int, list[int]] = {}
    starts: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            st = _stat(int(entry))
            if st is not None and st[1] != "Z":
                parents.setdefault(st[0], []).append(int(entry))
                starts[int(entry)] = st[2]
    out, stack = {}, [root]
    while stack:
        for child in parents.get(stack.pop(), []):
            out[child] = starts[child]
            stack.append(child)
    return out


def still_alive(snapshot: dict[int, int]) -> list[int]:
    alive = []
    for pid, start in snapshot.items():
        st = _stat(pid)
        if st is not None and st[2] == start and st[1] != "Z":
            alive.append(pid)
    return alive


def _sweep_args(server, out: Path, *extra: str) -> list[str]:
    return [
        *BENCH,
        "run",
        "--suite",
        "alphabet_soup",
        "--model",
        "openai/fake",
        "--api-base",
        server.api_base,
        "--llm-arg",
        "retries=0",
        "--out",
        str(out),
        *extra,
    ]


def _wait_for(predicate, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def _rows(out: Path) -> list[dict]:
    return ResultsStore(out).rows() if (out / "results.jsonl").exists() else []


def _check_lines(out: Path) -> None:
    path = out / "results.jsonl"
    if path.exists():
        data = path.read_bytes()
        assert not data or data.endswith(b"\n"), "a partial row"
        keys = [json.loads(line)["key"] for line in data.splitlines()]
        assert len(keys) == len(set(keys)), "a duplicated row"


@pytest.mark.parametrize("how", ["ctrl-c to the group", "SIGTERM to the main process", "ctrl-c twice"])
def test_a_signal_stops_the_sweep_within_5_s_and_leaves_no_process(tmp_path, how):
    out = tmp_path / "run"
    args = ["--K", "250", "--episodes", "6", "--workers", "3", "--processes", "2"]  # 2 replans per episode
    with CountingServer([Turn(control_reply(HOLD), delay=0.6)]) as server:
        proc = subprocess.Popen(
            _sweep_args(server, out, *args),
            env=ENV,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        try:
            # mid-sweep: three episodes in flight, each with its sandbox (and, for the first case, a row done)
            need_row = how == "ctrl-c to the group"

            def mid_sweep() -> bool:
                sandboxes = sum(_is_sandbox(p) for p in descendants(proc.pid))
                return len(server.requests) >= 3 and sandboxes >= 3 and (not need_row or bool(_rows(out)))

            assert _wait_for(mid_sweep, 120), "three episodes with sandboxes in flight"
            tree = descendants(proc.pid)
            sent = time.monotonic()
            if how == "SIGTERM to the main process":
                os.kill(proc.pid, signal.SIGTERM)
            else:
                os.killpg(proc.pid, signal.SIGINT)
                if how == "ctrl-c twice":
                    time.sleep(0.2)
                    os.killpg(proc.pid, signal.SIGINT)
            stdout, stderr = proc.communicate(timeout=10)
            exited = time.monotonic() - sent
            gone = _wait_for(lambda: not still_alive(tree), 5.0 - exited)
            assert exited < (1.5 if how == "ctrl-c twice" else 5.0), f"exited after {exited:.1f} s"
            assert gone, f"left behind: {[(_cmdline(p)[:80]) for p in still_alive(tree)]}"
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        assert proc.returncode == (143 if how.startswith("SIGTERM") else 130), stderr
        if how != "ctrl-c twice":
            assert "the same command resumes" in stdout and "episodes finished" in stdout
        _check_lines(out)
        finished = {r["key"] for r in _rows(out)}
        assert len(finished) < 6
        if how != "ctrl-c to the group":
            return  # the resume is checked once

        # The rerun (in this process: the sweep API the CLI calls) runs exactly the missing episodes, in 2
        # processes under a limit of 2 model calls in flight across them.
        jobs = make_jobs(resolve_suite(["alphabet_soup"]), [Condition("openai/fake", 250)], 6, 0)
        assert len(pending(jobs, ResultsStore(out))) == 6 - len(finished)  # the CLI's keys
        server.max_active = 0
        llm_kwargs = {"api_base": server.api_base, "api_key": "sk-fake", "retries": 0}
        control = SweepControl(Limits(max_concurrent_calls=2))
        run_sweep(jobs, out, workers=3, processes=2, llm_kwargs=llm_kwargs, control=control)
    rows = _rows(out)
    _check_lines(out)
    assert len(rows) == 6 and finished <= {r["key"] for r in rows}
    assert all(r["error"] is None and r["replans"] == 2 for r in rows)
    assert control.finished == 6 - len(finished) and control.calls == 2 * control.finished
    assert server.max_active == 2, f"{server.max_active} calls in flight at once (limit 2)"


def _is_sandbox(pid: int) -> bool:
    """A sandbox's interpreter (not the bubblewrap processes around it)."""
    cmd = _cmdline(pid)
    return "sandbox_worker" in cmd and not cmd.split(" ", 1)[0].endswith("bwrap")


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def test_the_budget_stops_the_sweep_and_a_larger_one_resumes(tmp_path):
    out = tmp_path / "run"
    base = [
        *BENCH,
        "run",
        "--suite",
        "alphabet_soup",
        "--model",
        "vlcp/hold",
        "--K",
        "250",
        "--episodes",
        "3",
        "--out",
        str(out),
    ]
    first = subprocess.run([*base, "--max-calls", "5"], env=ENV, capture_output=True, text=True, timeout=120)
    assert first.returncode == 3, first.stderr
    assert "--max-calls 5 reached" in first.stdout and "rerun with a larger budget" in first.stdout
    assert len(_rows(out)) == 2  # 2 calls each; the third episode's second call was refused: not recorded
    _check_lines(out)
    assert json.loads((out / "budget.json").read_text())["calls"] == 5

    again = subprocess.run([*base, "--max-calls", "5"], env=ENV, capture_output=True, text=True, timeout=60)
    assert again.returncode == 3 and "stopped before any episode" in again.stdout

    # a larger budget resumes (in this process: the sweep API the CLI calls, with the ledger the CLI reads)
    jobs = make_jobs(resolve_suite(["alphabet_soup"]), [Condition("vlcp/hold", 250)], 3, 0)
    assert len(pending(jobs, ResultsStore(out))) == 1  # the CLI's keys
    control = SweepControl(Limits(max_calls=40), *load_ledger(out))
    run_sweep(jobs, out, control=control)
    assert control.budget_reason is None and control.finished == 1
    rows = _rows(out)
    assert len(rows) == 3 and all(r["replans"] == 2 for r in rows)
    assert json.loads((out / "budget.json").read_text())["calls"] == 7


def test_the_cost_budget_refuses_calls_once_spent():
    from agents.llm import BudgetExhausted, CallUsage
    from vlcp_bench.runner import SharedGate

    gate = SharedGate(Limits(max_cost=0.10), calls=3, cost=0.04)  # what earlier runs spent
    gate.acquire(None)
    gate.release(CallUsage(cost_usd=0.05))
    gate.acquire(None)
    gate.release(CallUsage(cost_usd=None))  # an unpriced call is counted as such
    gate.acquire(None)
    gate.release(CallUsage(cost_usd=0.02))  # $0.11: the next call is refused
    with pytest.raises(BudgetExhausted, match="--max-cost 0.1 reached"):
        gate.acquire(None)
    assert gate.spend() == (6, pytest.approx(0.11), 1)


def test_retry_after_on_a_429_is_honoured():
    from agents.llm import LiteLLMCoder

    with CountingServer([Turn(status=429), Turn(control_reply(HOLD))], retry_after="1") as server:
        coder = LiteLLMCoder("openai/fake", api_base=server.api_base, api_key="sk-x", retries=2, backoff_s=0.01)
        reply = coder.complete([{"role": "user", "content": "go"}])
    assert "def control" in reply.text and reply.usage.attempts == 2
    gap = server.arrivals[1] - server.arrivals[0]
    assert 0.95 <= gap < 3.0, f"the retry came {gap:.2f} s after the 429 (Retry-After: 1)"


def test_requests_per_minute_and_cancellation_of_a_waiting_call():
    from agents.llm import Cancelled
    from vlcp_bench.runner import SharedGate

    gate = SharedGate(Limits(rpm=600))  # one request every 0.1 s
    stamps: list[float] = []

    def call():
        gate.acquire(None)
        gate.pace(None)
        stamps.append(time.monotonic())
        gate.release(None)

    threads = [threading.Thread(target=call) for _ in range(6)]
    start = time.monotonic()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    stamps.sort()  # the k-th request cannot go before its turn, k x 0.1 s after the first (a busy machine only delays)
    assert all(stamp - start >= k * 0.1 - 0.005 for k, stamp in enumerate(stamps))
    assert gate.spend()[0] == 6

    busy = SharedGate(Limits(max_concurrent_calls=1))
    busy.acquire(None)
    cancel = threading.Event()
    threading.Timer(0.2, cancel.set).start()
    t0 = time.monotonic()
    with pytest.raises(Cancelled):
        busy.acquire(cancel)  # waits for the slot until the sweep stops
    assert time.monotonic() - t0 < 1.0

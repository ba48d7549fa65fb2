"""A sweep against a slow remote model: wall time against the ideal, and the memory of the process tree.

A fake OpenAI-compatible server on 127.0.0.1 (``tests/llm_fakes.py``) answers every
request after ``--delay`` seconds with a hold-still program, so every episode at K=50 has
10 replans. ``vlcp-bench run --suite vlcp57 --K 50 --workers 57`` runs against it in its
own process group, while this script samples the memory of its whole process tree
(the main process, the forkserver, the worker processes, every sandbox and bubblewrap
process) from ``/proc``: the sum of RSS (shared pages counted once per process, an upper
bound) and the sum of PSS (shared pages split among their users: what the tree costs the
machine).

The ideal is what the longest episode needs on its own: its replans times the delay,
plus its simulation time (its wall time alone against a server without delay, minus that
server's latency), measured first on one task of each family.

    python -m benchmarks.remote_sweep               # delay 3 s, writes docs/benchmarks.md
    python -m benchmarks.remote_sweep --delay 1 --suite ObjectPicks --workers 10 --no-write
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from llm_fakes import HOLD, FakeModelServer, Turn, control_reply  # noqa: E402
from support import descendants  # noqa: E402

from benchmarks.report import machine, write_section  # noqa: E402

BENCH = [sys.executable, "-m", "vlcp_bench.cli"]
PAGE = os.sysconf("SC_PAGE_SIZE")


def calibration_tasks() -> list[str]:
    """The first vlcp57 task of each family."""
    from tasks import all_tasks

    first: dict[str, str] = {}
    for task in all_tasks():
        if task.vlcp57:
            first.setdefault(task.family, task.name)
    return list(first.values())


def tree(root: int) -> list[int]:
    """``root`` and every live descendant."""
    return [root, *descendants(root)]


def rss_bytes(pid: int) -> int:
    try:
        return int(Path(f"/proc/{pid}/statm").read_text().split()[1]) * PAGE
    except (OSError, IndexError, ValueError):
        return 0


TICK = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of ``pid`` itself so far."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / TICK
    except (OSError, IndexError, ValueError):
        return 0.0


def pss_bytes(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Pss:"):
                return int(line.split()[1]) * 1024
    except (OSError, IndexError, ValueError):
        pass
    return 0


def kind(pid: int, root: int) -> str:
    """What a process of the sweep is: main, forkserver, worker, bwrap or sandbox."""
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return "gone"
    if pid == root:
        return "main process"
    if "sandbox_worker" in cmd:
        return "bwrap" if cmd.split(" ", 1)[0].endswith("bwrap") else "sandbox worker"
    if "forkserver" in cmd:  # the worker processes are forks of the forkserver: same command line
        try:
            parent = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            return "gone"
        return "forkserver" if parent == root else "worker process"
    if "resource_tracker" in cmd:
        return "resource tracker"
    return "worker process"


class TreeMemory:
    """Samples the tree under ``pid`` in a thread: peak RSS sum (every 0.25 s), peak PSS sum (every 1 s),
    the RSS (PSS) by kind of process at the RSS (PSS) peak, and the CPU time by kind."""

    def __init__(self, pid: int):
        self.pid, self.peak_rss, self.peak_pss, self.peak_processes, self.cpu_s = pid, 0, 0, 0, 0.0
        self.last_row_s = float("nan")
        self.by_kind: dict[str, tuple[int, int]] = {}
        self.pss_by_kind: dict[str, tuple[int, int]] = {}
        self._cpu: dict[int, float] = {}
        self._kinds: dict[int, str] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        n = 0
        while not self._stop.wait(0.25):
            pids = tree(self.pid)
            self.peak_processes = max(self.peak_processes, len(pids))
            for p in pids:
                self._cpu[p] = max(self._cpu.get(p, 0.0), cpu_s(p))
                now = kind(p, self.pid)  # each sample: a fork becomes a sandbox or bwrap when it execs
                if now != "gone":
                    self._kinds[p] = now
            self.cpu_s = sum(self._cpu.values())
            sizes = {p: rss_bytes(p) for p in pids}
            total = sum(sizes.values())
            if total > self.peak_rss:
                self.peak_rss, self.by_kind = total, self._by_kind(sizes)
            if n % 4 == 0:
                pss = {p: pss_bytes(p) for p in pids}
                if sum(pss.values()) > self.peak_pss:
                    self.peak_pss, self.pss_by_kind = sum(pss.values()), self._by_kind(pss)
            n += 1

    def _by_kind(self, sizes: dict[int, int]) -> dict[str, tuple[int, int]]:
        kinds: dict[str, tuple[int, int]] = {}
        for p, size in sizes.items():
            k = self._kinds.get(p) or kind(p, self.pid)
            count, total = kinds.get(k, (0, 0))
            kinds[k] = (count + 1, total + size)
        return kinds

    def cpu_by_kind(self) -> dict[str, tuple[int, float]]:
        """``{kind: (processes, CPU s)}`` over every process seen."""
        out: dict[str, tuple[int, float]] = {}
        for p, seconds in self._cpu.items():
            k = self._kinds.get(p, "gone")
            count, total = out.get(k, (0, 0.0))
            out[k] = (count + 1, total + seconds)
        return out

    def __enter__(self) -> TreeMemory:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def run_bench(
    server: FakeModelServer, out: Path, suite: list[str], workers: int, K: int, extra: tuple[str, ...] = ()
) -> tuple[float, TreeMemory, str]:
    env = {**os.environ, "OPENAI_API_KEY": "sk-fake", "LITELLM_LOCAL_MODEL_COST_MAP": "True"}
    args = [
        *BENCH,
        "run",
        "--suite",
        *suite,
        "--model",
        "openai/fake",
        "--api-base",
        server.api_base,
        "--llm-arg",
        "retries=0",
        "--K",
        str(K),
        "--workers",
        str(workers),
        "--out",
        str(out),
        *extra,
    ]
    start = time.perf_counter()
    started = time.time()
    proc = subprocess.Popen(
        args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True, cwd=ROOT
    )
    try:
        with TreeMemory(proc.pid) as memory:
            output, _ = proc.communicate()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    wall = time.perf_counter() - start
    results = out / "results.jsonl"
    memory.last_row_s = results.stat().st_mtime - started if results.exists() else float("nan")
    if proc.returncode != 0:
        raise RuntimeError(f"vlcp-bench exited {proc.returncode}:\n{output[-3000:]}")
    return wall, memory, output


def rows(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]


def sweep_wall(output: str) -> float | None:
    for line in output.splitlines():
        if line.startswith("wall time "):
            return float(line.split()[2])
    return None


def _kinds(by_kind: dict[str, tuple[int, int]]) -> str:
    return "; ".join(
        f"{k} x{n} {size / 1e9:.2f} GB" for k, (n, size) in sorted(by_kind.items(), key=lambda kv: -kv[1][1])
    )


def _each(entry: tuple[int, int] | None) -> str:
    return "n/a" if not entry else f"{entry[1] / entry[0] / 1e6:.0f} MB"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--delay", type=float, default=3.0, help="seconds the fake server takes per reply")
    parser.add_argument("--suite", nargs="+", default=["vlcp57"])
    parser.add_argument("--workers", type=int, default=57)
    parser.add_argument("--K", type=int, default=50)
    parser.add_argument("--processes", type=int, default=None)
    parser.add_argument("--no-write", action="store_true", help="print, do not write docs/benchmarks.md")
    opts = parser.parse_args()
    extra = ("--processes", str(opts.processes)) if opts.processes else ()
    reply = Turn(control_reply(HOLD), prompt_tokens=3000, cached_tokens=2000, output_tokens=60)

    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="vlcp_remote_sweep_") as tmp:
        with FakeModelServer("openai", [reply]) as fast:  # the simulation time of an episode alone
            run_bench(fast, Path(tmp) / "alone", calibration_tasks(), 1, opts.K)
        alone = rows(Path(tmp) / "alone")
        sim = {r["task"]: r["wall_s"] - r["usage"]["latency_s"] for r in alone}

        slow = Turn(reply.text, delay=opts.delay, prompt_tokens=3000, cached_tokens=2000, output_tokens=60)
        with FakeModelServer("openai", [slow]) as server:
            wall, memory, output = run_bench(server, Path(tmp) / "sweep", opts.suite, opts.workers, opts.K, extra)
        done = rows(Path(tmp) / "sweep")
        requests = len(server.requests)

    load_after = os.getloadavg()[0]
    cores = os.cpu_count() or 1
    errors = sum(r["error"] is not None for r in done)
    cpu_kinds = "; ".join(  # no counts: a fork is counted under its parent's kind until it execs
        f"{k} {s:.0f} CPU-s" for k, (_, s) in sorted(memory.cpu_by_kind().items(), key=lambda kv: -kv[1][1])
    )
    sandbox_rss = _each(memory.by_kind.get("sandbox worker"))
    sandbox_pss = _each(memory.pss_by_kind.get("sandbox worker"))
    most = max(r["replans"] for r in done)
    ideal = most * opts.delay + max(sim.values())
    inner = sweep_wall(output)
    longest = max(r["wall_s"] for r in done)
    gb = 1e9
    command = (
        f"python -m benchmarks.remote_sweep --delay {opts.delay:g}"
        + (f" --suite {' '.join(opts.suite)}" if opts.suite != ["vlcp57"] else "")
        + (f" --workers {opts.workers}" if opts.workers != 57 else "")
    )
    suite = " ".join(opts.suite)
    slowest = max(sim.values())
    table = [
        ("wall time of the command (imports, preflight, sweep, summary and report)", f"**{wall:.1f} s**"),
        ("of which the sweep (`wall time` it prints, summary and report included)", f"{inner:.1f} s"),
        (
            "from the command's start to its last result row",
            f"{memory.last_row_s:.1f} s (ratio {memory.last_row_s / ideal:.2f})",
        ),
        ("longest episode (its own `wall_s`)", f"{longest:.1f} s"),
        (
            f"ideal: {most} replans x {opts.delay:g} s + the simulation time of an episode alone "
            f"({slowest:.1f} s, the slowest of {len(sim)} families)",
            f"{ideal:.1f} s",
        ),
        ("**ratio** wall time / ideal (target <= 2)", f"**{wall / ideal:.2f}**"),
        (
            f"CPU time of the tree (sampled per process; {cores} cores give {cores} CPU-s per second of wall time)",
            f"{memory.cpu_s:.0f} CPU-s",
        ),
        ("peak RSS of the tree, summed over its processes (target <= 4 GB)", f"**{memory.peak_rss / gb:.2f} GB**"),
        (
            "peak PSS of the tree (shared pages split among the processes that map them)",
            f"{memory.peak_pss / gb:.2f} GB",
        ),
    ]
    verdict = (
        f"Ratio <= 2: {'met' if wall / ideal <= 2 else 'not met'}; "
        f"RSS <= 4 GB: {'met' if memory.peak_rss <= 4 * gb else 'not met'}; "
        f"PSS <= 4 GB: {'met' if memory.peak_pss <= 4 * gb else 'not met'}."
    )
    body = "\n".join(
        [
            "## A sweep against a slow remote model (`benchmarks/remote_sweep.py`)",
            "",
            f"Command: `{command}`; {machine()}. A fake OpenAI-compatible server on 127.0.0.1 answers every request "
            f"after {opts.delay:g} s with a hold-still program, so every episode has {most} replans; `vlcp-bench run "
            f"--suite {suite} --model openai/fake --K {opts.K} --workers {opts.workers}` runs against it ({len(done)} "
            f"episodes, {errors} with errors, {requests} model requests). Memory is sampled from `/proc` over the "
            "command's whole process tree (main process, forkserver, worker processes, every sandbox and its "
            f"bubblewrap parents: {memory.peak_processes} processes at the peak).",
            "",
            "| measure | value |",
            "|---|---|",
            *(f"| {what} | {value} |" for what, value in table),
            "",
            f"Load average of the machine (other jobs included) before the run: {load_before:.1f}; after it: "
            f"{load_after:.1f} (the sweep's own threads count in it). At the RSS peak: {_kinds(memory.by_kind)}. "
            f"At the PSS peak: {_kinds(memory.pss_by_kind)}. CPU time by kind of process: {cpu_kinds}.",
            "",
            f"{verdict} The tree used {memory.cpu_s:.0f} CPU-s in {wall:.0f} s ({memory.cpu_s / wall:.1f} of the "
            f"{cores} cores); alone on {cores} cores the same work needs at least {memory.cpu_s / cores:.0f} s, so the "
            f"ratio there is bounded below by {max(memory.cpu_s / cores, ideal) / ideal:.2f}. Each worker process has "
            "one GL context that the renderers of its episodes share, each with a framebuffer of the prompt's image "
            f"size (`vlcp_gym/rendering.py`); each sandbox is an interpreter of its own with numpy ({sandbox_rss} RSS, "
            f"{sandbox_pss} PSS each).",
            "",
        ]
    )
    print(body)
    if not opts.no_write:
        write_section("remote_sweep", body)


if __name__ == "__main__":
    main()

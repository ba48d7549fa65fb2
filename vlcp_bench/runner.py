"""Run a sweep's jobs on local processes or a Ray cluster, appending rows as they finish.

Finished episodes (by key) in ``results.jsonl`` are skipped, so rerunning an interrupted
sweep with the same output directory runs exactly the missing ones. Local workers are
started with ``forkserver``: forking a process that made a GL context hangs.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, Callable

from vlcp_bench.episode import run_job
from vlcp_bench.jobs import EpisodeJob
from vlcp_bench.results import ResultsStore

OnRow = Callable[[dict[str, Any]], None]


def pending(jobs: list[EpisodeJob], store: ResultsStore) -> list[EpisodeJob]:
    done = store.done_keys()
    return [job for job in jobs if job.key not in done]


def run_sweep(jobs: list[EpisodeJob], out_dir: Path, workers: int = 1, executor: str = "local",
              ray_address: str | None = None, llm_kwargs: dict[str, Any] | None = None,
              on_row: OnRow | None = None, recording: dict[str, Any] | None = None) -> ResultsStore:
    """Run every job not yet in ``out_dir/results.jsonl``; ``on_row`` sees each new row."""
    store = ResultsStore(out_dir)
    todo = pending(jobs, store)

    def finish(row: dict[str, Any]) -> None:
        store.append(row)
        if on_row is not None:
            on_row(row)

    if executor == "ray":
        _run_ray(todo, out_dir, workers, ray_address, llm_kwargs, finish, recording)
    elif workers <= 1:
        for job in todo:
            finish(run_job(job, str(out_dir), llm_kwargs, recording))
    else:
        _run_local(todo, out_dir, workers, llm_kwargs, finish, recording)
    return store


def die_with_parent(main_pid: int | None = None) -> None:
    """Pool initializer: this worker dies with the sweep's main process, even when that was SIGKILLed.

    The worker's parent is the forkserver, which stays up while any worker holds its
    "alive" pipe, so the parent-death signal (``PR_SET_PDEATHSIG``, set too) alone is not
    enough: a daemon thread waits on a pidfd of the main process and exits the worker
    when it ends. The worker's sandboxes (bubblewrap ``--die-with-parent``) go with it.
    """
    import ctypes
    import os
    import select
    import signal
    import threading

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


def _run_local(todo, out_dir, workers, llm_kwargs, finish, recording=None) -> None:
    context = mp.get_context("forkserver")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=die_with_parent,
                             initargs=(os.getpid(),)) as pool:
        queue = iter(todo)
        running: set[Future] = set()
        for job in queue:  # keep at most `workers` in flight so a kill loses little
            running.add(pool.submit(run_job, job, str(out_dir), llm_kwargs, recording))
            if len(running) >= workers:
                break
        while running:
            finished, running = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                finish(future.result())
                job = next(queue, None)
                if job is not None:
                    running.add(pool.submit(run_job, job, str(out_dir), llm_kwargs, recording))


def _run_ray(todo, out_dir, workers, ray_address, llm_kwargs, finish, recording=None) -> None:
    try:
        import ray
    except ImportError:
        raise RuntimeError("--executor ray needs Ray: pip install 'vlcp-gym[ray]'") from None
    if not ray.is_initialized():
        ray.init(address=ray_address, include_dashboard=False, log_to_driver=False)
    remote = ray.remote(num_cpus=1)(run_job)
    in_flight = [remote.remote(job, str(out_dir), llm_kwargs, recording) for job in todo[: max(workers, 1)]]
    queue = iter(todo[max(workers, 1):])
    while in_flight:
        ready, in_flight = ray.wait(in_flight, num_returns=1)
        finish(ray.get(ready[0]))
        job = next(queue, None)
        if job is not None:
            in_flight.append(remote.remote(job, str(out_dir), llm_kwargs, recording))

"""``vlcp-bench``: run the paper's experiments and report them.

    vlcp-bench run --suite vlcp57 --model vlcp/scripted --K 50 --K T --episodes 1 --out runs/demo
    vlcp-bench report runs/demo

Every argument is checked before any episode starts. A rerun with the same ``--out``
resumes: finished episodes are kept, interrupted ones run again.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from pathlib import Path
from typing import Any

import typer

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__.split("\n")[0])


def _fail(message: str) -> None:
    typer.secho(f"error: {message}", fg="red", err=True)
    raise typer.Exit(2)


@app.command()
def run(
    suite: list[str] = typer.Option(
        ["vlcp57"], "--suite", help="vlcp57, all, ObjectPicks, Kitchen, LivingRoom or task ids"
    ),
    model: str = typer.Option(
        "vlcp/scripted",
        help="litellm model string; 'expert' (the scripted expert); or "
        "py:package.module:factory, where factory(task) returns a Coder or a per-step Policy",
    ),
    K: list[str] = typer.Option(["50"], "--K", help="replan cadence in steps; T = the horizon (open loop); repeatable"),
    protocol: list[str] = typer.Option(
        ["paper"],
        "--protocol",
        help="what the model is given: paper (the paper's "
        "seed API and observation) or full (this project's seed skills); repeatable",
    ),
    perception: list[str] = typer.Option(
        ["privileged"],
        "--perception",
        help="privileged, noisy, vision or vision+masks: what the observation reveals; repeatable",
    ),
    H: int = typer.Option(20, "--H", help="history pairs kept in each request"),
    image_size: str | None = typer.Option(None, help="WIDTHxHEIGHT of the prompt's images (default: the env's)"),
    episodes: int = typer.Option(1, help="episodes per task and K"),
    seed: int = typer.Option(0, help="seed of the first episode; episode i uses seed + i"),
    workers: int = typer.Option(
        1,
        help="episodes in flight at once; against a remote model, many more than cores "
        "(each process runs many episodes in threads)",
    ),
    processes: int | None = typer.Option(
        None,
        help="worker processes (Ray actors) the episodes are spread over (default: one per core, at most --workers)",
    ),
    max_cost: float | None = typer.Option(
        None,
        "--max-cost",
        help="budget in USD (litellm's prices) for every run in --out (its budget.json): no call starts beyond it",
    ),
    max_calls: int | None = typer.Option(None, "--max-calls", help="budget in model calls for every run in --out"),
    max_concurrent_calls: int | None = typer.Option(
        None, "--max-concurrent-calls", help="at most this many model calls in flight"
    ),
    rpm: float | None = typer.Option(None, "--rpm", help="at most this many model requests per minute"),
    out: Path = typer.Option(Path("runs/bench"), help="output directory (results.jsonl, summary, report)"),
    skills: str = typer.Option("reset", help="reset: a fresh skill library per episode; shared: one for the sweep"),
    reframe: bool = typer.Option(False, help="use the paper's reframed instruction on LIBERO-Object tasks"),
    executor: str = typer.Option("local", help="local (processes) or ray"),
    ray_address: str | None = typer.Option(None, help="Ray cluster address (with --executor ray)"),
    api_base: str | None = typer.Option(None, help="passed to litellm (a local OpenAI-compatible server, say)"),
    temperature: float | None = typer.Option(None, help="passed to litellm"),
    error_rate: float | None = typer.Option(None, help="vlcp/scripted: fraction of grasps planned wrong (0..1)"),
    video: bool = typer.Option(
        False, help="write each episode's video (episode.mp4 in its log folder; the report plays it)"
    ),
    otel: str | None = typer.Option(
        None,
        "--otel",
        help="export OpenTelemetry traces to this OTLP/HTTP endpoint (Phoenix: http://localhost:6006/v1/traces)",
    ),
    otel_text: bool = typer.Option(False, help="attach prompt, reply and code text to the spans (large)"),
    llm_arg: list[str] = typer.Option([], "--llm-arg", help="extra litellm keyword argument KEY=VALUE (JSON value)"),
) -> None:
    """Run a sweep (resumable), then write the summary and the report."""
    from vlcp_bench.jobs import (
        BenchArgumentError,
        Condition,
        condition_options,
        make_jobs,
        parse_image_size,
        parse_K,
        resolve_suite,
    )

    try:
        tasks = resolve_suite(suite)
        Ks = parse_K(K)
        image = parse_image_size(image_size)
    except BenchArgumentError as err:
        _fail(str(err))
    if workers < 1:
        _fail(f"--workers {workers}: must be at least 1")
    if processes is not None and processes < 1:
        _fail(f"--processes {processes}: must be at least 1")
    for name, limit in (
        ("--max-cost", max_cost),
        ("--max-calls", max_calls),
        ("--max-concurrent-calls", max_concurrent_calls),
        ("--rpm", rpm),
    ):
        if limit is not None and not limit > 0:
            _fail(f"{name} {limit}: must be more than 0")
    if seed < 0:
        _fail(f"--seed {seed}: must be >= 0 (episode i uses seed + i; environments take non-negative seeds)")
    if executor not in ("local", "ray"):
        _fail(f"--executor {executor!r}: use 'local' or 'ray'")
    if not model.strip():
        _fail("--model is empty; pass a litellm model string such as vlcp/scripted or anthropic/claude-sonnet-4-5")
    if model.startswith("py:"):
        from vlcp_bench.episode import load_plugin

        try:
            load_plugin(model)
        except (ValueError, ImportError) as err:
            _fail(str(err))
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        _fail(f"--out {out}: cannot write there ({err.strerror})")
    from vlcp_bench.results import OutDirBusyError, claim_out_dir

    try:
        out_lock = claim_out_dir(out)  # held until this process ends: one run per --out
    except OutDirBusyError as err:
        _fail(str(err))
    if error_rate is not None and not 0.0 <= error_rate <= 1.0:
        _fail(f"--error-rate {error_rate}: must lie in [0, 1]")
    if error_rate is not None and not model.startswith("vlcp/scripted"):
        _fail("--error-rate configures the embedded scripted coder; use it with --model vlcp/scripted")
    given: dict[str, Any] = {"api_base": api_base, "temperature": temperature, "error_rate": error_rate}
    llm_kwargs = {k: v for k, v in given.items() if v is not None}
    for item in llm_arg:
        key, sep, value = item.partition("=")
        if not sep or not key.isidentifier():
            _fail(f"--llm-arg {item!r}: write KEY=VALUE, e.g. --llm-arg max_tokens=2048")
        try:
            llm_kwargs[key] = json.loads(value)
        except json.JSONDecodeError:
            llm_kwargs[key] = value
    options = condition_options(llm_kwargs)
    conditions = [
        Condition(model, k, p, q, H, skills, reframe, image, options)
        for p in dict.fromkeys(protocol)
        for q in dict.fromkeys(perception)
        for k in Ks
    ]
    try:
        jobs = make_jobs(tasks, conditions, episodes, seed)
    except BenchArgumentError as err:
        _fail(str(err))
    from vlcp_bench.preflight import PreflightError, preflight
    from vlcp_bench.runner import prestart

    prestart(jobs, workers, executor, processes)  # the worker processes' imports overlap the preflight's
    try:
        preflight(model, llm_kwargs)
    except PreflightError as err:
        _fail(str(err))
    _save_config(out, suite, episodes, seed, conditions, llm_kwargs)
    from agents import tracing

    if otel is not None:
        if not tracing.available():
            _fail(f"--otel needs OpenTelemetry: {tracing.INSTALL_HINT}")
        problem = tracing.probe(otel)
        if problem:
            _fail(f"--otel {otel}: {problem}; start the collector first (Phoenix: phoenix serve)")
    if video:
        try:
            from agents.video import _require_ffmpeg

            _require_ffmpeg()
        except Exception as err:
            _fail(str(err))
    tracer = tracing.Tracer(otel, include_text=otel_text)

    from vlcp_bench.progress import SweepProgress
    from vlcp_bench.results import ResultsStore
    from vlcp_bench.runner import Limits, SweepControl, load_ledger, pending, run_sweep

    todo = pending(jobs, ResultsStore(out))
    typer.echo(f"{len(jobs)} episodes in the sweep, {len(jobs) - len(todo)} already done, {len(todo)} to run")
    limits = Limits(max_cost, max_calls, max_concurrent_calls, rpm)
    control = SweepControl(limits, *load_ledger(out))
    spent = limits.exhausted(control.calls, control.cost)
    if todo and spent:
        typer.echo(
            f"stopped before any episode: {spent} by earlier runs in {out}; {len(todo)} episodes not run. "
            "Rerun with a larger budget to resume."
        )
        raise typer.Exit(3)
    start = time.perf_counter()
    with (
        tracer.sweep(",".join(suite), model=model, K=Ks, episodes=episodes, workers=workers, out=str(out)) as sweep,
        SweepProgress(len(jobs), len(jobs) - len(todo), ResultsStore(out).rows(), control) as progress,
        _stop_on_signals(control),
    ):
        recording = {"video": video, "otel": otel, "otel_text": otel_text, "traceparent": tracer.traceparent()}
        store = run_sweep(
            jobs,
            out,
            workers,
            executor,
            ray_address,
            llm_kwargs,
            on_row=progress.update,
            recording=recording,
            processes=processes,
            control=control,
            on_spend=progress.spend,
        )
        done = [r for r in store.rows() if r["key"] in {job.key for job in jobs}]
        sweep.output(f"{sum(bool(r.get('success')) for r in done)}/{len(done)} episodes succeeded")
    tracer.shutdown()
    if control.stop_reason is not None or (control.budget_reason is not None and len(done) < len(jobs)):
        left = len(jobs) - len(done)
        why = control.stop_reason or control.budget_reason
        again = "the same command resumes" if control.stop_reason else "rerun with a larger budget to resume"
        typer.echo(
            f"stopped ({why}): {control.finished} episodes finished in this run, {len(done)} of {len(jobs)} "
            f"in the sweep; {left} not run; {again}."
        )
        if control.stop_reason is not None:  # the summary waits for the rerun: exit within seconds
            out_lock.release()
            _exit_now(130 if "SIGINT" in control.stop_reason else 143)
    if max_cost is not None and control.unpriced:
        typer.secho(
            f"warning: {control.unpriced} model calls had no price in litellm's map; --max-cost did not count them",
            fg="yellow",
            err=True,
        )
    keys = {job.key for job in jobs}
    rows = [r for r in store.rows() if r["key"] in keys]
    if rows:
        _write_outputs(out, rows, echo=True)
    typer.echo(f"wall time {time.perf_counter() - start:.1f} s; results in {out}/")
    out_lock.release()
    if control.budget_reason is not None and len(done) < len(jobs):
        raise typer.Exit(3)


def _exit_now(code: int) -> None:
    """Exit without the interpreter's teardown (litellm's alone takes 1-2 s); multiprocessing's clean-up still runs."""
    import multiprocessing.util
    import sys

    multiprocessing.util._exit_function()  # type: ignore[attr-defined]  # private, so typeshed omits it; atexit runs it
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


@contextlib.contextmanager
def _stop_on_signals(control):
    """SIGINT and SIGTERM stop the sweep (in-flight episodes cancelled, processes ended); a second one exits at once."""
    import signal

    def handle(signum, frame):
        name = signal.Signals(signum).name
        if control.stop_reason is None:
            control.stop(f"{name} received")
            os.write(2, f"\n{name}: stopping; in-flight episodes are cancelled (again to exit at once)\n".encode())
            return
        control.kill()
        os.write(2, f"\n{name} again: exiting now\n".encode())
        os._exit(130 if signum == signal.SIGINT else 143)

    previous = {s: signal.signal(s, handle) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


@app.command()
def report(out: Path = typer.Argument(..., help="output directory of a sweep")) -> None:
    """(Re)write summary.md, summary.json, the plots and report.html from results.jsonl."""
    from vlcp_bench.results import ResultsStore

    rows = ResultsStore(out).rows() if (out / "results.jsonl").exists() else []
    if not rows:
        _fail(f"{out} holds no results.jsonl with finished episodes; run `vlcp-bench run --out {out}` first")
    _write_outputs(out, rows, echo=True)


def _save_config(out: Path, suite, episodes, seed, conditions, llm_kwargs) -> None:
    from agents.logs import redact

    config = {
        "suite": suite,
        "episodes": episodes,
        "seed": seed,
        "conditions": [c.to_dict() for c in conditions],
        "llm_kwargs": redact(llm_kwargs),
    }
    tmp = out / "run.json.tmp"
    tmp.write_text(json.dumps(config, indent=1))
    os.replace(tmp, out / "run.json")


def _write_outputs(out: Path, rows: list[dict], echo: bool) -> None:
    from vlcp_bench import plots
    from vlcp_bench.analysis import summarize, summary_markdown
    from vlcp_bench.report import write_report

    summary = summarize(rows)
    markdown = summary_markdown(summary)
    for name, text in (("summary.md", markdown), ("summary.json", json.dumps(summary, indent=1))):
        tmp = out / (name + ".tmp")
        tmp.write_text(text)
        os.replace(tmp, out / name)
    figures = plots.write_all(summary, rows, out / "plots")
    write_report(out, summary, rows, figures)
    if echo:
        typer.echo(markdown)


def _spread_suite_values(argv: list[str]) -> list[str]:
    """``--suite a b`` as ``--suite a --suite b`` (click options take one value each), as the README writes it."""
    out: list[str] = []
    expecting = in_suite = False
    for i, arg in enumerate(argv):
        if arg == "--":
            out.extend(argv[i:])
            break
        if arg.startswith("-"):
            expecting, in_suite = arg == "--suite", arg.startswith("--suite=")
        elif expecting:
            expecting, in_suite = False, True
        elif in_suite:
            out.append("--suite")
        out.append(arg)
    return out


def main() -> None:
    import sys

    os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
    app(args=_spread_suite_values(sys.argv[1:]))


if __name__ == "__main__":
    main()

"""vlcp-bench: statistics, argument checks, resume after SIGKILL, workers, Ray, the report."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from html.parser import HTMLParser
from pathlib import Path

import pytest
from support import CHROMIUM_FLAGS, chromium

from vlcp_bench.jobs import BenchArgumentError, Condition, make_jobs, parse_K, resolve_suite
from vlcp_bench.results import ResultsStore
from vlcp_bench.runner import run_sweep
from vlcp_bench.stats import wilson

sys.path.insert(0, str(Path(__file__).parent))
from llm_fakes import FakeModelServer  # noqa: E402

BENCH = [sys.executable, "-m", "vlcp_bench.cli"]


def test_wilson_interval_matches_the_paper():
    pooled, open_loop = wilson(20, 57), wilson(2, 57)
    assert (round(100 * pooled.rate, 1), round(100 * pooled.ci_low, 1), round(100 * pooled.ci_high, 1)) == (
        35.1,
        24.0,
        48.1,
    )
    assert (round(100 * open_loop.rate, 1), round(100 * open_loop.ci_low, 1), round(100 * open_loop.ci_high, 1)) == (
        3.5,
        1.0,
        11.9,
    )
    assert wilson(0, 0).n == 0
    with pytest.raises(ValueError):
        wilson(3, 2)


def test_arguments_are_checked():
    assert parse_K(["50", "T", "t", "50"]) == [50, 500]
    with pytest.raises(BenchArgumentError, match="1..500"):
        parse_K(["0"])
    with pytest.raises(BenchArgumentError, match="number of steps"):
        parse_K(["fifty"])
    with pytest.raises(BenchArgumentError, match="did you mean 'alphabet_soup'"):
        resolve_suite(["alphabet_soupp"])
    assert len(resolve_suite(["vlcp57"])) == 57
    assert {t.family for t in resolve_suite(["ObjectPicks"])} == {"ObjectPicks"}
    with pytest.raises(BenchArgumentError, match="at least 1"):
        make_jobs(resolve_suite(["alphabet_soup"]), [Condition("expert", 50)], 0, 0)
    with pytest.raises(BenchArgumentError, match="--seed -1"):
        make_jobs(resolve_suite(["alphabet_soup"]), [Condition("expert", 50)], 1, -1)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--suite", "nosuchtask"], "is not a task"),
        (["--K", "0"], "must lie in 1..500"),
        (["--episodes", "0"], "at least 1"),
        (["--workers", "0"], "at least 1"),
        (["--skills", "forever"], "--skills"),
        (["--executor", "slurm"], "--executor"),
    ],
)
def test_bad_cli_arguments_fail_before_any_work(tmp_path, args, message):
    out = tmp_path / "run"
    proc = subprocess.run(
        [*BENCH, "run", "--model", "expert", "--out", str(out), *args], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert message in proc.stderr
    assert not (out / "results.jsonl").exists()


def test_report_of_an_empty_dir_says_what_to_do(tmp_path):
    proc = subprocess.run([*BENCH, "report", str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == 2 and "vlcp-bench run" in proc.stderr


def test_torn_last_line_is_ignored_and_cut_before_the_next_append(tmp_path):
    store = ResultsStore(tmp_path)
    store.append({"key": "a", "success": True})
    with open(store.path, "ab") as f:
        f.write(b'{"key": "b", "succ')  # a writer killed mid-line
    assert [r["key"] for r in store.rows()] == ["a"]
    store.append({"key": "c", "success": False})
    store.append({"key": "a", "success": False})  # a duplicate never replaces the first
    assert [r["key"] for r in store.rows()] == ["a", "c"]
    assert store.rows()[0]["success"] is True
    assert all(json.loads(line) for line in store.path.read_text().splitlines())


def _table(out: Path) -> list[tuple]:
    rows = ResultsStore(out).rows()
    return sorted((r["key"], r["success"], r["steps"]) for r in rows)


# (model, its options, episodes, rows written before the kill): the scripted coder's episodes
# are slow (replans, a sandbox), so two (killed after the first) show the same resume as the expert's six
@pytest.mark.parametrize(
    "model, extra, episodes, kill_after",
    [
        ("expert", [], 6, 2),
        ("vlcp/scripted", ["--K", "50", "--error-rate", "0.5"], 2, 1),  # the paper protocol (the default)
        ("vlcp/scripted", ["--K", "50", "--error-rate", "0.5", "--protocol", "full"], 2, 1),
    ],
)
def test_sigkill_and_rerun_gives_the_same_table_as_one_run(tmp_path, model, extra, episodes, kill_after):
    args = ["run", "--suite", "alphabet_soup", "--model", model, "--episodes", str(episodes), *extra]
    clean, killed = tmp_path / "clean", tmp_path / "killed"
    subprocess.run([*BENCH, *args, "--out", str(clean)], check=True, capture_output=True)

    proc = subprocess.Popen([*BENCH, *args, "--out", str(killed)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    results = killed / "results.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline and (not results.exists() or results.read_text().count("\n") < kill_after):
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = results.read_text().count("\n")
    assert kill_after <= partial < episodes, "the kill should land mid-sweep"

    subprocess.run([*BENCH, *args, "--out", str(killed)], check=True, capture_output=True)
    assert _table(killed) == _table(clean)
    assert results.read_text().count("\n") == episodes  # nothing duplicated, nothing lost
    summary = json.loads((killed / "summary.json").read_text())
    assert summary["conditions"][0]["success"]["pooled"]["n"] == episodes


def test_local_workers_and_ray_give_the_same_rows(tmp_path):
    jobs = make_jobs(resolve_suite(["alphabet_soup"]), [Condition("expert", 50)], 3, 10)
    local = run_sweep(jobs, tmp_path / "local", workers=2)
    import ray  # the test extra installs it

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        distributed = run_sweep(jobs, tmp_path / "ray", workers=2, executor="ray")
    finally:
        ray.shutdown()
    assert _table(tmp_path / "local") == _table(tmp_path / "ray")
    assert len(local.rows()) == len(distributed.rows()) == 3


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.targets: list[str] = []

    def handle_starttag(self, tag, attrs):
        for name, value in attrs:
            if name in ("href", "src") and value and not value.startswith(("http", "#", "data:")):
                self.targets.append(value)


def test_report_renders_in_headless_chromium_and_links_resolve(tmp_path):
    browser = chromium()
    out = tmp_path / "run"
    subprocess.run(
        [*BENCH, "run", "--suite", "alphabet_soup", "--model", "expert", "--episodes", "2", "--out", str(out)],
        check=True,
        capture_output=True,
    )
    report = out / "report.html"
    pages = [report, *sorted((out / "pages").glob("*.html"))]
    assert len(pages) == 3
    for page in pages:
        parser = _Links()
        parser.feed(page.read_text())
        for target in parser.targets:
            assert (page.parent / target).resolve().exists(), f"{page.name} links to missing {target}"
    flags = [*CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run([browser, *flags, "--dump-dom", report.as_uri()], capture_output=True, text=True, timeout=120)
    assert "Success by family" in dom.stdout
    assert len(re.findall(r"<img", dom.stdout)) >= 3
    shot = tmp_path / "report.png"
    subprocess.run(
        [browser, *flags, f"--screenshot={shot}", "--window-size=1200,900", report.as_uri()],
        capture_output=True,
        timeout=120,
    )
    assert shot.stat().st_size > 10_000


@pytest.mark.parametrize(
    "factory, replans", [("hold_still_coder", 2), ("hold_still_writer", 2), ("open_gripper_policy", 0)]
)
def test_any_agent_plugs_in_through_a_factory(tmp_path, factory, replans):
    out = tmp_path / "run"
    proc = subprocess.run(
        [
            *BENCH,
            "run",
            "--suite",
            "alphabet_soup",
            "--model",
            f"py:tests.plugin_agents:{factory}",
            "--K",
            "250",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    (row,) = ResultsStore(out).rows()
    assert row["error"] is None and row["success"] is False and row["steps"] == 500
    assert row["replans"] == replans


def test_a_plugin_that_does_not_exist_is_an_argument_error(tmp_path):
    proc = subprocess.run(
        [*BENCH, "run", "--model", "py:tests.plugin_agents:nope", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "no callable 'nope'" in proc.stderr


def test_every_knob_is_part_of_the_condition_and_of_the_grouping():
    from vlcp_bench.analysis import summarize
    from vlcp_bench.jobs import condition_options

    tasks = resolve_suite(["alphabet_soup"])
    base = Condition("vlcp/scripted", 50)
    variants = [
        base,
        Condition("vlcp/scripted", 50, protocol="full"),
        Condition("vlcp/scripted", 50, skills="shared"),
        Condition("vlcp/scripted", 50, reframe=True),
        Condition("vlcp/scripted", 50, H=5),
        Condition("vlcp/scripted", 50, perception="noisy"),
        Condition("vlcp/scripted", 50, image_size="128x128"),
        Condition("vlcp/scripted", 50, options=condition_options({"error_rate": 0.3, "seed": 1})),
        Condition("vlcp/scripted", 50, options=condition_options({"error_rate": 0.3, "seed": 2})),
        Condition("vlcp/scripted", 50, options=condition_options({"temperature": 0.7})),
    ]
    jobs = make_jobs(tasks, variants, 1, 0)
    assert len({j.key for j in jobs}) == len(variants)  # a rerun with any one knob changed runs again
    assert (
        condition_options(
            {"error_rate": 0.3, "seed": 1, "api_key": "sk-x", "api_base": "http://x", "timeout": 5, "max_tokens": 100}
        )
        == '{"error_rate":0.3,"max_tokens":100,"seed":1}'
    )
    rows = [{**j.to_dict(), "key": j.key, "success": True} for j in jobs]
    conds = summarize(rows)["conditions"]
    assert len(conds) == len(variants)
    labels = [c["label"] for c in conds]
    assert len(set(labels)) == len(labels)  # each label shows what differs
    assert any("protocol=full" in lb for lb in labels) and any('"seed":2' in lb for lb in labels)


def test_two_conditions_that_differ_in_one_option_get_separate_rows(tmp_path):
    out = tmp_path / "run"
    args = [*BENCH, "run", "--suite", "alphabet_soup", "--model", "vlcp/scripted", "--K", "250", "--out", str(out)]
    subprocess.run([*args, "--protocol", "paper", "--protocol", "full"], check=True, capture_output=True)
    proc = subprocess.run([*args, "--llm-arg", "seed=1"], check=True, capture_output=True, text=True)
    assert "1 to run" in proc.stdout  # another error-model seed is another condition
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["conditions"]) == 1  # this run's conditions only
    rows = ResultsStore(out).rows()
    assert len(rows) == 3 and len({r["condition"] for r in rows}) == 3
    proc = subprocess.run([*BENCH, "report", str(out)], check=True, capture_output=True, text=True)
    assert "protocol=full" in proc.stdout and "protocol=paper" in proc.stdout


def test_a_wrong_key_fails_the_preflight_with_one_line_before_any_episode(tmp_path):
    from llm_fakes import Turn

    with FakeModelServer("openai", [Turn("OK")], api_key="sk-right") as server:
        proc = subprocess.run(
            [
                *BENCH,
                "run",
                "--suite",
                "alphabet_soup",
                "--model",
                "openai/fake",
                "--api-base",
                server.api_base,
                "--out",
                str(tmp_path),
            ],
            capture_output=True,
            text=True,
            env={**os.environ, "OPENAI_API_KEY": "sk-wrong"},
        )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert "preflight" in proc.stderr and "AuthenticationError" in proc.stderr
    assert len(server.requests) == 1 and not (tmp_path / "results.jsonl").exists()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--llm-arg", 'error_kinds=["wobble"]'], "unknown error kinds ['wobble']"),
        (["--llm-arg", "seed=-3"], "seed=-3"),
        (["--llm-arg", "error_rate=lots"], "error_rate"),
        (["--model", "vlcp/scripted-typo"], "vlcp/scripted"),
    ],
)
def test_bad_scripted_coder_options_exit_2_before_any_episode(tmp_path, args, message):
    proc = subprocess.run(
        [*BENCH, "run", "--suite", "alphabet_soup", "--model", "vlcp/scripted", *args, "--out", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "results.jsonl").exists()


def test_a_server_that_dies_mid_sweep_gives_errored_episodes_not_task_failures(tmp_path):
    from llm_fakes import HOLD, Turn, control_reply

    from vlcp_bench.analysis import summarize

    jobs = make_jobs(resolve_suite(["alphabet_soup"]), [Condition("openai/fake", 250)], 3, 0)
    with FakeModelServer("openai", [Turn(control_reply(HOLD))], die_after=2) as server:
        kwargs = {"api_base": server.api_base, "api_key": "sk-x", "retries": 0}
        store = run_sweep(jobs, tmp_path, workers=1, llm_kwargs=kwargs)
    rows = sorted(store.rows(), key=lambda r: r["seed"])
    assert rows[0]["error"] is None and rows[0]["model_failures"] == 0
    assert all(r["error"].startswith("ModelCallError: all 2 model calls failed") for r in rows[1:])
    failures = summarize(rows)["conditions"][0]["failures"]
    assert failures["errored"] == 2 and failures["failed_model_calls"] == 4

"""The sweep's store and its command line under bad input: corrupt lines, a second run on the same
``--out``, SIGKILL of a sweep with workers, bad seeds and the README's ``--suite`` form
(redaction: tests/test_units.py)."""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from support import alive, descendants

from vlcp_bench.results import OutDirBusyError, ResultsStore, claim_out_dir

BENCH = [sys.executable, "-m", "vlcp_bench.cli"]
REPO = Path(__file__).resolve().parents[1]


def test_lines_that_are_not_json_rows_are_skipped_with_one_warning(tmp_path, caplog):
    store = ResultsStore(tmp_path)
    store.append({"key": "a", "success": True})
    with open(store.path, "ab") as f:
        f.write(b'{"key": "nul\x00"}\n')  # a NUL byte
        f.write(b'{"key": "\xff\xfe latin"}\n')  # not UTF-8
        f.write(b"not json at all\n")
        f.write(b"[1, 2, 3]\n")
        f.write(b'{"key": ["unhashable"]}\n')
        f.write(b'{"no_key": 1}\n')
        f.write(b"\n")
    store.append({"key": "b", "success": False})
    with open(store.path, "ab") as f:
        f.write(b'{"key": "torn')  # the tail of a killed writer
    with caplog.at_level(logging.WARNING, logger="vlcp_bench.results"):
        assert [r["key"] for r in store.rows()] == ["a", "b"]
        assert store.done_keys() == {"a", "b"}
    warnings = [r.getMessage() for r in caplog.records if "not JSON result rows" in r.getMessage()]
    assert len(warnings) == 1 and "skipped 6 line(s)" in warnings[0] and "line 2" in warnings[0]
    store.append({"key": "c"})  # the torn tail is cut, the skipped lines stay
    assert [r["key"] for r in ResultsStore(tmp_path).rows()] == ["a", "b", "c"]


def test_run_and_report_survive_a_corrupt_results_file(tmp_path):
    out = tmp_path / "out"
    args = ["run", "--suite", "alphabet_soup", "--model", "expert", "--episodes", "2", "--out", str(out)]
    subprocess.run([*BENCH, *args], check=True, capture_output=True, cwd=REPO, timeout=300)
    results = out / "results.jsonl"
    lines = results.read_bytes().splitlines(keepends=True)
    results.write_bytes(lines[0] + b"\x00\x00garbage\n" + b"\xc3\x28 bad utf-8\n" + b"".join(lines[1:]))
    report = subprocess.run([*BENCH, "report", str(out)], capture_output=True, text=True, cwd=REPO, timeout=300)
    assert report.returncode == 0, report.stderr[-2000:]
    assert "skipped 2 line(s)" in report.stderr
    rerun = subprocess.run([*BENCH, *args], capture_output=True, text=True, cwd=REPO, timeout=300)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    assert "2 already done, 0 to run" in rerun.stdout


def test_a_second_run_on_the_same_out_exits_2_while_the_first_holds_it(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    held = claim_out_dir(out)
    try:
        try:
            claim_out_dir(out)
            raise AssertionError("the second claim should fail")
        except OutDirBusyError as e:
            assert "another vlcp-bench run" in str(e)
        proc = subprocess.run(
            [*BENCH, "run", "--suite", "alphabet_soup", "--model", "expert", "--out", str(out)],
            capture_output=True,
            text=True,
            cwd=REPO,
            timeout=120,
        )
        assert proc.returncode == 2 and "another vlcp-bench run is using this directory" in proc.stderr
        assert not (out / "results.jsonl").exists()
    finally:
        held.release()
    claim_out_dir(out).release()  # free again once the holder lets go


def test_bad_seed_and_the_readme_suite_form_are_handled_up_front(tmp_path):
    proc = subprocess.run(
        [*BENCH, "run", "--model", "expert", "--seed", "-1", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=120,
    )
    assert proc.returncode == 2 and "--seed -1" in proc.stderr and not (tmp_path / "results.jsonl").exists()
    # the README's form: several tasks after one --suite (stopped by a later check, before any work)
    proc = subprocess.run(
        [
            *BENCH,
            "run",
            "--suite",
            "alphabet_soup",
            "ketchup",
            "--model",
            "expert",
            "--workers",
            "0",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=120,
    )
    assert proc.returncode == 2 and "--workers 0" in proc.stderr and "unexpected extra argument" not in proc.stderr
    proc = subprocess.run(
        [*BENCH, "run", "--suite", "alphabet_soup", "ketchupp", "--model", "expert", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=120,
    )
    assert proc.returncode == 2 and "ketchupp" in proc.stderr


def _comm(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return ""


def test_sigkill_of_a_sweep_leaves_no_worker_and_no_sandbox(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [
            *BENCH,
            "run",
            "--suite",
            "alphabet_soup",
            "--model",
            "vlcp/scripted",
            "--K",
            "50",
            "--episodes",
            "8",
            "--workers",
            "2",
            "--out",
            str(out),
        ],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline, tree = time.time() + 240, []
    while time.time() < deadline:  # until both pool workers run a sandbox
        tree = descendants(proc.pid)
        if sum(_comm(p) == "bwrap" for p in tree) >= 2:
            break
        assert proc.poll() is None, "the sweep ended before the kill"
        time.sleep(0.05)
    assert sum(_comm(p) == "bwrap" for p in tree) >= 2, [(p, _comm(p)) for p in tree]
    tree = descendants(proc.pid)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 20
    while time.time() < deadline and any(alive(p) for p in tree):
        time.sleep(0.1)
    assert not [(p, _comm(p)) for p in tree if alive(p)]
    claim_out_dir(out).release()  # and the --out lock went with the killed run

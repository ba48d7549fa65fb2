"""The on-disk skill library: names, staged and checked writes, lock timeouts, concurrency."""

import multiprocessing as mp
import os
import time

import pytest

from skills_lib.library import (
    MAX_LISTED,
    SkillLibrary,
    SkillNameError,
    validate_skill_name,
)


def test_names_must_be_snake_case_and_not_seed_skills():
    assert validate_skill_name("grasp_helpers2") == "grasp_helpers2"
    for bad in ("Grasp", "grasp-it", "_private", "two__underscores", "1st", "", "a.b"):
        with pytest.raises(SkillNameError, match="not snake_case"):
            validate_skill_name(bad)
    with pytest.raises(SkillNameError, match="clashes with the seed skill skills.motion"):
        validate_skill_name("motion")


def test_write_read_list_newest_first_and_reset(tmp_path):
    lib = SkillLibrary(tmp_path)
    for i in range(MAX_LISTED + 3):
        lib.write(f"skill_{i:02d}", f"X = {i}\n")
        os.utime(lib.path_of(f"skill_{i:02d}"), ns=(i * 10**9, i * 10**9))
    listing = lib.listing()
    assert len(listing) == MAX_LISTED
    assert listing[0] == ("skill_14", "X = 14\n") and listing[-1][0] == "skill_03"
    assert lib.read("skill_00") == "X = 0\n"
    assert not list(tmp_path.glob("*.tmp"))
    lib.reset()
    assert lib.names() == [] and lib.listing() == []
    with pytest.raises(FileNotFoundError, match="no learned skill 'skill_00'"):
        lib.read("skill_00")


def test_failed_import_check_reverts_to_the_previous_version(tmp_path):
    lib = SkillLibrary(tmp_path)
    assert lib.write("helper", "A = 1\n").ok
    result = lib.write("helper", "A = (\n", check=lambda name, staging: "SyntaxError: '(' was never closed")
    assert not result.ok and "rejected and reverted" in result.error and "never closed" in result.error
    assert lib.read("helper") == "A = 1\n"
    new = lib.write("fresh", "B = 2\n", check=lambda name, staging: "ImportError: boom")
    assert not new.ok and "fresh" not in lib.names()
    assert not any((tmp_path / ".staging").iterdir())  # staging dirs are removed either way


def test_a_skill_is_checked_in_staging_before_anyone_sees_it(tmp_path):
    lib = SkillLibrary(tmp_path)
    seen = {}

    def check(name, staging):
        seen["names"] = lib.names()
        seen["listing"] = lib.listing()
        seen["staged"] = (staging / f"{name}.py").read_text()
        seen["inside"] = staging.parent.parent == lib.root
        return None

    assert lib.write("hover", "Z = 0.1\n", check=check).ok
    assert seen == {"names": [], "listing": [], "staged": "Z = 0.1\n", "inside": True}
    assert lib.names() == ["hover"] and lib.read("hover") == "Z = 0.1\n"


def test_bad_names_sources_checks_and_a_busy_lock_are_errors_not_exceptions(tmp_path):
    lib = SkillLibrary(tmp_path, lock_timeout=0.2)
    long = lib.write("a" * 300, "X = 1\n")
    assert not long.ok and "300 characters" in long.error and len(long.error) < 200
    with pytest.raises(SkillNameError, match="at most 64"):
        validate_skill_name("b" * 65)
    assert not lib.write("surrogate", "X = '\ud800'\n").ok
    raising = lib.write("raiser", "X = 1\n", check=lambda name, staging: 1 / 0)
    assert not raising.ok and "ZeroDivisionError" in raising.error
    huge = lib.write("noisy", "X = 1\n", check=lambda name, staging: "E" * 1_000_000)
    assert not huge.ok and len(huge.error) <= 4096
    from filelock import FileLock

    with FileLock(str(tmp_path / ".skills.lock")):  # another holder (a second fd: flock conflicts)
        busy = lib.write("later", "X = 1\n")
        assert not busy.ok and "busy" in busy.error
        lib.reset()  # waits, then empties the library anyway (with a warning)
    assert lib.names() == []


def _exactly(want: str):
    """An import check that passes only if the staged file is exactly ``want`` (what this process wrote)."""

    def check(name, staging):
        staged = (staging / f"{name}.py").read_text()
        return None if staged == want else f"torn or foreign content: {staged[:60]!r}"

    return check


def _writer(root: str, worker: int, rounds: int, queue) -> None:
    """Write the shared skill and an own skill; every third shared write fails its check."""
    lib = SkillLibrary(root)
    outcomes = []  # (skill, round, planted failure, ok, error)

    for r in range(rounds):
        body = f"WORKER = {worker}\nROUND = {r}\nDATA = {list(range(200))!r}\n"
        failing = r % 3 == 2
        result = lib.write(
            "shared_skill", body, check=(lambda n, staging: "planted failure") if failing else _exactly(body)
        )
        outcomes.append(("shared_skill", r, failing, result.ok, result.error))
        own = lib.write(f"own_{worker}", body, check=_exactly(body))
        outcomes.append((f"own_{worker}", r, False, own.ok, own.error))
        time.sleep(0.001)
    queue.put(outcomes)


def test_concurrent_processes_never_corrupt_the_library(tmp_path):
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    procs = [ctx.Process(target=_writer, args=(str(tmp_path), w, 30, queue)) for w in range(4)]
    for p in procs:
        p.start()
    results = [queue.get(timeout=120) for _ in procs]
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    outcomes = [o for worker in results for o in worker]
    assert len(outcomes) == 4 * 30 * 2
    # every write that should be kept was kept (no write saw another's content mid-check) ...
    assert [o for o in outcomes if not o[2] and not o[3]] == []
    # ... and every planted failure was reported as one, with the check's text
    planted = [o for o in outcomes if o[2]]
    assert len(planted) == 4 * 10 and all(not ok and "planted failure" in error for *_, ok, error in planted)
    lib = SkillLibrary(tmp_path)
    assert sorted(lib.names()) == ["own_0", "own_1", "own_2", "own_3", "shared_skill"]
    for w in range(4):  # each worker's own skill is its last write, whole
        assert lib.read(f"own_{w}") == f"WORKER = {w}\nROUND = 29\nDATA = {list(range(200))!r}\n"
    final = {}
    exec(lib.read("shared_skill"), final)  # noqa: S102 - a data module we wrote
    assert final["ROUND"] % 3 != 2 and final["DATA"] == list(range(200))  # a kept version, whole
    assert not list(tmp_path.glob("*.tmp"))

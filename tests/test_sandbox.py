"""The sandbox worker: isolation, time limits, restarts, action checks, module state, speed."""

import time

import gymnasium as gym
import numpy as np
import pytest

from agents.sandbox import (
    SPIN_S,
    ControlError,
    ControlTimeout,
    Sandbox,
    check_action,
)
from benchmarks.sandbox_overhead import in_process, timed
from skills_lib.library import SkillLibrary


@pytest.fixture(scope="module")
def obs():
    env = gym.make("VLCP/ObjectPicks-v0", task="alphabet_soup")
    o, _ = env.reset(seed=0)
    env.close()
    return o


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory):
    lib = tmp_path_factory.mktemp("lib")
    (lib / "offsets.py").write_text("def up(p, dz):\n    return [p[0], p[1], p[2] + dz]\n")
    with Sandbox(lib, call_time_limit=0.2, load_time_limit=2.0) as sb:
        yield sb


def test_module_state_persists_across_calls(sandbox, obs):
    assert sandbox.load("N = [0]\ndef control(obs, J):\n    N[0] += 1\n    return [N[0]] * 7 + [obs['step']]\n") is None
    outs = [sandbox.call(obs, obs["ee_jacobian"], step=10 + i) for i in range(3)]
    assert [o[0] for o in outs] == [1, 2, 3]
    assert [o[7] for o in outs] == [10, 11, 12]


def test_obs_and_J_are_copies_of_the_right_values(sandbox, obs):
    src = (
        "import numpy as np\ndef control(obs, J):\n    J[:] = 0\n"
        "    return np.append(obs['objects']['basket_1'][:3], [J.sum(), 0, 0, 0, 1])\n"
    )
    assert sandbox.load(src) is None
    out = sandbox.call(obs, obs["ee_jacobian"])
    np.testing.assert_allclose(out[:3], obs["objects"]["basket_1"][:3])
    assert obs["ee_jacobian"].any()  # the worker zeroed its own copy only


def test_dict_action_keeps_missing_joints(sandbox, obs):
    assert sandbox.load("def control(obs, J):\n    return {'joint2': 0.5, 'panda/joint7': -1.0}\n") is None
    out = sandbox.call(obs, obs["ee_jacobian"])
    expected = np.append(obs["arm_ctrl"], 1.0)
    expected[1], expected[6] = 0.5, -1.0
    np.testing.assert_allclose(out, expected)


def test_learned_skills_import_beside_seed_skills(sandbox, obs):
    src = (
        "from skills.offsets import up\nfrom skills.motion import hold\ndef control(obs, J):\n"
        "    return hold(up(obs['ee_pos'], 1.0)[:3] + [0, 0, 0, 0], 0.5)\n"
    )
    assert sandbox.load(src) is None
    assert sandbox.call(obs, obs["ee_jacobian"])[2] == pytest.approx(obs["ee_pos"][2] + 1.0)
    assert "No module named 'skills.nope'" in sandbox.check_import("nope")


def test_endless_loop_costs_one_time_limit_and_restarts(sandbox, obs):
    assert sandbox.load("def control(obs, J):\n    while True:\n        pass\n") is None
    restarts = sandbox.restarts
    t0 = time.perf_counter()
    with pytest.raises(ControlTimeout, match="longer than 0.2 s"):
        sandbox.call(obs, obs["ee_jacobian"])
    assert time.perf_counter() - t0 < 2.0
    assert sandbox.restarts == restarts + 1 and not sandbox.has_control
    assert sandbox.load("def control(obs, J):\n    return [0] * 8\n") is None  # the new worker works
    assert sandbox.call(obs, obs["ee_jacobian"]).shape == (8,)


def test_endless_loop_at_load_and_a_dying_worker(sandbox):
    assert "longer than 2 s" in sandbox.load("while True:\n    pass\n")
    assert "died" in sandbox.load("import os\nos._exit(3)\n")
    assert sandbox.load("def control(obs, J):\n    return [0] * 8\n") is None


def test_exceptions_and_bad_shapes_raise_with_the_traceback(sandbox, obs):
    assert sandbox.load("def control(obs, J):\n    return obs['nope']\n") is None
    with pytest.raises(ControlError, match="KeyError: 'nope'"):
        sandbox.call(obs, obs["ee_jacobian"])
    assert sandbox.load("def control(obs, J):\n    return [1, 2]\n") is None
    with pytest.raises(ControlError, match="returned 2 numbers"):
        sandbox.call(obs, obs["ee_jacobian"])
    assert "defines no callable control" in sandbox.load("x = 1\n")
    assert "NameError" in sandbox.load("undefined_name\n")


def test_check_action_flags_nan_inf_and_out_of_range():
    low, high = np.full(8, -1.0), np.full(8, 1.0)
    assert check_action(np.zeros(8), low, high) is None
    assert check_action(np.full(8, 1.04), low, high) is None  # within tolerance: clipped later
    assert "non-finite values at indices [2]" in check_action(np.array([0, 0, np.nan, 0, 0, 0, 0, 0.0]), low, high)
    assert "non-finite" in check_action(np.array([0, 0, 0, 0, 0, np.inf, 0, 0.0]), low, high)
    assert "joint4=3.000" in check_action(np.array([0, 0, 0, 3.0, 0, 0, 0, 0]), low, high)
    assert "gripper=-2.000" in check_action(np.array([0, 0, 0, 0, 0, 0, 0, -2.0]), low, high)


def test_overhead_per_step_is_small(sandbox, obs):
    source = "from skills.motion import hold\ndef control(obs, J):\n    return hold(obs['arm_ctrl'])\n"
    assert sandbox.load(source) is None
    control = in_process(source)
    boxed = timed(lambda i: sandbox.call(obs, obs["ee_jacobian"], i, i), 500)
    local = timed(lambda i: control({**obs, "step": i, "block_step": i}, obs["ee_jacobian"]), 500)
    assert np.array_equal(sandbox.call(obs, obs["ee_jacobian"]), control(obs, obs["ee_jacobian"]))
    overhead = np.median(boxed[50:]) - np.median(local[50:])
    assert overhead < 1.0, f"{overhead:.3f} ms per call"  # the benchmark (benchmarks/sandbox_overhead.py) checks 0.2 ms


def test_the_spin_is_a_parameter_and_by_default_only_for_a_lone_sandbox(obs):
    with pytest.raises(ValueError, match="spin_s"):
        Sandbox(spin_s=-1.0)
    source = "def control(obs, J):\n    return [0.0] * 8\n"
    before = Sandbox._running  # the module's sandbox fixture may be running
    with Sandbox() as one:
        assert one.effective_spin_s == (SPIN_S if before == 0 else 0.0)
        with Sandbox(spin_s=0.001) as two, Sandbox(spin_s=0.0) as three:
            assert Sandbox._running == before + 3
            assert (one.effective_spin_s, two.effective_spin_s, three.effective_spin_s) == (0.0, 0.001, 0.0)
            for box in (one, two, three):
                assert box.load(source) is None
                assert box.call(obs, obs["ee_jacobian"]).tolist() == [0.0] * 8
        two.restart()  # a restarted worker is counted once
        assert Sandbox._running == before + 2
        two.close()
    assert Sandbox._running == before


def test_the_library_path_is_the_worker_skills_path(tmp_path, obs):
    lib = SkillLibrary(tmp_path)
    with Sandbox(lib.root) as sb:
        assert lib.write("twice", "def twice(x):\n    return 2 * x\n", check=sb.check_import).ok
        assert sb.load("from skills.twice import twice\ndef control(obs, J):\n    return [twice(1.0)] * 8\n") is None
        assert sb.call(obs, obs["ee_jacobian"])[0] == 2.0
        # a rewritten skill is re-read at the next load (no stale import cache, no bytecode)
        assert lib.write("twice", "def twice(x):\n    return 3 * x\n", check=sb.check_import).ok
        assert sb.load("from skills.twice import twice\ndef control(obs, J):\n    return [twice(1.0)] * 8\n") is None
        assert sb.call(obs, obs["ee_jacobian"])[0] == 3.0
    assert not (tmp_path / "__pycache__").exists()


def test_nested_and_empty_dicts_of_the_observation_arrive(sandbox, obs):
    extra = {**obs, "fixtures": {}, "fixture_sites": {"cabinet_1_top_handle": np.array([0.1, 0.2, 0.3])}}
    src = (
        "def control(obs, J):\n    assert obs['fixtures'] == {}\n"
        "    return list(obs['fixture_sites']['cabinet_1_top_handle']) + [0] * 5\n"
    )
    assert sandbox.load(src) is None
    np.testing.assert_allclose(sandbox.call(extra, obs["ee_jacobian"])[:3], [0.1, 0.2, 0.3])


def test_error_text_is_cut_to_its_tail_and_secrets_are_removed(sandbox, obs, monkeypatch):
    from agents.sandbox import MAX_ERROR_CHARS, clip_error

    text = "head\n" + "x" * 10_000 + "\nValueError: the end"
    cut = clip_error(text)
    assert len(cut) == MAX_ERROR_CHARS and cut.endswith("ValueError: the end") and "characters cut" in cut
    assert sandbox.load("def control(obs, J):\n    raise ValueError('y' * 1_000_000)\n") is None
    with pytest.raises(ControlError) as err:
        sandbox.call(obs, obs["ee_jacobian"])
    assert len(str(err.value)) < MAX_ERROR_CHARS + 100
    monkeypatch.setenv("VLCP_TEST_API_KEY", "sk-parent-only-value")  # a value the parent knows, echoed back
    error = sandbox.load("raise RuntimeError('leak sk-parent-only-value')\n")
    assert "sk-parent-only-value" not in error and "***redacted***" in error


def test_skills_are_checked_in_their_staging_dir_only(tmp_path):
    lib = SkillLibrary(tmp_path / "lib")
    staging = lib.root / ".staging" / "probe.x"
    staging.mkdir(parents=True)
    (staging / "probe.py").write_text("VALUE = 41\n")
    with Sandbox(lib.root, load_time_limit=2.0) as sb:
        assert sb.check_import("probe", staging) is None
        assert "No module named 'skills.probe'" in sb.check_import("probe")  # not visible outside staging
        assert "not inside the library" in sb.check_import("probe", tmp_path)
        assert "is not a module name" in sb.check_import("../../etc", staging)
        assert sb.isolation in ("bwrap", "rlimits")


def test_bwrap_without_a_user_namespace_still_confines_the_worker(obs, monkeypatch):
    """As root where the kernel refuses user namespaces, bwrap runs privileged with every capability dropped."""
    import os
    import shutil

    from agents import sandbox as sandbox_module
    from agents.sandbox_confine import _probe_bwrap

    if os.geteuid() != 0 or shutil.which("bwrap") is None:
        assert sandbox_module.isolation_mode() in ("bwrap", "rlimits")  # nothing to compare against
        return
    assert _probe_bwrap(shutil.which("bwrap"), userns=False) == ""
    monkeypatch.setitem(sandbox_module._ISOLATION, "mode", "bwrap")
    monkeypatch.setitem(sandbox_module._ISOLATION, "userns", "")
    with Sandbox(load_time_limit=5.0) as sb:
        caps = sb.load("raise RuntimeError([l for l in open('/proc/self/status') if l.startswith(('CapEff', 'Uid'))])")
        assert "CapEff:\\t0000000000000000" in caps and "Uid:\\t0\\t" in caps
        assert "Read-only file system" in sb.load("open('/usr/x', 'w')")
        assert "PermissionError" in sb.load("import os\nos.kill(os.getppid(), 9)")
        assert "No such file" in sb.load("open('/etc/hostname')")

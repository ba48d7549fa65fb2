"""How a sandbox worker is confined: its environment, its seccomp filter, bubblewrap's command line,
and which isolation this machine allows (probed once per process). See :mod:`agents.sandbox`."""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from skills_lib import SEED_SKILLS_DIR
from vlcp_gym.errors import VLCPError

WORKER_SCRIPT = Path(__file__).with_name("sandbox_worker.py")
START_TIME_LIMIT_S = 30.0
TMP_SIZE_BYTES = 64 << 20
"""Size of the worker's private ``/tmp`` (a tmpfs) under bubblewrap."""
ISOLATION_ENV = "VLCP_SANDBOX"
BWRAP_ENV = "VLCP_BWRAP"
"""Path of the bwrap binary (default: ``bwrap`` on ``PATH``)."""
BOX_SEED, BOX_LIBRARY, BOX_WORKER = "/vlcp/seed", "/vlcp/library", "/vlcp/sandbox_worker.py"
"""Where the seed skills, the library and the worker script are seen inside bubblewrap."""
log = logging.getLogger("agents.sandbox")


class SandboxError(VLCPError, RuntimeError):
    """The sandbox could not do what was asked (the message says why)."""


def worker_env() -> dict[str, str]:
    """The worker's whole environment: nothing of the caller's (no keys, no proxies, no paths)."""
    return {
        "PATH": "/usr/bin:/bin",
        "HOME": "/tmp",
        "TMPDIR": "/tmp",
        "LANG": "C.UTF-8",
        "OMP_NUM_THREADS": "1",
        "OPENBLAS_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
    }


_SECCOMP_CACHE: list[str] = []


def seccomp_filter() -> str:
    """The worker's seccomp program (hex of the BPF instructions), built with libseccomp; '' without it.

    Refused (``EPERM``): ``fork``, ``vfork``, ``clone`` without ``CLONE_THREAD`` (threads
    stay possible), ``execve``/``execveat``, every syscall that signals another process,
    ``ptrace`` and ``process_vm_readv``/``writev``; ``clone3`` answers ``ENOSYS`` so that
    the C library falls back to ``clone``. Other architectures' syscalls kill the worker.
    """
    if _SECCOMP_CACHE:
        return _SECCOMP_CACHE[0]
    hexed = ""
    name = ctypes.util.find_library("seccomp")
    try:
        lib = ctypes.CDLL(name or "libseccomp.so.2")
    except OSError:
        lib = None
    if lib is not None:
        hexed = _build_seccomp(lib)
    if not hexed:
        log.warning(
            "libseccomp (the Debian package libseccomp2) is missing or failed: sandbox workers can start "
            "processes and send signals (bubblewrap's namespaces, where active, still contain them)"
        )
    _SECCOMP_CACHE.append(hexed)
    return hexed


class _ArgCmp(ctypes.Structure):
    _fields_ = [
        ("arg", ctypes.c_uint),
        ("op", ctypes.c_int),
        ("datum_a", ctypes.c_uint64),
        ("datum_b", ctypes.c_uint64),
    ]


def _build_seccomp(lib: ctypes.CDLL) -> str:
    allow, eperm, enosys = 0x7FFF0000, 0x00050000 | 1, 0x00050000 | 38
    masked_eq, clone_thread = 7, 0x00010000
    lib.seccomp_init.restype = ctypes.c_void_p
    lib.seccomp_init.argtypes = [ctypes.c_uint32]
    lib.seccomp_syscall_resolve_name.argtypes = [ctypes.c_char_p]
    lib.seccomp_rule_add_array.argtypes = [
        ctypes.c_void_p,
        ctypes.c_uint32,
        ctypes.c_int,
        ctypes.c_uint,
        ctypes.POINTER(_ArgCmp),
    ]
    lib.seccomp_export_bpf.argtypes = [ctypes.c_void_p, ctypes.c_int]
    lib.seccomp_release.argtypes = [ctypes.c_void_p]
    ctx = lib.seccomp_init(allow)
    if not ctx:
        return ""
    try:
        refused = (
            "fork",
            "vfork",
            "execve",
            "execveat",
            "kill",
            "tkill",
            "tgkill",
            "rt_sigqueueinfo",
            "rt_tgsigqueueinfo",
            "pidfd_open",
            "pidfd_send_signal",
            "pidfd_getfd",
            "ptrace",
            "process_vm_readv",
            "process_vm_writev",
            "setsid",
            "setpgid",
        )
        for call in refused:
            nr = lib.seccomp_syscall_resolve_name(call.encode())
            if nr >= 0 and lib.seccomp_rule_add_array(ctx, eperm, nr, 0, None) != 0:
                return ""
        nr = lib.seccomp_syscall_resolve_name(b"clone3")
        if nr >= 0 and lib.seccomp_rule_add_array(ctx, enosys, nr, 0, None) != 0:
            return ""
        cmp = (_ArgCmp * 1)(_ArgCmp(0, masked_eq, clone_thread, 0))  # (flags & CLONE_THREAD) == 0
        nr = lib.seccomp_syscall_resolve_name(b"clone")
        if lib.seccomp_rule_add_array(ctx, eperm, nr, 1, cmp) != 0:
            return ""
        with tempfile.TemporaryFile() as f:
            if lib.seccomp_export_bpf(ctx, f.fileno()) != 0:
                return ""
            f.seek(0)
            return f.read().hex()
    finally:
        lib.seccomp_release(ctx)


def _python_roots() -> list[str]:
    """Directories the worker's interpreter needs (read-only): its prefixes and package dirs."""
    import numpy

    roots = {
        sys.prefix,
        sys.exec_prefix,
        sys.base_prefix,
        sys.base_exec_prefix,
        str(Path(numpy.__file__).resolve().parents[1]),
        str(Path(sys.executable).resolve().parent.parent),
    }
    out: list[str] = []
    for root in sorted(roots, key=len):
        root = os.path.realpath(root)
        if os.path.isdir(root) and root != "/" and not any(root == o or root.startswith(o + "/") for o in out):
            out.append(root)
    return out


def bwrap_path() -> str | None:
    return os.environ.get(BWRAP_ENV) or shutil.which("bwrap")


def bwrap_args(bwrap: str, seed_root: str, library_dir: str | None, userns: bool = True) -> list[str]:
    """bubblewrap's command line up to the worker's (which follows).

    ``userns``: a user namespace of its own (unprivileged bwrap needs one). Without it
    (only as root, where the kernel refuses user namespaces) the other namespaces, the
    dropped capabilities and the read-only binds still hold; the worker is uid 0 there.
    """
    args = [
        bwrap,
        "--unshare-all",
        "--hostname",
        "sandbox",
        "--die-with-parent",
        "--new-session",
        "--cap-drop",
        "ALL",
        "--clearenv",
    ]
    if userns:
        args[2:2] = ["--unshare-user", "--uid", "65534", "--gid", "65534"]
    for key, value in worker_env().items():
        args += ["--setenv", key, value]
    # the private /tmp first: an interpreter or venv that lives under /tmp is bound over it below
    args += ["--proc", "/proc", "--dev", "/dev", "--size", str(TMP_SIZE_BYTES), "--tmpfs", "/tmp"]
    args += ["--ro-bind", "/usr", "/usr"]
    for top in ("/bin", "/sbin", "/lib", "/lib32", "/lib64", "/libx32"):
        if os.path.islink(top):
            args += ["--symlink", os.readlink(top), top]
        elif os.path.isdir(top):
            args += ["--ro-bind", top, top]
    for root in _python_roots():
        if root != "/usr" and not root.startswith("/usr/"):
            args += ["--ro-bind", root, root]
    args += [
        "--ro-bind",
        str(Path(seed_root) / "skills"),
        f"{BOX_SEED}/skills",
        "--ro-bind",
        str(WORKER_SCRIPT),
        BOX_WORKER,
    ]
    if library_dir:
        args += ["--ro-bind-try", library_dir, BOX_LIBRARY]
    args += ["--chdir", "/tmp", "--remount-ro", "/"]
    return args


_ISOLATION: dict[str, str] = {}


def _probe_bwrap(bwrap: str, userns: bool) -> str:
    """'' when a worker-like interpreter starts under these bwrap arguments, else why not."""
    args = bwrap_args(bwrap, str(SEED_SKILLS_DIR.parent), None, userns)
    probe = [
        *args,
        sys.executable,
        "-I",
        "-B",
        "-c",
        "import numpy, sys; sys.path.insert(0, '/vlcp/seed'); import skills",
    ]
    try:
        done = subprocess.run(
            probe, env=worker_env(), stdin=subprocess.DEVNULL, capture_output=True, timeout=START_TIME_LIMIT_S
        )
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"bwrap could not run ({e})"
    if done.returncode == 0:
        return ""
    return f"bwrap failed ({done.stderr.decode(errors='replace').strip()[-300:] or done.returncode})"


def isolation_mode() -> str:
    """``"bwrap"`` or ``"rlimits"``: how this process's sandboxes are confined (probed once, then cached)."""
    if "mode" in _ISOLATION:
        return _ISOLATION["mode"]
    wanted = os.environ.get(ISOLATION_ENV, "auto").strip().lower() or "auto"
    if wanted not in ("auto", "bwrap", "rlimits"):
        raise SandboxError(f"{ISOLATION_ENV}={wanted!r}: use auto, bwrap or rlimits")
    reason = f"{ISOLATION_ENV}=rlimits"
    if wanted != "rlimits":
        bwrap = bwrap_path()
        if bwrap is None:
            reason = "bubblewrap (bwrap) is not installed (apt-get install bubblewrap; scripts/setup.sh does)"
        else:
            for userns in (True, False) if os.geteuid() == 0 else (True,):
                reason = _probe_bwrap(bwrap, userns)
                if not reason:
                    _ISOLATION["userns"] = "yes" if userns else ""
                    break
        if not reason:
            _ISOLATION["mode"] = "bwrap"
            return "bwrap"
        if wanted == "bwrap":
            raise SandboxError(f"{ISOLATION_ENV}=bwrap but {reason}")
    _ISOLATION["mode"] = "rlimits"
    log.warning(
        "the control-code sandbox is NOT isolated: %s. Generated code runs with resource limits, a "
        "seccomp filter and a scrubbed environment only; it can read and write this user's files and "
        "reach the network. See docs/agents.md, 'The sandbox'.",
        reason,
    )
    return "rlimits"

"""The sandbox worker: runs generated control code in its own, confined interpreter.

Started by :class:`agents.sandbox.Sandbox` (inside bubblewrap where the kernel allows it)
as ``python -I -B sandbox_worker.py FD SEED_DIR LIBRARY_DIR LIMITS_JSON``; it talks over
the socket ``FD`` and imports only numpy and what the generated code imports. Before it
reads any untrusted input it applies its resource limits (address space, file size,
open files, processes, no core dumps) and the seccomp filter the parent built (no new
processes, no exec, no signals to other processes, no ptrace).

Every message, both ways, is one frame: the header ``MAGIC, cmd, length, seq`` then
``length`` bytes. A reply carries the ``seq`` of its request. Commands:

* ``Y`` + pickled layout -> ``O``: the shapes of the flat observation that follows.
* ``L`` + source -> ``O`` | ``E`` + error: load a control program into a fresh module
  (the previous one stays active if loading fails).
* ``I`` + name NUL staging dir (relative to the library) -> ``O`` | ``E`` + error: import
  ``skills.<name>`` afresh, with the staging dir searched first.
* ``S`` + (step, block_step as int64) + the observation's arrays (each in its layout's dtype,
  padded to 8 bytes; ``J`` last) -> ``A`` + 8 float64 | ``E`` + error.
* ``T`` -> ``T`` + text: what the program printed since the last ``T`` (its last lines, bounded).
* ``P`` -> ``O``: a round trip (the parent checks that nothing else is in the channel).
* ``Q``: exit.
"""

import collections
import ctypes
import importlib
import io
import json
import os
import pickle
import resource
import signal
import socket
import struct
import sys
import traceback
import types

import numpy as np

JOINT_KEYS = tuple(f"joint{i}" for i in range(1, 8))
MAGIC = b"VS"
HEADER = struct.Struct("<2scIQ")
MAX_ERROR_BYTES = 64 * 1024
PR_SET_PDEATHSIG, PR_SET_NO_NEW_PRIVS, PR_SET_SECCOMP, SECCOMP_MODE_FILTER = 1, 38, 22, 2


def _error(exc: BaseException, limit: int = 10) -> bytes:
    try:
        lines = traceback.format_exception(type(exc), exc, exc.__traceback__)
        keep = [ln for ln in lines if "sandbox_worker.py" not in ln]
        text = "".join(keep[-limit:])
    except BaseException:  # noqa: BLE001 - a hostile exception may break formatting itself
        text = f"{type(exc).__name__} (its message could not be formatted)"
    data = text.encode("utf-8", "replace")
    if len(data) > MAX_ERROR_BYTES:
        data = b"[...]" + data[-MAX_ERROR_BYTES + 5 :]
    return data


class Channel:
    """Frames over the socket to the parent (trusted): blocking reads, one frame per reply."""

    def __init__(self, fd: int):
        self.sock = socket.socket(fileno=fd)
        self.seq = 0

    def _read(self, n: int) -> bytes:
        chunks, left = [], n
        while left:
            chunk = self.sock.recv(min(left, 1 << 20))
            if not chunk:
                raise EOFError
            chunks.append(chunk)
            left -= len(chunk)
        return b"".join(chunks)

    def recv(self) -> tuple[bytes, bytes]:
        magic, cmd, n, seq = HEADER.unpack(self._read(HEADER.size))
        if magic != MAGIC:
            raise EOFError  # the stream is out of step: let the parent restart us
        self.seq = seq
        return cmd, self._read(n) if n else b""

    def send(self, cmd: bytes, body: bytes = b"") -> None:
        self.sock.sendall(HEADER.pack(MAGIC, cmd, len(body), self.seq) + body)


J_KEY = "\0J"
PRINT_LINES, PRINT_BYTES = 20, 2048


class Printed(io.TextIOBase):
    """``sys.stdout`` of the worker: the last ``PRINT_LINES`` lines, at most ``PRINT_BYTES`` in all."""

    def __init__(self):
        self.lines: collections.deque[str] = collections.deque(maxlen=PRINT_LINES)
        self.partial = ""

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:
        text = str(text)
        *done, self.partial = (self.partial + text[-PRINT_BYTES:]).split("\n")
        self.lines.extend(line[:200] for line in done)
        self.partial = self.partial[-200:]
        return len(text)

    def take(self) -> bytes:
        lines = [*self.lines, *([self.partial] if self.partial else [])]
        self.lines.clear()
        self.partial = ""
        data = "\n".join(lines).encode("utf-8", "replace")
        return data[-PRINT_BYTES:]


class Worker:
    """State of one worker: the active control module and the observation layout."""

    def __init__(self, library_dir: str | None):
        # The seed package, found at run time: its parent directory is on the worker's sys.path.
        skills = importlib.import_module("skills")

        self.library_dir = library_dir
        if library_dir and library_dir not in skills.__path__:
            skills.__path__.append(library_dir)
        self.skills = skills
        self.seed_modules = {n for n in sys.modules if n == "skills" or n.startswith("skills.")}
        self.slices: list[tuple[tuple[str, ...], int, int, np.dtype, tuple[int, ...]]] = []
        self.size = 0
        self.dicts: list[tuple[str, ...]] = []
        self.control = None
        self.gripper = 1.0

    def _forget_learned(self) -> None:
        """Drop learned skills from the import cache so the files on disk are read again."""
        for name in [n for n in sys.modules if n.startswith("skills.") and n not in self.seed_modules]:
            del sys.modules[name]
        importlib.invalidate_caches()

    def load(self, source: str) -> bytes | None:
        self._forget_learned()
        module = types.ModuleType("control")
        try:
            exec(compile(source, "<control>", "exec"), module.__dict__)  # noqa: S102 - running it is the point
        except BaseException as e:  # noqa: BLE001 - any failure of generated code is reported
            return _error(e)
        control = module.__dict__.get("control")
        if not callable(control):
            return b"the control block ran but defines no callable control(obs, J)"
        self.control = control
        return None

    def check_import(self, name: str, staging: str) -> bytes | None:
        if not name.isidentifier():
            return b"not a module name"
        where = None
        if staging:
            where = os.path.normpath(os.path.join(self.library_dir or "/nonexistent", staging))
            if not self.library_dir or not where.startswith(self.library_dir + os.sep):
                return b"the staging directory is outside the library"
        self._forget_learned()
        if where:
            self.skills.__path__.insert(0, where)
        try:
            __import__(f"skills.{name}")
        except BaseException as e:  # noqa: BLE001
            return _error(e)
        finally:
            while where and where in self.skills.__path__:
                self.skills.__path__.remove(where)
            self._forget_learned()
        return None

    def set_layout(self, layout: dict[str, list]) -> None:
        self.slices, self.dicts = [], [tuple(p) for p in layout["dicts"]]
        at = 0
        for path, shape, dtype in layout["entries"]:
            dt = np.dtype(dtype)
            count = 1
            for d in shape:
                count *= d
            self.slices.append((tuple(path), at, count, dt, tuple(shape)))
            at += -(-count * dt.itemsize // 8) * 8
        self.size = at

    def _obs(self, buffer: bytearray) -> tuple[dict, np.ndarray | None]:
        obs: dict = {}
        for path in self.dicts:
            node = obs
            for key in path:
                node = node.setdefault(key, {})
        J = None
        for path, at, count, dt, shape in self.slices:
            value = np.frombuffer(buffer, dtype=dt, count=count, offset=at).reshape(shape)
            if path == (J_KEY,):
                J = value
                continue
            node = obs
            for key in path[:-1]:
                node = node[key]
            node[path[-1]] = value
        return obs, J

    def _action(self, out, obs: dict) -> np.ndarray:
        if isinstance(out, dict):
            action = np.append(np.array(obs["arm_ctrl"], dtype=float), self.gripper)
            for key, value in out.items():
                short = str(key).rsplit("/", 1)[-1]
                if short in JOINT_KEYS:
                    action[JOINT_KEYS.index(short)] = float(value)
                elif short == "gripper":
                    action[7] = float(value)
                else:
                    raise KeyError(f"control returned an unknown key {key!r}; keys: joint1..joint7, gripper")
            return action
        action = np.asarray(out, dtype=float).reshape(-1)
        if action.shape != (8,):
            raise ValueError(
                f"control returned {action.shape[0]} numbers; return 8 (7 joint targets, gripper) "
                "or a dict {'joint1': ..., 'gripper': ...}"
            )
        return action

    def step(self, payload: bytes) -> tuple[bytes, bytes]:
        if self.control is None:
            return b"E", b"no control program is loaded"
        if len(payload) != 16 + self.size:
            return b"E", b"the observation does not match its layout"
        header = np.frombuffer(payload, dtype=np.int64, count=2)
        obs, J = self._obs(bytearray(payload[16:]))  # one copy: the program may change its arrays
        obs["step"], obs["block_step"] = int(header[0]), int(header[1])
        try:
            action = np.ascontiguousarray(self._action(self.control(obs, J), obs), dtype=np.float64)
            data = action.tobytes()
        except BaseException as e:  # noqa: BLE001
            return b"E", _error(e)
        self.gripper = float(action[7])
        return b"A", data


def _confine(limits: dict) -> None:
    """Limits and filters that hold for the rest of this process's life (before any untrusted input)."""
    libc = ctypes.CDLL(None, use_errno=True)
    if limits.get("pdeathsig"):  # without bwrap: die with the parent, even on SIGKILL
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        if os.getppid() != limits["parent_pid"]:
            os._exit(1)
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a file past the size limit is an OSError, not death
    for name, value in limits.get("rlimits", {}).items():
        res = getattr(resource, name)
        resource.setrlimit(res, (value, value))
    bpf = bytes.fromhex(limits.get("seccomp", ""))
    if bpf:

        class SockFprog(ctypes.Structure):
            _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.c_char_p)]

        prog = SockFprog(len(bpf) // 8, bpf)
        if (
            libc.prctl(PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0) != 0
            or libc.prctl(PR_SET_SECCOMP, SECCOMP_MODE_FILTER, ctypes.byref(prog), 0, 0) != 0
        ):
            raise OSError(ctypes.get_errno(), "could not load the seccomp filter")


def main(argv: list[str]) -> None:
    fd, seed_dir, library_dir, limits = int(argv[1]), argv[2], argv[3] or None, json.loads(argv[4])
    sys.path.insert(0, seed_dir)
    channel = Channel(fd)
    worker = Worker(library_dir)
    _confine(limits)
    del argv[4:]  # the limits are applied; nothing in them is of use to generated code
    printed = Printed()
    sys.stdout = printed  # what the program prints is kept for the next replan
    channel.send(b"O")  # ready
    while True:
        try:
            cmd, payload = channel.recv()
        except (EOFError, OSError, struct.error):
            return
        if cmd == b"S":
            channel.send(*worker.step(payload))
        elif cmd in (b"L", b"I"):
            if cmd == b"L":
                error = worker.load(payload.decode("utf-8", "replace"))
            else:
                name, _, staging = payload.decode("utf-8", "replace").partition("\0")
                error = worker.check_import(name, staging)
            channel.send(b"O") if error is None else channel.send(b"E", error)
        elif cmd == b"Y":
            worker.set_layout(pickle.loads(payload))
            channel.send(b"O")
        elif cmd == b"P":
            channel.send(b"O")
        elif cmd == b"T":
            channel.send(b"T", printed.take())
        elif cmd == b"Q":
            return
        else:
            channel.send(b"E", b"unknown command " + cmd)


if __name__ == "__main__":
    main(sys.argv)

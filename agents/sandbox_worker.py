"""The sandbox worker: runs generated control code in its own interpreter.

Started by :class:`agents.sandbox.Sandbox` as ``python -I -B sandbox_worker.py FD
SKILLS_PARENT [LIBRARY_DIR]``; it talks over the socket ``FD`` and imports only numpy
and what the generated code imports. Messages are bytes; the first byte is the command:

* ``Y`` + pickled layout -> ``O``: the shapes of the flat observation that follows.
* ``L`` + source -> ``O`` | ``E`` + error: load a control program into a fresh module
  (the previous one stays active if loading fails).
* ``I`` + name -> ``O`` | ``E`` + error: import ``skills.<name>`` afresh.
* ``S`` + (step, block_step as int64) + flat float64 obs -> ``A`` + 8 float64 | ``E`` + error.
"""

import pickle
import sys
import traceback
import types
from multiprocessing.connection import Connection

import numpy as np

JOINT_KEYS = tuple(f"joint{i}" for i in range(1, 8))


def _error(exc: BaseException, limit: int = 10) -> bytes:
    lines = traceback.format_exception(type(exc), exc, exc.__traceback__)
    keep = [ln for ln in lines if "sandbox_worker.py" not in ln]
    return b"E" + "".join(keep[-limit:]).encode()


class Worker:
    """State of one worker: the active control module and the observation layout."""

    def __init__(self, library_dir: str | None):
        import skills  # the seed package: skills_lib/ is on sys.path

        if library_dir and library_dir not in skills.__path__:
            skills.__path__.append(library_dir)
        self.seed_modules = {n for n in sys.modules if n == "skills" or n.startswith("skills.")}
        self.slices: list[tuple[str, str | None, int, int, tuple[int, ...]]] = []
        self.j_slice = (0, 21)
        self.dicts: list[str] = []
        self.control = None
        self.gripper = 1.0

    def _forget_learned(self) -> None:
        """Drop learned skills from the import cache so the files on disk are read again."""
        import importlib

        for name in [n for n in sys.modules if n.startswith("skills.") and n not in self.seed_modules]:
            del sys.modules[name]
        importlib.invalidate_caches()

    def load(self, source: str) -> bytes:
        self._forget_learned()
        module = types.ModuleType("control")
        try:
            exec(compile(source, "<control>", "exec"), module.__dict__)  # noqa: S102 - running it is the point
        except BaseException as e:  # noqa: BLE001 - any failure of generated code is reported
            return _error(e)
        control = module.__dict__.get("control")
        if not callable(control):
            return b"E" + b"the control block ran but defines no callable control(obs, J)"
        self.control = control
        return b"O"

    def check_import(self, name: str) -> bytes:
        self._forget_learned()
        try:
            __import__(f"skills.{name}")
        except BaseException as e:  # noqa: BLE001
            return _error(e)
        return b"O"

    def set_layout(self, layout: dict[str, list]) -> None:
        self.slices, self.dicts = [], list(layout["dicts"])
        at = 0
        for key, sub, shape in layout["entries"]:
            n = 1
            for d in shape:
                n *= d
            self.slices.append((key, sub, at, at + n, tuple(shape)))
            at += n
        self.j_slice = (at, at + 21)

    def _obs(self, flat: np.ndarray) -> tuple[dict, np.ndarray]:
        obs: dict = {key: {} for key in self.dicts}
        for key, sub, a, b, shape in self.slices:
            value = flat[a:b].reshape(shape)
            if sub is None:
                obs[key] = value
            else:
                obs[key][sub] = value
        a, b = self.j_slice
        return obs, flat[a:b].reshape(3, 7)

    def _action(self, out, obs: dict) -> np.ndarray:
        if isinstance(out, dict):
            action = np.append(np.array(obs["arm_ctrl"], dtype=float), self.gripper)
            for key, value in out.items():
                short = key.rsplit("/", 1)[-1]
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

    def step(self, payload: bytes) -> bytes:
        if self.control is None:
            return b"E" + b"no control program is loaded"
        header = np.frombuffer(payload, dtype=np.int64, count=2)
        flat = np.frombuffer(payload, dtype=np.float64, offset=16).copy()
        obs, J = self._obs(flat)
        obs["step"], obs["block_step"] = int(header[0]), int(header[1])
        try:
            action = self._action(self.control(obs, J), obs)
        except BaseException as e:  # noqa: BLE001
            return _error(e)
        self.gripper = float(action[7])
        return b"A" + action.tobytes()


def main(argv: list[str]) -> None:
    fd, skills_parent = int(argv[1]), argv[2]
    library_dir = argv[3] if len(argv) > 3 else None
    sys.path.insert(0, skills_parent)
    conn = Connection(fd)
    worker = Worker(library_dir)
    conn.send_bytes(b"O")  # ready
    while True:
        try:
            msg = conn.recv_bytes()
        except EOFError:
            return
        cmd, payload = msg[:1], msg[1:]
        if cmd == b"S":
            conn.send_bytes(worker.step(payload))
        elif cmd == b"L":
            conn.send_bytes(worker.load(payload.decode()))
        elif cmd == b"I":
            conn.send_bytes(worker.check_import(payload.decode()))
        elif cmd == b"Y":
            worker.set_layout(pickle.loads(payload))
            conn.send_bytes(b"O")
        elif cmd == b"Q":
            return
        else:
            conn.send_bytes(b"E" + b"unknown command " + cmd)


if __name__ == "__main__":
    main(sys.argv)

"""The request: system Blocks A/B/C, the truncated history and the live user turn.

Static content comes first so that provider-side prompt caching hits: Block A (robot and
environment docs, seed-skill sources, three worked examples) never changes; Block B (the
learned skills) changes only when a skill is written; Block C pins the goal. With cache
markers on, breakpoints sit on Block A, on Block C and on the last assistant turn (three
of the four that Anthropic allows). History copies of a turn keep no images and no prose
that points at images.
"""

from __future__ import annotations

import base64
import io
import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from agents.protocols import FULL, Protocol
from skills_lib.library import MAX_LISTED, SkillLibrary
from vlcp_gym import HORIZON

if TYPE_CHECKING:
    from vlcp_gym import PartThreshold

PROMPTS_DIR = Path(__file__).with_name("prompts")
VIEWS = ("agentview", "sideview")
"""The two fixed cameras whose images the model sees."""
HISTORY_PAIRS = 20
CACHE = {"type": "ephemeral"}

OBS_DOCS: dict[str, tuple[str, str]] = {
    "arm_qpos": ("(7,)", "measured joint positions (rad)"),
    "arm_qvel": ("(7,)", "joint velocities (rad/s)"),
    "arm_ctrl": ("(7,)", "the joint position targets now in force (your last action, clipped)"),
    "gripper_ctrl": ("(1,)", "the gripper command now in force (your last one): 0 closed .. 1 open"),
    "gripper_opening": ("(1,)", "distance between the fingers (m), 0 closed .. 0.08 open"),
    "ee_pos": ("(3,)", "tool centre point between the fingertips (m, world)"),
    "ee_quat": (
        "(4,)",
        "hand orientation (w, x, y, z); its z axis points from the wrist to the fingertips, "
        "its y axis along the fingers' travel",
    ),
    "ee_jacobian": ("(3, 7)", "d ee_pos / d arm_qpos (m/rad), the same array as `J`"),
    "ee_jacobian_rot": ("(3, 7)", "angular velocity of the hand per joint velocity (1/s per rad/s)"),
    "objects": ("dict", "instance name -> (7,): position (m) and quaternion of the object's bounding-box centre"),
    "object_extents": ("dict", "instance name -> (3,): half size of the bounding box in the object's own frame (m)"),
    "fixtures": (
        "dict",
        "moving part of a fixture (`wooden_cabinet_1_top_drawer`, a door, a stove knob) -> (1,): "
        "0 closed/off, growing as it opens (drawers in m up to about 0.22, doors and knobs in rad); "
        "absent in scenes without articulated fixtures",
    ),
    "fixture_sites": (
        "dict",
        "site name -> (3,) world position: `<fixture>_<part>_handle` (where to grasp or "
        "push), `<fixture>_door_hinge`, `<fixture>_<region>` (centre of a region's floor, e.g. inside "
        "a drawer or on a plate); absent without fixtures",
    ),
    "regions": (
        "dict",
        "every region a goal names -> (10,): centre (3, m, world), half size (3, m, in the "
        "region's frame) and the frame's quaternion (4)",
    ),
    "robot_base": ("(3,)", "position of the robot's base (m, world); constant"),
    "fixture_extents": ("dict", "fixture instance -> (3,): half size of its bounding box in its own frame (m)"),
    "fixture_parts": (
        "dict",
        "moving part (a `fixtures` key) -> dict: `kind` (drawer, door or knob), `range` (2,), `open_at` and "
        "`closed_at` (1,): where Open/TurnOn and Close/TurnOff hold, `handle_reach` (1,): how far its "
        "`_handle` site stands out in front of the part (m)",
    ),
    "fixture_regions": ("dict", "region that rides on a moving part (a drawer's inside) -> that part's `fixtures` key"),
    "rgb": ("dict", "camera -> (h, w, 3) uint8: the camera image, row 0 at the top (a small copy of the view)"),
    "depth": ("dict", "camera -> (h, w) float32: distance along the viewing axis (m), pixel for pixel with `rgb`"),
    "camera_intrinsics": (
        "dict",
        "camera -> (4,): fx, fy, cx, cy in pixels of `depth` (pixel (u, v) is column u, "
        "row v, its centre at the integer index)",
    ),
    "camera_pos": ("dict", "camera -> (3,): the camera's position (m, world)"),
    "camera_rot": (
        "dict",
        "camera -> (3, 3): its axes in the world, OpenCV style (columns: image right, image down, viewing direction)",
    ),
    "masks": ("dict", "camera -> instance name -> (h, w) uint8: 1 where that object or fixture is seen"),
    "step": ("int", "episode step of this call (0 .. T-1)"),
    "block_step": ("int", "call index within this block (0 .. K-1)"),
}
"""What Block A says of each observation key that ``control`` may receive."""


def _fenced(header: str, source: str) -> str:
    return f"# {header}\n```python\n{source.rstrip()}\n```"


def seed_skills_text(protocol: Protocol = FULL) -> str:
    """The source of every seed module of ``protocol``, each as a fenced block."""
    return "\n\n".join(_fenced(f"skills/{name}.py", path.read_text()) for name, path in protocol.seed_files().items())


def example_files(protocol: Protocol = FULL) -> list[Path]:
    """The worked single-phase control examples of Block A (each a valid control block)."""
    return sorted(protocol.examples_dir.glob("*.py"))


def examples_text(protocol: Protocol = FULL) -> str:
    parts = []
    for i, path in enumerate(example_files(protocol), 1):
        source = path.read_text()
        title = source.split('"""')[1].strip() if source.startswith('"""') else path.stem
        parts.append(f"### Example {i}: {title}\n\n{_fenced('control', source)}")
    return "\n\n".join(parts)


def obs_table(protocol: Protocol, keys: tuple[str, ...]) -> str:
    """The Markdown table of the observation keys ``control`` receives under ``protocol``."""
    rows = ["| key | shape | meaning |", "|---|---|---|"]
    for key in keys:
        if key in protocol.hidden_obs_keys:
            continue
        shape, meaning = OBS_DOCS.get(key, ("", "see the env's documentation"))
        note = protocol.obs_notes.get(key)
        rows.append(f"| `{key}` | {shape} | {meaning}{f' ({note})' if note else ''} |")
    return "\n".join(rows)


@dataclass(frozen=True)
class RobotFacts:
    """Numbers of the robot and the scene that Block A states (read from the suite, so they cannot drift)."""

    joint_low: tuple[float, ...]
    joint_high: tuple[float, ...]
    home_qpos: tuple[float, ...]
    obs_keys: tuple[str, ...] = tuple(OBS_DOCS)
    cameras: str = ""
    """One line per fixed camera: where it stands, where it looks, which image directions are world axes."""
    thresholds: str = ""
    """One line per kind of fixture part: the positions at which its predicates hold."""
    rest_speed: float = 0.05
    on_xy: float = 0.03
    perception: str = "privileged"
    noise: str = ""
    """The noise model's magnitudes in words (``noisy`` perception)."""


_AXES = ("x", "y", "z")


def _axis_name(v: np.ndarray) -> str:
    i = int(np.argmax(np.abs(v)))
    return f"{'+' if v[i] > 0 else '-'}{_AXES[i]}"


def describe_camera(name: str, pos: np.ndarray, xmat: np.ndarray) -> str:
    """``agentview`` at (x, y, z) looking toward ...: image right is world +y, image up mostly +z."""
    rot = np.asarray(xmat, dtype=float).reshape(3, 3)
    right, up, forward = rot[:, 0], rot[:, 1], -rot[:, 2]  # MuJoCo cameras look along their -z
    ground = pos - forward * (pos[2] / forward[2]) if forward[2] < -1e-6 else None
    looks = f", looking at ({ground[0]:.2f}, {ground[1]:.2f}, 0) on the surface" if ground is not None else ""
    flat_up = up.copy()
    flat_up[2] = 0.0
    return (
        f"- `{name}`: stands at ({pos[0]:.2f}, {pos[1]:.2f}, {pos[2]:.2f}){looks}, viewing direction "
        f"({forward[0]:.2f}, {forward[1]:.2f}, {forward[2]:.2f}). In its image, right is world {_axis_name(right)}; "
        f"up is world +z tilted toward {_axis_name(flat_up)} (farther along {_axis_name(flat_up)} is higher in "
        "the image)."
    )


@cache
def block_a(call_time_limit_s: float, protocol: Protocol = FULL, robot: RobotFacts | None = None) -> str:
    """Robot and environment documentation, seed skills and examples of ``protocol`` (static)."""
    robot = robot or default_robot_facts()
    ranges = ", ".join(
        f"joint{i + 1} [{lo:.4f}, {hi:.4f}]"
        for i, (lo, hi) in enumerate(zip(robot.joint_low, robot.joint_high, strict=True))
    )
    home = "[" + ", ".join(f"{q:.3f}" for q in robot.home_qpos) + "]"
    if protocol.goal_predicates:
        goal_state = "the goal's status: `goal_satisfied` and the value of each goal predicate (`goal_predicates`)"
    else:
        goal_state = "a single success flag, `goal_satisfied`: true once the whole goal holds"
    objects = "the task-relevant objects: those the goal names" if protocol.relevant_objects_only else "every object"
    seed_intro = f"Protocol `{protocol.name}`: " + (
        "one motion helper, `move_to_target`, and the gripper constants. "
        "Everything else (grasps, phases, orientation, retries) is yours to write, as skills if you "
        "want to reuse it."
        if protocol.name == "paper"
        else "phase machines for picks, placements and handles, orientation control and grasp checks."
    )
    text = (PROMPTS_DIR / "block_a.md").read_text()
    values = {
        "{call_time_limit_ms}": f"{call_time_limit_s * 1e3:.0f}",
        "{horizon}": str(HORIZON),
        "{joint_ranges}": ranges,
        "{home_qpos}": home,
        "{obs_table}": obs_table(protocol, robot.obs_keys),
        "{state_objects}": objects,
        "{goal_state}": goal_state,
        "{seed_intro}": seed_intro,
        "{seed_skills}": seed_skills_text(protocol),
        "{examples}": examples_text(protocol),
    }
    values["{perception}"] = perception_text(robot)
    values.update(
        {
            "{cameras}": robot.cameras or "(see the images)",
            "{thresholds}": robot.thresholds,
            "{rest_speed}": f"{robot.rest_speed:g}",
            "{on_xy}": f"{robot.on_xy:g}",
        }
    )
    for placeholder, value in values.items():
        text = text.replace(placeholder, value)
    return text


@cache
def default_robot_facts() -> RobotFacts:
    """The Panda of ``vlcp_gym`` (what every family uses)."""
    from vlcp_gym import suite_facts

    facts = suite_facts()
    return RobotFacts(
        facts.joint_low,
        facts.joint_high,
        facts.home_qpos,
        thresholds=part_thresholds(facts.part_thresholds),
        rest_speed=facts.rest_speed,
        on_xy=facts.on_xy_tolerance,
    )


def robot_facts(env: Any) -> RobotFacts:
    """Block A's facts for ``env`` (a VLCP env, wrapped or not): its joint ranges, observation keys and cameras."""
    import dataclasses

    import mujoco

    base = env.unwrapped
    low, high = np.asarray(env.action_space.low, float), np.asarray(env.action_space.high, float)
    model = base.model
    cameras = []
    for view in VIEWS:
        cam = model.camera(view)
        xmat = np.zeros(9)
        mujoco.mju_quat2Mat(xmat, cam.quat)
        cameras.append(describe_camera(view, np.asarray(cam.pos, float), xmat))
    keys = tuple(k for k in OBS_DOCS if k in base.observation_space.spaces or k in ("step", "block_step"))
    extra = tuple(k for k in base.observation_space.spaces if k not in OBS_DOCS)
    perception = str(getattr(base, "perception", "privileged"))
    noise = ""
    if perception == "noisy":
        n = base.perception_noise
        noise = (
            f"position about {100 * float(np.hypot(*n.position_bias[:2])):.1f} cm, heading about "
            f"{np.degrees(n.yaw_bias):.0f} degrees, sizes about {100 * n.extent_bias:.0f}%"
        )
    return dataclasses.replace(
        default_robot_facts(),
        joint_low=tuple(low[:7]),
        joint_high=tuple(high[:7]),
        obs_keys=keys + extra,
        cameras="\n".join(cameras),
        perception=perception,
        noise=noise,
    )


def perception_text(robot: RobotFacts) -> str:
    """Block A's account of what the observation reveals (``Perception `<mode>```, then the details)."""
    mode = robot.perception
    head = f"Perception `{mode}`: "
    if mode == "privileged":
        return head + (
            "object poses, sizes, fixture positions and regions are the simulator's own, exact. The "
            "joints, the hand and the gripper are always exact."
        )
    if mode == "noisy":
        return head + (
            "object poses, sizes, fixture positions, fixture sites and regions come from a perception "
            f"stack and are wrong by a fixed error per object and episode ({robot.noise}), plus a small "
            "jitter each step. The joints, the hand, the gripper and the images are exact: when a grasp "
            "misses, the object is not quite where the numbers say; the images and the fingers tell."
        )
    masks = " and `masks` (per camera, a mask of each object and fixture by name)" if mode == "vision+masks" else ""
    return head + (
        "no object pose, size or fixture position is given, in `obs` or in this prompt. Each step "
        "`obs` holds, per fixed camera, a small `rgb` image, its `depth`, the camera's intrinsics and "
        f"pose{masks}; `skills.vision.pixel_to_world(u, v, depth[v, u], K, pos, rot)` turns a pixel "
        "into a world point. The prompt's images carry pixel ticks every 32 px (of 224), so you can name "
        "pixels; `regions` still gives the table's fixed regions. The joints, the hand and the gripper "
        "are exact."
    )


def part_thresholds(thresholds: Iterable[PartThreshold]) -> str:
    """Block A's table of fixture-part thresholds (``vlcp_gym.suite_facts().part_thresholds``)."""
    units = {"drawer": "m", "door": "rad", "knob": "rad"}
    lines = []
    for t in thresholds:
        u = units.get(t.kind, "")
        verbs = ("TurnOn", "TurnOff") if t.kind == "knob" else ("Open", "Close")
        lines.append(
            f"  - {t.kind} ({', '.join(t.categories)}): {verbs[0]} at >= {t.open_at:.3g} {u}, "
            f"{verbs[1]} at <= {t.closed_at:.3g} {u}"
        )
    return "\n".join(lines)


def block_b(library: SkillLibrary | None) -> str:
    """The learned skills, newest first, at most ``MAX_LISTED``, verbatim."""
    listing = library.listing(MAX_LISTED) if library is not None else []
    if library is None or not listing:
        return "## Learned skills\nThe skill library is empty: only the seed skills exist so far."
    total = len(library.names())
    head = f"## Learned skills ({len(listing)} of {total}, newest first), importable as `skills.<name>`"
    return "\n\n".join([head, *(_fenced(f"skills/{name}.py", src) for name, src in listing)])


def block_c(task_id: str, instruction: str) -> str:
    """The goal pin: in the system prompt so that it survives history truncation."""
    return f"## Your task\nTask id: {task_id}\nGoal: {instruction}"


PNG_COMPRESS_LEVEL = 3
"""zlib level of the prompt's PNGs: a third of the default's CPU for files about 10% larger
(image tokens follow the pixel size, not the bytes)."""


def png_bytes(image: np.ndarray) -> bytes:
    import imageio.v3 as iio

    buf = io.BytesIO()
    iio.imwrite(buf, np.asarray(image, dtype=np.uint8), extension=".png", compress_level=PNG_COMPRESS_LEVEL)
    return buf.getvalue()


PIXEL_TICKS = 32
"""Under vision perception the prompt's images carry a tick every this many pixels."""


def with_pixel_ticks(image: np.ndarray, every: int = PIXEL_TICKS) -> np.ndarray:
    """A copy of ``image`` with a faint grid every ``every`` px and the pixel numbers along the top and
    left edges, so that a model can name pixels (``u`` across, ``v`` down)."""
    from agents.video import draw_text

    out = np.asarray(image, dtype=np.float32).copy()
    h, w = out.shape[:2]
    for u in range(every, w, every):
        out[:, u] = 0.7 * out[:, u] + 0.3 * 255.0
    for v in range(every, h, every):
        out[v, :] = 0.7 * out[v, :] + 0.3 * 255.0
    white, black = np.array([255.0, 255.0, 255.0]), np.array([0.0, 0.0, 0.0])
    for u in range(every, w - 8, every):
        draw_text(out, str(u), u + 2, 1, white if out[1:14, u + 2 : u + 16].mean() < 128 else black)
    for v in range(every, h - 8, every):
        draw_text(out, str(v), 1, v + 1, white if out[v + 1 : v + 14, 1:15].mean() < 128 else black)
    return np.clip(out, 0, 255).astype(np.uint8)


def data_url(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode()


@dataclass
class Segment:
    """A piece of a user turn: text, image-pointing prose (``image_prose``) or an image."""

    kind: str  # "text" (kept in history) | "live" (this request only) | "image_prose" | "image"
    text: str = ""
    png: bytes = b""
    name: str = ""


@dataclass
class UserTurn:
    """A live user turn; :meth:`content` for the request, :meth:`history_content` for history.

    The request holds the history text first, as one block, then the text that only this
    request needs (the full numeric state), then the images with their captions. The
    history copy (the first block alone) is then a prefix of what was sent live, so a
    provider's prompt cache written at the end of that block is read back by the next
    request, and the history grows by little more than the reply per replan.
    """

    segments: list[Segment] = field(default_factory=list)

    def text(self, text: str) -> None:
        self.segments.append(Segment("text", text))

    def live_text(self, text: str) -> None:
        self.segments.append(Segment("live", text))

    def images(self, caption: str, pngs: dict[str, bytes], prefix: str) -> None:
        self.segments.append(Segment("image_prose", caption))
        for view, png in pngs.items():
            self.segments.append(Segment("image", png=png, name=f"{prefix}_{view}"))

    def history_text(self) -> str:
        return "\n\n".join(s.text for s in self.segments if s.kind == "text")

    def history_content(self) -> list[dict[str, Any]]:
        return [{"type": "text", "text": self.history_text()}]

    def content(self, cache_markers: bool = False) -> list[dict[str, Any]]:
        out = self.history_content()
        if cache_markers:
            out[0]["cache_control"] = dict(CACHE)
        live = "\n\n".join(s.text for s in self.segments if s.kind == "live")
        if live:
            out.append({"type": "text", "text": live})
        for seg in self.segments:
            if seg.kind == "image":
                out.append({"type": "image_url", "image_url": {"url": data_url(seg.png)}})
            elif seg.kind == "image_prose":
                out.append({"type": "text", "text": seg.text})
        return out

    def named_images(self) -> dict[str, bytes]:
        return {s.name: s.png for s in self.segments if s.kind == "image"}


@dataclass
class BlockReport:
    """What the previous block did, for the live turn.

    ``code_in_history``: the code that ran is the ``# control`` block of the last reply,
    which the history holds: the live turn refers to it instead of repeating it.
    """

    start: int
    end: int
    images: dict[str, bytes]
    code: str | None
    actions: str
    errors: list[str]
    code_in_history: bool = False


LAST_REPLY_CODE = "the `# control` block of your last reply (above)"
"""How the live turn names the program that ran when the history holds it."""


def live_turn(
    step: int,
    horizon: int,
    k: int,
    images: dict[str, bytes],
    summary: dict,
    delta: dict,
    previous: BlockReport | None,
    errors: list[str],
    printed: list[str] | None = None,
) -> UserTurn:
    """The user turn of one replan (the previous block, the state now, the request)."""
    turn = UserTurn()
    if previous is not None:
        turn.text(f"## Previous block: steps {previous.start}-{previous.end - 1}")
        turn.images(
            "Images at the start of the previous block (agentview, then sideview):", previous.images, "previous"
        )
        if previous.code is None:
            code = "(no program: the arm held still)"
        elif previous.code_in_history:
            code = LAST_REPLY_CODE
        else:
            code = f"\n```python\n{previous.code.rstrip()}\n```"
        turn.text(f"Code that ran in that block: {code}\n\nIts actions:\n{previous.actions}")
        if printed:
            turn.text("What your program reported (its last printed lines):\n" + "\n".join(printed))
    listed = "\n".join(f"- {e}" for e in errors) if errors else "none"
    turn.text(f"## Errors since the last replan\n{listed}")
    turn.text(
        f"## Now: step {step} of at most {horizon}\n"
        "Change since the last replan (JSON):\n" + json.dumps(delta, separators=(",", ":"))
    )
    last = min(step + k, horizon) - 1
    turn.text(
        f"Write the control for the next {last - step + 1} steps (steps {step}-{last}): one `# control` block "
        "defining control(obs, J), and optionally `# skills/<name>.py` blocks."
    )
    turn.live_text("Numeric state now (JSON):\n" + json.dumps(summary, separators=(",", ":")))
    turn.images("Current images (agentview, then sideview):", images, "current")
    return turn


@dataclass
class History:
    """Past (user content, assistant text) pairs; at most ``limit``, oldest dropped first."""

    limit: int = HISTORY_PAIRS
    pairs: list[tuple[list[dict[str, Any]], str]] = field(default_factory=list)

    def add(self, user: list[dict[str, Any]] | str, assistant_text: str) -> None:
        content = [{"type": "text", "text": user}] if isinstance(user, str) else user
        self.pairs.append((content, assistant_text))
        del self.pairs[: max(0, len(self.pairs) - self.limit)]


def build_messages(system: list[str], history: History, turn: UserTurn, cache_markers: bool) -> list[dict]:
    """Chat messages in OpenAI form (litellm converts them for other providers).

    With ``cache_markers``, the four breakpoints that Anthropic allows sit at the end of
    Block A (static), of Block C (changes with a new skill), on the last assistant turn
    and at the end of the live turn's text (read back by the next request, whose history
    ends with that text and the reply).
    """
    blocks: list[dict[str, Any]] = [{"type": "text", "text": text} for text in system]
    if cache_markers:
        blocks[0]["cache_control"] = dict(CACHE)
        blocks[-1]["cache_control"] = dict(CACHE)
    messages: list[dict] = [{"role": "system", "content": blocks}]
    for i, (user, assistant) in enumerate(history.pairs):
        reply: dict[str, Any] = {"type": "text", "text": assistant}
        if cache_markers and i == len(history.pairs) - 1:
            reply["cache_control"] = dict(CACHE)
        messages += [{"role": "user", "content": [dict(b) for b in user]}, {"role": "assistant", "content": [reply]}]
    messages.append({"role": "user", "content": turn.content(cache_markers)})
    return messages


def wants_cache_markers(model: str) -> bool:
    """Explicit breakpoints for Anthropic-style models (and our offline ones); others cache alone."""
    m = model.lower()
    return any(s in m for s in ("anthropic", "claude", "vlcp/", "file/"))

"""``report.html``: the summary tables and plots, and one page per episode.

An episode page shows the episode's video (``episode.mp4`` in its log folder, when it was
recorded: ``ReplanWrapper(video=True)``, ``vlcp-bench run --video``) above the blocks, then
each replan block of its log folder: the images the model saw, the
code it wrote, the comments in that code (the model's own words), a summary of the
block's actions and errors, and the episode's outcome. Links are relative, so the whole
output folder can be moved or served as is.
"""

from __future__ import annotations

import html
import json
import os
import re
from pathlib import Path
from typing import Any

from agents.video import VIDEO_FILE
from vlcp_bench.analysis import summary_markdown
from vlcp_bench.jobs import slugify

STYLE = """body{font:14px/1.45 system-ui,sans-serif;margin:2em auto;max-width:1100px;color:#222}
table{border-collapse:collapse;margin:.5em 0 1.5em}td,th{border:1px solid #ccc;padding:3px 8px;text-align:left}
th{background:#f3f3f3}pre{background:#f7f7f7;padding:8px;overflow-x:auto;font-size:12px}
img{margin:2px;border:1px solid #ddd}.ok{color:#186a3b}.fail{color:#a93226}\
.block{border-top:2px solid #ddd;margin-top:1.5em}
video{display:block;max-width:100%;margin:.5em 0;background:#000}"""


def _page(title: str, body: str) -> str:
    return (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
        f"<style>{STYLE}</style></head><body>{body}</body></html>"
    )


def markdown_to_html(text: str) -> str:
    """Headings, paragraphs and pipe tables: the subset ``summary_markdown`` writes."""
    out: list[str] = []
    table: list[str] = []

    def flush() -> None:
        if table:
            head, *rest = [
                [html.escape(c.strip()) for c in r.strip("|").split("|")]
                for r in table
                if not re.match(r"^\|[-| ]+\|$", r)
            ]
            out.append(
                "<table><tr>"
                + "".join(f"<th>{c}</th>" for c in head)
                + "</tr>"
                + "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rest)
                + "</table>"
            )
            table.clear()

    for line in text.splitlines():
        if line.startswith("|"):
            table.append(line)
            continue
        flush()
        if line.startswith("## "):
            out.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.strip():
            out.append(f"<p>{html.escape(line)}</p>")
    flush()
    return "\n".join(out)


def _comments(code: str) -> list[str]:
    return [
        line.strip()[1:].strip() for line in code.splitlines() if line.strip().startswith("#") and len(line.strip()) > 1
    ]


def _read(path: Path) -> str | None:
    return path.read_text(errors="replace") if path.is_file() else None


def _block_html(block: Path, out_dir: Path, boundary: dict[str, Any] | None) -> str:
    parts = [f"<div class='block'><h3>{html.escape(block.name)}</h3>"]
    if boundary is not None:
        parts.append(f"<p>{html.escape(_boundary_text(boundary))}</p>")
    images = sorted(block.rglob("*.png"))
    if images:
        parts.append(
            "<div>"
            + "".join(
                f"<img src='../{html.escape(p.relative_to(out_dir).as_posix())}' width='224' "
                f"title='{html.escape(p.name)}' alt='{html.escape(p.name)}'>"
                for p in images
            )
            + "</div>"
        )
    code = _read(block / "control.py")
    if code:
        notes = _comments(code)
        if notes:
            parts.append(
                "<p><b>Model's comments:</b></p><ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in notes) + "</ul>"
            )
        parts.append(f"<details open><summary>control code</summary><pre>{html.escape(code)}</pre></details>")
    actions = _read(block / "actions.txt")
    if actions:
        parts.append(f"<p><b>Actions of the block:</b></p><pre>{html.escape(actions)}</pre>")
    for name, label in (("errors.json", "errors"), ("usage.json", "usage"), ("response.txt", "raw response")):
        text = _read(block / name)
        if text:
            parts.append(f"<details><summary>{label}</summary><pre>{html.escape(text[:20000])}</pre></details>")
    parts.append("</div>")
    return "".join(parts)


def _boundary_text(record: dict[str, Any]) -> str:
    """One line on the state at a block boundary: the gripper, what is lifted, the goal."""
    lifted = [name for name, facts in record.get("objects", {}).items() if facts.get("lifted")]
    goals = record.get("predicates", {})
    met = sum(bool(v) for v in goals.values())
    return (
        f"At step {record.get('step')}: gripper command {record.get('gripper_command')}, opening "
        f"{record.get('gripper_opening')} m; lifted: {', '.join(lifted) or 'nothing'}; "
        f"goal predicates true: {met}/{len(goals)}" + (" (reply rejected)" if record.get("reply_ok") is False else "")
    )


def _video_html(log_dir: Path, out_dir: Path) -> str:
    """The episode's video player (pages live one folder below ``out_dir``), or ``""``."""
    video = log_dir / VIDEO_FILE
    if not video.is_file():
        return ""
    src = html.escape(Path(os.path.relpath(video, out_dir / "pages")).as_posix())
    return (
        f"<video controls muted playsinline preload='auto' width='672' src='{src}'>"
        f"<a href='{src}'>{VIDEO_FILE}</a></video>"
        "<p><small>agentview | sideview; caption: step, block (replan_&lt;n&gt;), gripper command, "
        "REPLAN at each replan (ticks on the timeline), the block's errors in red.</small></p>"
    )


def episode_page(out_dir: Path, row: dict[str, Any]) -> str:
    log_dir = out_dir / row.get("log_dir", "")
    outcome = "ok" if row.get("success") else "fail"
    head = (
        f"<p><a href='../report.html'>&larr; report</a></p><h1>{html.escape(row['task'])}</h1>"
        f"<p>{html.escape(row.get('instruction', ''))}</p>"
        f"<p class='{outcome}'><b>{'success' if row.get('success') else 'failure'}</b> — model "
        f"{html.escape(row['model'])}, K={row['K']}, seed {row['seed']}, {row.get('steps', '?')} steps, "
        f"{row.get('replans', 0)} replans</p>"
    )
    if row.get("error"):
        head += f"<pre>{html.escape(row['error'])}</pre>"
    head += _video_html(log_dir, out_dir)
    blocks = sorted((p for p in log_dir.glob("replan_*") if p.is_dir()), key=lambda p: int(p.name.split("_")[-1]))
    trace_file = log_dir / "trace.json"
    trace = json.loads(trace_file.read_text()) if trace_file.is_file() else []
    boundaries = {r["replan"]: r for r in trace if "replan" in r}
    body = head + "".join(_block_html(b, out_dir, boundaries.get(int(b.name.split("_")[-1]))) for b in blocks)
    final = [r for r in trace if r.get("final")]
    if final:
        body += f"<div class='block'><h3>end of episode</h3><p>{html.escape(_boundary_text(final[-1]))}</p></div>"
    row_json = {k: v for k, v in row.items() if k != "calls"}
    body += f"<details><summary>result row</summary><pre>{html.escape(json.dumps(row_json, indent=1))}</pre></details>"
    return _page(row["task"], body)


def write_report(out_dir: Path, summary: dict[str, Any], rows: list[dict[str, Any]], plots: list[Path]) -> Path:
    out_dir = Path(out_dir)
    pages = out_dir / "pages"
    pages.mkdir(parents=True, exist_ok=True)
    links = []
    for row in sorted(rows, key=lambda r: (r["model"], r["K"], r["family"], r["task"], r["seed"])):
        slug = slugify(row["key"])
        (pages / f"{slug}.html").write_text(episode_page(out_dir, row))
        mark = "✓" if row.get("success") else "✗"
        links.append(
            f"<tr><td>{mark}</td><td>{html.escape(row['model'])}</td><td>{row['K']}</td>"
            f"<td>{html.escape(row['family'])}</td><td><a href='pages/{html.escape(slug)}.html'>"
            f"{html.escape(row['task'])}</a></td><td>{row['seed']}</td><td>{row.get('steps', '')}</td></tr>"
        )
    figures = "".join(f"<img src='{html.escape(p.relative_to(out_dir).as_posix())}' alt='{p.stem}'>" for p in plots)
    body = (
        "<h1>VLCP-Gym benchmark report</h1>"
        + markdown_to_html(summary_markdown(summary))
        + figures
        + "<h2>Episodes</h2><table><tr><th></th><th>model</th><th>K</th><th>family</th><th>task</th>"
        "<th>seed</th><th>steps</th></tr>" + "".join(links) + "</table>"
    )
    path = out_dir / "report.html"
    path.write_text(_page("VLCP-Gym report", body))
    return path

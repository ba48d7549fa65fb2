"""PNG figures of a summary (matplotlib, headless Agg backend)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from vlcp_bench.analysis import _label  # noqa: E402


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def success_by_family(summary: dict[str, Any], path: Path) -> Path:
    """The paper's Figure 3: success per family, one bar per condition, Wilson whiskers."""
    conds = summary["conditions"]
    families = [f for f in ("ObjectPicks", "Kitchen", "LivingRoom", "pooled") if any(f in c["success"] for c in conds)]
    width = 0.8 / max(len(conds), 1)
    fig, ax = plt.subplots(figsize=(7, 3.6), dpi=120)
    x = np.arange(len(families))
    for i, cond in enumerate(conds):
        rates = [cond["success"].get(f) or {"rate": 0, "ci_low": 0, "ci_high": 0, "n": 0} for f in families]
        values = np.array([100 * r["rate"] for r in rates])
        err = np.array([[100 * (r["rate"] - r["ci_low"]) for r in rates], [100 * (r["ci_high"] - r["rate"]) for r in rates]])
        err = np.clip(err, 0.0, None)  # float rounding at 0% and 100%
        bars = ax.bar(x + (i - (len(conds) - 1) / 2) * width, values, width, yerr=err, capsize=3, label=_label(cond))
        for bar, r in zip(bars, rates):
            if r["n"]:
                ax.annotate(f"{r['successes']}/{r['n']}", (bar.get_x() + bar.get_width() / 2, 1), ha="center",
                            fontsize=7, color="white")
    ax.set_xticks(x, families)
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 100)
    ax.set_title("Success by family (Wilson 95% CI)")
    ax.legend(fontsize=8, frameon=False)
    return _save(fig, path)


def recovery(summary: dict[str, Any], path: Path) -> Path:
    conds = summary["conditions"]
    fig, ax = plt.subplots(figsize=(6, 3.2), dpi=120)
    labels = [_label(c) for c in conds]
    failed = [c["recovery"]["with_failed_grasp"] for c in conds]
    recovered = [c["recovery"]["recovered"] for c in conds]
    x = np.arange(len(conds))
    ax.bar(x - 0.2, failed, 0.4, label="episodes with a failed grasp")
    ax.bar(x + 0.2, recovered, 0.4, label="recovered")
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_ylabel("episodes")
    ax.set_ylim(0, max([1, *failed]) * 1.15)
    ax.set_title("Within-episode recovery")
    ax.legend(fontsize=8, frameon=False)
    return _save(fig, path)


def cost(rows: list[dict[str, Any]], path: Path) -> Path:
    """Input tokens per replan and the cached part of them, call by call."""
    calls = [c for r in rows for c in r.get("calls", [])]
    fig, ax = plt.subplots(figsize=(6, 3.2), dpi=120)
    if calls:
        idx = np.arange(len(calls))
        prompt = np.array([c.get("prompt_tokens", 0) for c in calls])
        cached = np.array([c.get("cached_tokens", 0) for c in calls])
        ax.bar(idx, prompt, 1.0, label="input tokens", color="#9bb")
        ax.bar(idx, cached, 1.0, label="of which cached", color="#377")
        ax.legend(fontsize=8, frameon=False)
    ax.set_xlabel("replan (all episodes, in order)")
    ax.set_ylabel("tokens")
    ax.set_title("Prompt size and cache hits per replan")
    return _save(fig, path)


def write_all(summary: dict[str, Any], rows: list[dict[str, Any]], out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    return [
        success_by_family(summary, out_dir / "success_by_family.png"),
        recovery(summary, out_dir / "recovery.png"),
        cost(rows, out_dir / "cost.png"),
    ]

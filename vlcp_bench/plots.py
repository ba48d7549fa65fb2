"""PNG figures of a summary (matplotlib, headless Agg backend)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from tasks import FAMILIES  # noqa: E402
from vlcp_bench.analysis import _label  # noqa: E402
from vlcp_bench.jobs import HORIZON


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def success_by_family(summary: dict[str, Any], path: Path) -> Path:
    """The paper's Figure 3: success per family, one bar per condition, Wilson whiskers."""
    conds = summary["conditions"]
    families = [f for f in (*FAMILIES, "pooled") if any(f in c["success"] for c in conds)]
    width = 0.8 / max(len(conds), 1)
    fig, ax = plt.subplots(figsize=(7, 3.6), dpi=120)
    x = np.arange(len(families))
    for i, cond in enumerate(conds):
        rates = [cond["success"].get(f) or {"rate": 0, "ci_low": 0, "ci_high": 0, "n": 0} for f in families]
        values = np.array([100 * r["rate"] for r in rates])
        err = np.array(
            [[100 * (r["rate"] - r["ci_low"]) for r in rates], [100 * (r["ci_high"] - r["rate"]) for r in rates]]
        )
        err = np.clip(err, 0.0, None)  # float rounding at 0% and 100%
        bars = ax.bar(x + (i - (len(conds) - 1) / 2) * width, values, width, yerr=err, capsize=3, label=_label(cond))
        for bar, r in zip(bars, rates, strict=True):
            if r["n"]:
                ax.annotate(
                    f"{r['successes']}/{r['n']}",
                    (bar.get_x() + bar.get_width() / 2, 1),
                    ha="center",
                    fontsize=7,
                    color="white",
                )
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


# ---------------------------------------------------------------- K sweep
MIN_SWEEP_KS = 3
"""A sweep with at least this many K values gets the against-K plots."""


SERIES_FIELDS = ("model", "protocol", "perception", "H", "skills", "reframe", "image_size", "options")
"""Condition knobs other than K: conditions that share them are one line across K."""


def _k_series(summary: dict[str, Any]) -> dict[tuple[str, ...], list[dict[str, Any]]]:
    """Conditions grouped by every knob but K, each group sorted by K: one line per group."""
    series: dict[tuple[str, ...], list[dict[str, Any]]] = {}
    for cond in summary["conditions"]:
        series.setdefault(tuple(str(cond.get(f, "")) for f in SERIES_FIELDS), []).append(cond)
    return {key: sorted(conds, key=lambda c: c["K"]) for key, conds in series.items()}


def _series_labels(series: dict[tuple[str, ...], list[dict[str, Any]]]) -> dict[tuple[str, ...], str]:
    """The model (scripted/privileged tagged) and every other knob whose value differs between lines."""
    varying = [i for i, f in enumerate(SERIES_FIELDS) if f != "model" and len({k[i] for k in series}) > 1]
    labels = {}
    for key, conds in series.items():
        cond = conds[0]
        tag = " (scripted)" if cond.get("scripted") else " (privileged)" if cond.get("privileged") else ""
        extra = [
            f"[{key[i]}]" if SERIES_FIELDS[i] == "options" else f"{SERIES_FIELDS[i]}={key[i]}"
            for i in varying
            if key[i]
        ]
        if not varying and cond.get("options"):
            extra.append(f"[{cond['options']}]")
        labels[key] = " ".join([f"{cond['model']}{tag}", *extra])
    return labels


def _k_axis(ax, ks: list[int], open_loop: set[int]) -> None:
    ax.set_xscale("log")
    ax.set_xticks(ks, [f"T={k}" if k in open_loop else str(k) for k in ks], fontsize=7)
    ax.minorticks_off()
    ax.set_xlim(min(ks) / 1.35, max(ks) * 1.35)
    ax.set_xlabel("K (steps per block)")


def sweep_ks(summary: dict[str, Any]) -> list[int]:
    return sorted({int(c["K"]) for c in summary["conditions"]})


def success_vs_K(summary: dict[str, Any], path: Path) -> Path:
    """Success against K, one panel per family (and pooled), one line per model, Wilson 95% whiskers."""

    conds = summary["conditions"]
    present = {f for c in conds for f in c["success"]}
    families = [f for f in (*FAMILIES, "pooled") if f in present] + sorted(present - {*FAMILIES, "pooled"})
    ks = sweep_ks(summary)
    open_loop = {int(c["K"]) for c in conds if c.get("open_loop")}
    series = _k_series(summary)
    labels = _series_labels(series)
    fig, axes = plt.subplots(
        1, len(families), figsize=(2.6 * len(families) + 0.6, 3.2), dpi=120, sharey=True, squeeze=False
    )
    for ax, family in zip(axes[0], families, strict=True):
        for i, (key, group) in enumerate(series.items()):
            pts = [(c["K"], c["success"][family]) for c in group if (c["success"].get(family) or {}).get("n")]
            if not pts:
                continue
            x = np.array([k for k, _ in pts], float) * (1 + 0.04 * (i - (len(series) - 1) / 2))  # dodge
            rate = np.array([100 * r["rate"] for _, r in pts])
            err = np.clip(
                [[100 * (r["rate"] - r["ci_low"]) for _, r in pts], [100 * (r["ci_high"] - r["rate"]) for _, r in pts]],
                0.0,
                None,
            )
            ax.errorbar(x, rate, yerr=err, marker="o", ms=4, capsize=3, lw=1.2, label=labels[key])
            for xi, (_, r) in zip(x, pts, strict=True):
                ax.annotate(
                    f"{r['successes']}/{r['n']}",
                    (xi, 100 * r["rate"]),
                    textcoords="offset points",
                    xytext=(0, 6),
                    ha="center",
                    fontsize=6,
                )
        _k_axis(ax, ks, open_loop)
        ax.set_title(family, fontsize=9)
        ax.set_ylim(0, 108)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("success (%)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, fontsize=7, frameon=False, loc="lower center", ncol=min(3, len(labels)))
    fig.suptitle("Success against K (Wilson 95% CI)", fontsize=10)
    fig.tight_layout(rect=(0, 0.08 if handles else 0, 1, 1))
    fig.savefig(path)
    plt.close(fig)
    return path


def replans_vs_K(summary: dict[str, Any], path: Path, horizon: int = HORIZON) -> Path:
    """Replans per episode (mean, with the median as a hollow marker) against K; dashed: ceil(horizon / K)."""
    ks = sweep_ks(summary)
    open_loop = {int(c["K"]) for c in summary["conditions"] if c.get("open_loop")}
    fig, ax = plt.subplots(figsize=(5.2, 3.4), dpi=120)
    grid = np.geomspace(min(ks), max(ks), 200)
    ax.plot(grid, np.ceil(horizon / grid), ls="--", lw=0.8, color="#888", label=f"at most ceil({horizon}/K)")
    series = _k_series(summary)
    labels = _series_labels(series)
    for key, group in series.items():
        pts = [(c["K"], c["cost"]["replans_per_episode"]) for c in group if c["cost"]["replans_per_episode"]["n"]]
        if not pts:
            continue
        (line,) = ax.plot([k for k, _ in pts], [d["mean"] for _, d in pts], marker="o", ms=4, label=labels[key])
        ax.plot(
            [k for k, _ in pts],
            [d["median"] for _, d in pts],
            ls="none",
            marker="o",
            ms=7,
            mfc="none",
            color=line.get_color(),
        )
    _k_axis(ax, ks, open_loop)
    ax.set_yscale("log")
    ax.set_ylabel("replans per episode (mean; o median)")
    ax.set_title("Replans against K")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, frameon=False)
    return _save(fig, path)


def k_sweep(summary: dict[str, Any], out_dir: Path) -> list[Path]:
    """The against-K plots when the sweep has at least :data:`MIN_SWEEP_KS` K values, else none."""
    if len(sweep_ks(summary)) < MIN_SWEEP_KS:
        return []
    return [success_vs_K(summary, out_dir / "success_vs_K.png"), replans_vs_K(summary, out_dir / "replans_vs_K.png")]


def write_all(summary: dict[str, Any], rows: list[dict[str, Any]], out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    return [
        success_by_family(summary, out_dir / "success_by_family.png"),
        recovery(summary, out_dir / "recovery.png"),
        cost(rows, out_dir / "cost.png"),
        *k_sweep(summary, out_dir),
    ]

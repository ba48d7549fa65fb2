"""The summary of a sweep: success with Wilson intervals, recovery and cost, per condition.

``summary.json`` schema (``conditions`` is a list, one entry per condition key: every knob
of :class:`vlcp_bench.jobs.Condition`)::

    {"conditions": [{
        "key": str, "label": str,      # the label names the model, K and every field that varies
        "model": str, "protocol": str, "perception": str, "H": int, "skills": str,
        "reframe": bool, "image_size": str,
        "options": str,                # outcome-changing model options, canonical JSON
        "K": int, "open_loop": bool,
        "scripted": bool,      # results of the embedded scripted coder, never a real model
        "privileged": bool,    # the scripted expert (reads the goal, acts per step)
        "success": {"<family>": Rate, ..., "pooled": Rate},   # Rate = {"n", "successes",
                                                              #   "rate", "ci_low", "ci_high"}
        "recovery": {"episodes": int, "with_failed_grasp": int, "recovered": int,
                     "rate": float | None, "median_replans_to_recover": float | None},
        "cost": {"input_tokens_at_replan": {"1": D, "5": D, "10": D}, "growth_per_replan": D,
                 "uncached_tokens_per_replan": D, "replans_per_episode": D, "static_prefix_tokens": D,
                 "input_tokens_per_replan": D, "cached_prefix_fraction": D,
                 "output_tokens_per_replan": D, "latency_s_per_replan": D,
                 "code_validity": {"valid": int, "generated": int}},
        "failures": {"episodes": int, "errored": int, "model_calls": int, "failed_model_calls": int,
                     "reply_errors": int, "runtime_errors": int, "skill_errors": int}
    }], "episodes": int, "errors": int}

where ``D = {"n", "median", "mean"}``. Rates are fractions; the Markdown shows percent.
"""

from __future__ import annotations

from collections import defaultdict
from itertools import pairwise
from typing import Any

from tasks import FAMILIES
from vlcp_bench.jobs import HORIZON, Condition, condition_label
from vlcp_bench.stats import Rate, describe, wilson

CONDITION_FIELDS = tuple(Condition.__dataclass_fields__)
_DEFAULTS = Condition(model="", K=0).to_dict()


def condition_of(row: dict[str, Any]) -> dict[str, Any]:
    """The condition fields of a row (rows of older sweeps get the defaults)."""
    return {name: row.get(name, _DEFAULTS[name]) for name in CONDITION_FIELDS}


def conditions(rows: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Rows grouped by condition key, sorted by model, protocol, perception, K and the rest."""
    grouped: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        grouped[row.get("condition") or Condition(**condition_of(row)).key].append(row)
    order = {
        k: tuple(str(v) if n != "K" else f"{int(v):06d}" for n, v in condition_of(g[0]).items())
        for k, g in grouped.items()
    }
    return dict(sorted(grouped.items(), key=lambda kv: order[kv[0]]))


def success_table(rows: list[dict[str, Any]]) -> dict[str, dict]:
    table = {}
    for family in FAMILIES:
        fam = [r for r in rows if r["family"] == family]
        if fam:
            table[family] = wilson(sum(bool(r["success"]) for r in fam), len(fam)).to_dict()
    table["pooled"] = wilson(sum(bool(r["success"]) for r in rows), len(rows)).to_dict()
    return table


def recovery_figures(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Paper section 4.5 over pick-and-place episodes (those with a recovery record)."""
    records = [r["recovery"] for r in rows if r.get("recovery")]
    failed = [rec for rec in records if rec.get("failed_grasps", 0) > 0]
    recovered = [rec for rec in failed if rec.get("recovered")]
    lags = [rec["replans_to_recover"] for rec in recovered if rec.get("replans_to_recover") is not None]
    return {
        "episodes": len(records),
        "with_failed_grasp": len(failed),
        "recovered": len(recovered),
        "rate": len(recovered) / len(failed) if failed else None,
        "median_replans_to_recover": describe(lags)["median"],
    }


def cost_figures(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Paper Table 4: per-replan usage from every call record of the coder episodes."""
    calls = [c for r in rows for c in r.get("calls", [])]
    later = [c for r in rows for c in r.get("calls", [])[1:]]  # caching only pays after the first call
    fraction = [c["cached_tokens"] / c["prompt_tokens"] for c in later if c.get("prompt_tokens")]
    coded = [r for r in rows if "calls" in r]
    prompts = [[c["prompt_tokens"] for c in r.get("calls", []) if c.get("prompt_tokens")] for r in coded]
    return {
        "input_tokens_at_replan": {str(n): describe([p[n - 1] for p in prompts if len(p) >= n]) for n in (1, 5, 10)},
        "growth_per_replan": describe([b - a for p in prompts for a, b in pairwise(p)]),
        "uncached_tokens_per_replan": describe(
            [c["prompt_tokens"] - c.get("cached_tokens", 0) for c in calls if c.get("prompt_tokens")]
        ),
        "replans_per_episode": describe([r.get("replans", 0) for r in coded]),
        "static_prefix_tokens": describe([c["static_prefix_tokens"] for c in calls if "static_prefix_tokens" in c]),
        "input_tokens_per_replan": describe([c["prompt_tokens"] for c in calls if "prompt_tokens" in c]),
        "cached_prefix_fraction": describe(fraction),
        "output_tokens_per_replan": describe([c["output_tokens"] for c in calls if "output_tokens" in c]),
        "latency_s_per_replan": describe([c["latency_s"] for c in calls if "latency_s" in c]),
        "code_validity": {
            "valid": sum(bool(c.get("code_valid")) for c in calls),
            "generated": sum(c.get("code_valid") is not None for c in calls),
        },
    }


def failure_figures(rows: list[dict[str, Any]]) -> dict[str, int]:
    """Errored episodes and failed model calls: what is not a task failure."""
    return {
        "episodes": len(rows),
        "errored": sum(1 for r in rows if r.get("error")),
        "model_calls": sum((r.get("usage") or {}).get("calls", 0) for r in rows),
        "failed_model_calls": sum(r.get("model_failures", 0) for r in rows),
        "reply_errors": sum(r.get("reply_errors", 0) for r in rows),
        "runtime_errors": sum(r.get("runtime_errors", 0) for r in rows),
        "skill_errors": sum(r.get("skill_errors", 0) for r in rows),
    }


def summarize(rows: list[dict[str, Any]], horizon: int = HORIZON) -> dict[str, Any]:
    grouped = conditions(rows)
    fields = {key: condition_of(group[0]) for key, group in grouped.items()}
    varying = {n for n in CONDITION_FIELDS if len({str(f[n]) for f in fields.values()}) > 1}
    out = []
    for key, group in grouped.items():
        cond = fields[key]
        out.append(
            {
                "key": key,
                "label": condition_label(cond, varying, horizon),
                **cond,
                "open_loop": int(cond["K"]) >= horizon,
                "scripted": any(r.get("scripted") for r in group),
                "privileged": any(r.get("privileged") for r in group),
                "success": success_table(group),
                "recovery": recovery_figures(group),
                "cost": cost_figures(group),
                "failures": failure_figures(group),
            }
        )
    return {"conditions": out, "episodes": len(rows), "errors": sum(1 for r in rows if r.get("error"))}


# ---------------------------------------------------------------- Markdown
def format_rate(rate: dict | None) -> str:
    """A rate of ``summary.json`` as every table writes it (:meth:`Rate.__str__`); ``—`` for none."""
    return str(Rate.from_dict(rate)) if rate else "—"


def _label(cond: dict) -> str:
    tag = " (scripted)" if cond["scripted"] else " (privileged)" if cond.get("privileged") else ""
    return cond["label"] + tag


def _d(d: dict, fmt: str = "{:.1f}") -> str:
    if not d or d["n"] == 0:
        return "—"
    return f"{fmt.format(d['median'])} / {fmt.format(d['mean'])}"


def summary_markdown(summary: dict[str, Any]) -> str:
    conds = summary["conditions"]
    families = [f for f in (*FAMILIES, "pooled") if any(f in c["success"] for c in conds)]
    lines = ["## Success by family (Wilson 95% intervals)", ""]
    lines += ["| family | " + " | ".join(_label(c) for c in conds) + " |", "|---" * (len(conds) + 1) + "|"]
    for fam in families:
        lines.append(f"| {fam} | " + " | ".join(format_rate(c["success"].get(fam)) for c in conds) + " |")
    lines += [
        "",
        "## Recovery from failed grasps (pick-and-place episodes)",
        "",
        "| condition | episodes | with a failed grasp | recovered | rate | median replans to recover |",
        "|---|---|---|---|---|---|",
    ]
    for c in conds:
        r = c["recovery"]
        rate = "—" if r["rate"] is None else f"{100 * r['rate']:.1f}%"
        lag = "—" if r["median_replans_to_recover"] is None else f"{r['median_replans_to_recover']:.1f}"
        lines.append(
            f"| {_label(c)} | {r['episodes']} | {r['with_failed_grasp']} | {r['recovered']} | {rate} | {lag} |"
        )
    lines += [
        "",
        "## Cost per replan (median / mean)",
        "",
        "| condition | replans/episode | static prefix tok | input tok | cached fraction | output tok "
        "| latency s | code valid |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in conds:
        k = c["cost"]
        validity = f"{k['code_validity']['valid']}/{k['code_validity']['generated']}"
        lines.append(
            f"| {_label(c)} | {_d(k['replans_per_episode'])} | {_d(k['static_prefix_tokens'], '{:.0f}')} | "
            f"{_d(k['input_tokens_per_replan'], '{:.0f}')} | {_d(k['cached_prefix_fraction'], '{:.3f}')} | "
            f"{_d(k['output_tokens_per_replan'], '{:.0f}')} | {_d(k['latency_s_per_replan'], '{:.2f}')} | {validity} |"
        )
    lines += [
        "",
        "## Prompt growth and caching (median / mean)",
        "",
        "| condition | input tok at replan 1 | at replan 5 | at replan 10 | growth per replan | "
        "uncached tok per replan | cached fraction |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in conds:
        k = c["cost"]
        at = k["input_tokens_at_replan"]
        lines.append(
            f"| {_label(c)} | {_d(at['1'], '{:.0f}')} | {_d(at['5'], '{:.0f}')} | {_d(at['10'], '{:.0f}')} | "
            f"{_d(k['growth_per_replan'], '{:.0f}')} | {_d(k['uncached_tokens_per_replan'], '{:.0f}')} | "
            f"{_d(k['cached_prefix_fraction'], '{:.3f}')} |"
        )
    lines += [
        "",
        "## Failures that are not task failures",
        "",
        "| condition | episodes | errored episodes | failed model calls | rejected replies | runtime errors | "
        "skill errors |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in conds:
        f = c["failures"]
        lines.append(
            f"| {_label(c)} | {f['episodes']} | {f['errored']} | {f['failed_model_calls']}/{f['model_calls']} | "
            f"{f['reply_errors']} | {f['runtime_errors']} | {f['skill_errors']} |"
        )
    lines += ["", f"{summary['episodes']} episodes, {summary['errors']} with errors."]
    return "\n".join(lines) + "\n"

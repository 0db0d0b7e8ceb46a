"""The report folder of a closed-loop evaluation: a Markdown summary (with a per-fault table: which faults each
policy recovers), the figures as JSON, plots (success and damage per policy with their 95% intervals, a
time-to-detection histogram); the episode GIFs beside them come from `policies.gifs`. Every file is written
atomically (a temporary file, then a rename).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from monitor.fileio import atomic_path, atomic_write
from policies.stats import fmt, headline

POLICY_COLOURS = {
    "open_loop": "#7f7f7f",
    "rule": "#1f77b4",
    "oracle": "#2ca02c",
    "learned": "#ff7f0e",
    "ppo": "#9467bd",
}


def summary_table(result: dict) -> str:
    """The Markdown table of the figures, one row per policy (with the reflex on, its triggers too; with
    corrective retries, how many a retry was corrected)."""
    reflex = any("reflex_triggers" in s for s in result["summary"].values())
    corrective = any("corrected_retries" in s for s in result["summary"].values())
    rows = [
        "| policy | episodes | task success | damage | time to detection (s) | failures detected | "
        "false stops (nominal) | false stops (open-loop successes) | retries | reward |"
        + (" reflex triggers | reflex on nominal |" if reflex else "")
        + (" corrected retries |" if corrective else ""),
        "|---|---|---|---|---|---|---|---|---|---|" + ("---|---|" if reflex else "") + ("---|" if corrective else ""),
    ]
    for policy, s in result["summary"].items():
        paired = s.get("false_stops_on_successes")
        cells = [
            policy,
            f"{s['episodes']}" + (f" ({s['errors']} errors)" if s["errors"] else ""),
            fmt(s["success"], percent=True),
            fmt(s["damage"]),
            fmt(s["time_to_detection_s"]),
            fmt(s["detected"], percent=True),
            fmt(s["false_stops"], percent=True),
            fmt(paired, percent=True) if paired else "-",
            fmt(s["retries"]),
            fmt(s["reward"]),
        ]
        if reflex:
            on = "reflex_triggers" in s
            cells += [fmt(s["reflex_triggers"]), fmt(s["reflex_on_nominal"], percent=True)] if on else ["-", "-"]
        if corrective:
            cells.append(fmt(s["corrected_retries"]) if "corrected_retries" in s else "-")
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def fault_table(result: dict) -> str:
    """The Markdown table of `result["by_fault"]`: per task, per policy `successes/episodes (damage, cm)`: the
    mean damage cost and the mean displacement of secondary objects."""
    policies = list(result["summary"])
    rows = ["| task | " + " | ".join(policies) + " |", "|---|" + "---|" * len(policies)]
    for task, cells in result["by_fault"].items():
        rows.append(
            f"| {task} | "
            + " | ".join(
                f"{c['successes']}/{c['episodes']} ({c['damage']:.2f}, {c['displacement_cm']:.1f} cm)"
                if (c := cells.get(p))
                else "-"
                for p in policies
            )
            + " |"
        )
    return "\n".join(rows)


def write_report(out: Path, result: dict) -> Path:
    """Write the report folder of an `evaluate` result; returns its summary.md."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "results.json", json.dumps(headline(result), indent=1) + "\n")
    atomic_write(
        out / "episodes.jsonl",
        "".join(json.dumps(r, default=_jsonable) + "\n" for rs in result["records"].values() for r in rs),
    )
    plots = [
        plot_success_damage(out / "success_damage.png", result),
        plot_detection(out / "time_to_detection.png", result),
    ]
    cfg = result["config"]
    lines = [
        "# Closed-loop recovery",
        "",
        f"{cfg['episodes']} episodes per policy, task `{cfg['task']}`, mix `{cfg['mix']}`, seed {cfg['seed']}, "
        f"monitor `{cfg['monitor']}`, environment `{cfg['env_id']}` (overrides: {cfg['env'] or 'none'}); "
        f"{result['seconds']:.0f} s wall.",
        "",
        "Values with their 95% confidence intervals (Wilson for rates, bootstrap for means). Task success is the "
        "oracle's judgement of the final attempt; damage is the env's damage cost per episode (spilled fraction, "
        "displaced and tipped objects, objects hit); time to detection runs from the failure's onset to the "
        "monitor's first confident failure verdict (negative: before the onset); false stops count stops and "
        "retries of nominal executions (no fault injected) and, against open_loop, of the executions it got right.",
        "",
        summary_table(result),
        "",
        "## Damage terms (mean per episode)",
        "",
        "Counts priced by the reward, then measured continuously: the secondary objects' summed displacement, "
        "the largest tilt of an object the action did not mean to tilt, the contact impulse on the secondaries.",
        "",
        "| policy | spilled fraction | displaced | tipped | objects hit | displacement (cm) | peak tilt (deg) "
        "| impulse (N s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for policy, s in result["summary"].items():
        t = s["damage_terms"]
        lines.append(
            f"| {policy} | {fmt(t['spilled_fraction'], digits=3)} | {fmt(t['displaced'])} | {fmt(t['tipped'])} "
            f"| {fmt(t['collisions'])} | {fmt(t['displacement_cm'], digits=1)} | {fmt(t['peak_tilt_deg'], digits=1)} "
            f"| {fmt(t['impulse_ns'], digits=3)} |"
        )
    lines += [
        "",
        "## By fault",
        "",
        "Episodes of each task (action: the outcome asked for) that each policy turned into a "
        "task success, its mean damage cost there and the mean displacement of secondary objects: where reacting "
        "helps, and where even the oracle cannot.",
        "",
        fault_table(result),
    ]
    checks = goal_checks(result)
    if checks:
        lines += ["", "## Recovery goals", "", "| goal | measured | met |", "|---|---|---|"]
        lines += [f"| {goal} | {measured} | {'yes' if met else 'no'} |" for goal, measured, met in checks]
    lines += ["", "## Plots", ""] + [f"![{p.stem}]({p.name})" for p in plots if p is not None]
    gifs = [r["gif"] for rs in result["records"].values() for r in rs if r.get("gif")]
    if gifs:
        lines += ["", "## Episodes", ""] + [f"- [{Path(g).name}](gifs/{Path(g).name})" for g in gifs]
    errors = [r for rs in result["records"].values() for r in rs if "error" in r]
    if errors:
        lines += ["", "## Errors", ""] + [
            f"- {r['policy']} episode {r['index']} (seed {r['seed']}): {r['error']}" for r in errors
        ]
    path = out / "summary.md"
    atomic_write(path, "\n".join(lines) + "\n")
    return path


def goal_checks(result: dict) -> list[tuple[str, str, bool]]:
    """The closed loop's goals (the rule policy near the oracle, far above the open loop, with little damage and
    few false stops; the learned policy at least as good as the rule), where the comparison holds open_loop, rule
    and oracle."""
    s = result["summary"]
    if not {"open_loop", "rule", "oracle"} <= set(s):
        return []
    rate = {p: s[p]["success"]["value"] for p in ("open_loop", "rule", "oracle")}
    damage = {p: s[p]["damage"]["value"] for p in ("open_loop", "rule")}
    reduction = 1.0 - damage["rule"] / damage["open_loop"] if damage["open_loop"] else None
    stops = s["rule"].get("false_stops_on_successes") or s["rule"]["false_stops"]
    checks = [
        (
            "rule success >= open_loop + 35 points",
            f"{100 * (rate['rule'] - rate['open_loop']):+.0f} points",
            rate["rule"] - rate["open_loop"] >= 0.35,
        ),
        (
            "rule success within 5 points of oracle",
            f"{100 * (rate['rule'] - rate['oracle']):+.0f} points",
            rate["rule"] >= rate["oracle"] - 0.05,
        ),
        (
            "rule damage <= 50% of open_loop's",
            "n/a (no open-loop damage)" if reduction is None else f"{100 * reduction:.0f}% less",
            reduction is not None and reduction >= 0.50,
        ),
        (
            "rule false stops on successful executions <= 5%",
            fmt(stops, percent=True),
            stops["value"] is not None and stops["value"] <= 0.05,
        ),
        ("moonshot: rule success >= 90%", fmt(s["rule"]["success"], percent=True), rate["rule"] >= 0.90),
    ]
    if "learned" in s:
        checks.append(
            (
                "learned success >= rule's",
                f"{100 * (s['learned']['success']['value'] - rate['rule']):+.0f} points",
                s["learned"]["success"]["value"] >= rate["rule"],
            )
        )
    if "ppo" in s:
        ppo_stops = s["ppo"].get("false_stops_on_successes") or s["ppo"]["false_stops"]
        checks.append(
            (
                "ppo success within 3 points of the rule's, at no more false stops",
                f"{100 * (s['ppo']['success']['value'] - rate['rule']):+.0f} points, false stops "
                f"{fmt(ppo_stops, percent=True)} against {fmt(stops, percent=True)}",
                s["ppo"]["success"]["value"] >= rate["rule"] - 0.03
                and (ppo_stops["value"] or 0.0) <= (stops["value"] or 0.0),
            )
        )
    return checks


def _jsonable(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


# --- plots ---------------------------------------------------------------------------------------------------


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _bars(ax, names: list[str], stats: list[dict], scale: float, ylabel: str) -> None:
    values = [scale * (s["value"] or 0.0) for s in stats]
    low = [v - scale * (s["low"] if s["low"] is not None else 0.0) for v, s in zip(values, stats)]
    high = [scale * (s["high"] if s["high"] is not None else 0.0) - v for v, s in zip(values, stats)]
    ax.bar(names, values, yerr=[low, high], capsize=6, color=[POLICY_COLOURS.get(n, "#9467bd") for n in names])
    ax.set_ylabel(ylabel)
    ax.grid(axis="y", alpha=0.3)


def write_sweep(out: Path, results: list[tuple[dict, dict]]) -> Path:
    """The report of a sweep over decision intervals, the reflex and corrective retries (each setting's own report
    lies in its folder): sweep.md, one row per setting and policy, and damage against interval
    (damage_interval.png)."""
    from policies.env_config import EnvConfig

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    default = EnvConfig().decision_interval_s
    rows = [
        "| interval (s) | reflex | corrective | policy | task success | damage | false stops (nominal) | "
        "displacement (cm) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    series: dict[str, list[tuple[float, dict]]] = {}
    for setting, result in results:
        interval = setting["interval"] if setting["interval"] is not None else default
        for policy, s in result["summary"].items():
            rows.append(
                f"| {interval:g} | {setting['reflex']} | {setting.get('corrective', 'off')} | {policy} | "
                f"{fmt(s['success'], percent=True)} | "
                f"{fmt(s['damage'])} | {fmt(s['false_stops'], percent=True)} | "
                f"{fmt(s['damage_terms']['displacement_cm'], digits=1)} |"
            )
            name = f"{policy}, reflex {setting['reflex']}, corrective {setting.get('corrective', 'off')}"
            series.setdefault(name, []).append((interval, s["damage"]))
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.8))
    for name, points in series.items():
        points.sort(key=lambda p: p[0])
        x = [p[0] for p in points]
        y = np.array([p[1]["value"] for p in points], dtype=float)
        low = np.array([p[1]["low"] for p in points], dtype=float)
        high = np.array([p[1]["high"] for p in points], dtype=float)
        ax.errorbar(x, y, yerr=[y - low, high - y], marker="o", capsize=3, label=name)
    ax.set_xlabel("decision interval (s)")
    ax.set_ylabel("damage cost per episode")
    ax.set_title("Damage against decision interval (95% intervals)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    with atomic_path(out / "damage_interval.png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    first = results[0][1]["config"]
    lines = [
        "# Closed-loop recovery: a sweep",
        "",
        f"{first['episodes']} episodes per policy and setting, the same in every setting (task `{first['task']}`, "
        f"mix `{first['mix']}`, seed {first['seed']}); each setting's report lies in its folder.",
        "",
        *rows,
        "",
        "![damage_interval](damage_interval.png)",
    ]
    path = out / "sweep.md"
    atomic_write(path, "\n".join(lines) + "\n")
    return path


def plot_success_damage(path: Path, result: dict) -> Path:
    plt = _pyplot()
    names = list(result["summary"])
    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.6))
    _bars(left, names, [result["summary"][p]["success"] for p in names], 100.0, "task success (%)")
    left.set_ylim(0, 100)
    _bars(right, names, [result["summary"][p]["damage"] for p in names], 1.0, "damage cost per episode")
    fig.suptitle("Closed-loop recovery (95% intervals)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


def plot_detection(path: Path, result: dict) -> Path | None:
    """Histogram of the time to detection of each policy's episodes (None when no episode has one)."""
    values = {
        p: [r["time_to_detection_s"] for r in rs if r.get("time_to_detection_s") is not None]
        for p, rs in result["records"].items()
    }
    if not any(values.values()):
        return None
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    everything = np.concatenate([v for v in values.values() if v])
    bins = np.linspace(min(everything.min(), 0.0), max(everything.max(), 0.5), 21)
    for policy, v in values.items():
        if v:
            ax.hist(v, bins=bins, alpha=0.5, label=f"{policy} (n={len(v)})")
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xlabel("failure onset -> first confident verdict (s)")
    ax.set_ylabel("episodes")
    ax.legend()
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path

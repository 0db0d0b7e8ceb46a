"""The figures of a closed-loop evaluation from its episode records, with 95% confidence intervals (Wilson for
rates, bootstrap for means), and their brief forms (`headline`, `fmt`).

Figures (per policy):
- success: share of episodes whose task succeeded (the oracle's judgement of the final attempt);
- damage: mean damage cost per episode (the env's weights: spilled fraction, displaced and tipped objects,
  objects hit), and each damage term;
- time to detection: failure onset -> the monitor's first confident verdict (failure probability >=
  `detect_threshold`), s, over the episodes that have both (negative: the verdict came first); with the
  share of failures detected at all;
- false stops: share of the nominal executions (no fault injected) that the policy stopped or retried; in a
  comparison with open_loop also the exact figure, over the episodes the open loop got right;
- retries: mean retries per episode; reward: mean return.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.stats import binomtest, bootstrap

from policies.reward import DAMAGE_TERMS


def wilson(successes: int, n: int, confidence: float = 0.95) -> dict:
    """A rate with its Wilson score interval."""
    if n == 0:
        return {"value": None, "low": None, "high": None, "n": 0}
    ci = binomtest(successes, n).proportion_ci(confidence, method="wilson")
    return {"value": successes / n, "low": float(ci.low), "high": float(ci.high), "n": n}


def bootstrap_mean(values, seed: int = 0, confidence: float = 0.95, resamples: int = 2000) -> dict:
    """A mean with its percentile bootstrap interval (a single value, or all equal: the value itself)."""
    x = np.asarray([v for v in values if v is not None], dtype=float)
    if x.size == 0:
        return {"value": None, "low": None, "high": None, "n": 0}
    mean = float(x.mean())
    if x.size == 1 or np.ptp(x) == 0:
        return {"value": mean, "low": mean, "high": mean, "n": int(x.size)}
    ci = bootstrap(
        (x,),
        np.mean,
        confidence_level=confidence,
        n_resamples=resamples,
        method="percentile",
        random_state=np.random.default_rng(seed),
    ).confidence_interval
    return {"value": mean, "low": float(ci.low), "high": float(ci.high), "n": int(x.size)}


def summarise(records: list[dict], seed: int = 0) -> dict:
    """The figures of one policy's episodes (records with an error are counted, not used)."""
    ok = [r for r in records if "error" not in r]
    failures = [r for r in ok if r["failure_onset"]]
    nominal = [r for r in ok if r["nominal"]]
    terms = {k: bootstrap_mean([r["damage"][k] for r in ok], seed) for k in DAMAGE_TERMS}
    reflex = {}
    if any(r.get("reflex_triggers") is not None for r in ok):  # the reflex was on
        reflex = {
            "reflex_triggers": bootstrap_mean([r["reflex_triggers"] for r in ok], seed),
            "reflex_on_nominal": wilson(sum(r["reflex_triggers"] > 0 for r in nominal), len(nominal)),
        }
    if any(r.get("corrected_retries") is not None for r in ok):  # corrective retries were on
        reflex["corrected_retries"] = bootstrap_mean([r["corrected_retries"] for r in ok], seed)
    return {
        "episodes": len(ok),
        "errors": len(records) - len(ok),
        "success": wilson(sum(r["success"] for r in ok), len(ok)),
        "damage": bootstrap_mean([r["damage_cost"] for r in ok], seed),
        "damage_terms": terms,
        "time_to_detection_s": bootstrap_mean([r["time_to_detection_s"] for r in ok], seed),
        "detected": wilson(sum(r["detected"] for r in failures), len(failures)),
        "false_stops": wilson(sum(r["intervened"] for r in nominal), len(nominal)),
        "retries": bootstrap_mean([r["retries"] for r in ok], seed),
        "reward": bootstrap_mean([r["reward"] for r in ok], seed),
        "sim_s": bootstrap_mean([r["time_s"] for r in ok], seed),
        "truncated": sum(r["truncated"] for r in ok),
    } | reflex


def by_fault(records: dict[str, list[dict]]) -> dict[str, dict[str, dict]]:
    """Task (action:outcome asked for, `+` between the actions of a compound task) -> policy -> episodes, successes
    and mean damage cost and displacement of secondaries (cm): which faults each policy turns into a success.
    Episodes with an error are left out."""
    table: dict[str, dict[str, dict]] = {}
    for policy, rows in records.items():
        for r in rows:
            if "error" in r:
                continue
            cell = table.setdefault(r["tasks"], {}).setdefault(
                policy, {"episodes": 0, "successes": 0, "damage": 0.0, "displacement_cm": 0.0}
            )
            cell["episodes"] += 1
            cell["successes"] += int(r["success"])
            cell["damage"] += r["damage_cost"]
            cell["displacement_cm"] += r["damage"]["displacement_cm"]
    for cells in table.values():
        for cell in cells.values():
            for key in ("damage", "displacement_cm"):
                cell[key] = round(cell[key] / cell["episodes"], 4)
    return dict(sorted(table.items()))


def headline(result: dict) -> dict:
    """The one JSON object `recover --json` prints last: per policy the figures (value, low, high)."""

    def brief(stat: dict) -> dict:
        return {k: (None if stat[k] is None else round(stat[k], 4)) for k in ("value", "low", "high")} | {
            "n": stat["n"]
        }

    keys = ("success", "damage", "time_to_detection_s", "detected", "false_stops", "retries", "reward")
    keys += ("reflex_triggers", "reflex_on_nominal", "corrected_retries")  # with the reflex, corrective retries on
    out = {
        p: {k: brief(s[k]) for k in keys if k in s} | {"episodes": s["episodes"], "errors": s["errors"]}
        for p, s in result["summary"].items()
    }
    return {"policies": out, "by_fault": result["by_fault"], "seconds": result["seconds"], "config": result["config"]}


def fmt(stat: dict, percent: bool = False, digits: int = 2) -> str:
    """`value [low, high]` of a statistic (percent for rates), or n/a."""
    if stat["value"] is None:
        return "n/a"
    k = 100.0 if percent else 1.0
    unit = "%" if percent else ""
    d = 0 if percent else digits
    if math.isclose(stat["low"], stat["high"]) and math.isclose(stat["low"], stat["value"]):
        return f"{k * stat['value']:.{d}f}{unit}"
    return f"{k * stat['value']:.{d}f}{unit} [{k * stat['low']:.{d}f}, {k * stat['high']:.{d}f}]"

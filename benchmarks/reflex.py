"""The reflex against its goals: false triggers on nominal runs, and how far a hit neighbour moves with it and
without it.

    python benchmarks/reflex.py [--nominal 100] [--collisions 60] [--workers 2] [--seed 0]
                                [--calibration policies/assets/reflex.json] [--plot docs/images/reflex_tradeoff.png]

`--nominal` held-out nominal runs (the five actions in turn, seeds the calibration never saw) with the reflex
detecting but not stopping the arm: a run the oracle judges a success with any trigger is a false trigger (a
nominal request that failed of its own is counted apart). `--collisions` collision episodes (the four actions
that can collide, in turn), each run twice from the same seed, open loop (no monitor, no policy): the reflex off
(it only detects), and on (a trigger stops the arm on the emergency limits and backs it off). The ground truth
is PyBullet's contact list and the neighbours' poses, never the reflex's input: the first touch of a neighbour
(a secondary object) by the arm or by what it moves, and each touched neighbour's displacement on the table at
the end of the run. Prints one JSON object: the false-trigger rate, per action and overall the share of touched
episodes the reflex caught, its delay after the first touch (negative: it stopped the arm before), the time to
rest, the median displacement of a hit neighbour off and on (goal: at most 1 cm, with false triggers at most
2%), the trade-off behind them (every threshold scaled by one factor, as another `--margin` would: the false-
trigger rate against the share of collisions the reflex would catch within 250 ms of the first touch, per
signal, drawn to `--plot`), and `cpu_reference_s`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from reference import DEFAULT as REFERENCE  # noqa: E402
from reference import cpu_reference_s  # noqa: E402
from tqdm import tqdm  # noqa: E402

from policies.env_config import DEFAULT_REFLEX  # noqa: E402
from twin import pool  # noqa: E402
from twin.failures import sample_failure  # noqa: E402
from twin.kinematics import IKError  # noqa: E402
from twin.labels import ACTIONS  # noqa: E402
from twin.reflex import SIGNALS, Reflex, Thresholds  # noqa: E402
from twin.reflex_calibration import sensed_execution  # noqa: E402

COLLIDING = ("push", "pick_place", "put_in_container", "stack_tower")
WINDOW_S = 0.25
"""A stop this soon after the first touch would hold a neighbour pushed at carry speed to about a centimetre."""
SCALES = np.geomspace(0.02, 2.0, 61)
"""Factors on every threshold (a margin other than the calibration's) for the trade-off curve."""
HELD_OUT = 50_000_000
"""Seeds far from the calibration's (seed * 1_000_003 + i for a few hundred i)."""


def run(action: str, seed: int, intended: str, stop: bool, calibration: str) -> dict | None:
    """One open-loop run with the reflex detecting, and stopping the arm where `stop` (without: the run goes on,
    its outcome as if there were no reflex); None where the planner found no way."""
    thresholds = Thresholds.load(calibration)
    failure = sample_failure(action, intended, np.random.default_rng([seed, 2]))
    execution, microphone = sensed_execution(action, seed, failure)
    world, client = execution.world, execution.world.client
    neighbours = {name: world.body(name) for name in execution.scene.secondary}
    movers = [execution.robot.id] + [world.body(name) for name in execution.scene.primaries]
    start = {name: np.array(client.getBasePositionAndOrientation(b)[0]) for name, b in neighbours.items()}
    touched: set[str] = set()
    touch_s = None
    peak = dict.fromkeys(SIGNALS, 0.0)  # each signal's largest value over its threshold: over the run, and
    near = dict.fromkeys(SIGNALS, 0.0)  # in the first WINDOW_S after the first touch
    try:
        reflex = Reflex(execution, microphone, thresholds, np.random.default_rng([seed, 4]))
        while execution.step():
            if reflex.tick() is not None and stop:
                execution.primitive.request_stop(backoff_m=reflex.config.backoff_m)
            t = world.time_s - execution.start_s
            for signal, ratio in reflex.ratios.items():
                peak[signal] = max(peak[signal], ratio)
                if touch_s is not None and t <= touch_s + WINDOW_S:
                    near[signal] = max(near[signal], ratio)
            for name, body in neighbours.items():
                if name not in touched and any(client.getContactPoints(bodyA=m, bodyB=body) for m in movers):
                    touched.add(name)
                    touch_s = touch_s if touch_s is not None else t
        moved = {
            name: float(np.linalg.norm((np.array(client.getBasePositionAndOrientation(b)[0]) - start[name])[:2]))
            for name, b in neighbours.items()
        }
        return {
            "action": action,
            "seed": seed,
            "label": execution.outcome().label,
            "touch_s": touch_s,
            "displacement_m": max((moved[name] for name in touched), default=None),
            "trigger": next(iter(reflex.timed_events()), None),  # one attempt: its one trigger
            "peak_ratio": peak,
            "touch_ratio": near if touch_s is not None else None,
        }
    except IKError:
        return None
    finally:
        microphone.close()
        execution.close()


def median(values: list[float], scale: float = 1.0, digits: int = 2) -> float | None:
    return round(float(np.median(values)) * scale, digits) if values else None


def collision_summary(pairs: list[tuple[dict, dict]]) -> dict:
    """Over episodes whose reflex-off run touched a neighbour: caught share, delay, rest, displacement off/on."""
    touched = [(off, on) for off, on in pairs if off["touch_s"] is not None]
    caught = [on for _, on in touched if on["trigger"] is not None]
    # the same seed moves alike until the trigger: time it from the first touch of the run without the reflex
    delays = [on["trigger"]["t"] - off["touch_s"] for off, on in touched if on["trigger"] is not None]
    rests = [on["trigger"]["rest_ms"] for on in caught if on["trigger"]["rest_ms"] is not None]
    on_moved = [on["displacement_m"] if on["displacement_m"] is not None else 0.0 for _, on in touched]
    return {
        "episodes": len(pairs),
        "touched": len(touched),
        "caught": len(caught),
        "caught_share": round(len(caught) / len(touched), 3) if touched else None,
        "caught_by": {signal: sum(on["trigger"]["signal"] == signal for on in caught) for signal in SIGNALS},
        "delay_ms_median": median(delays, 1000.0, 1),
        "rest_ms_median": median(rests, 1.0, 1),
        "hit_displacement_cm_median_off": median([off["displacement_m"] for off, _ in touched], 100.0),
        "hit_displacement_cm_median_on": median(on_moved, 100.0),
        "collision_label_off": sum(off["label"] == "collision" for off, _ in touched),
        "collision_label_on": sum(on["label"] == "collision" for _, on in touched),
    }


def tradeoff(nominal: list[dict], touched: list[dict]) -> dict:
    """Per signal set: at each factor on the thresholds, the false-trigger rate (nominal runs whose ratio ever
    exceeded it) and the catch rate (collisions whose ratio exceeded it within WINDOW_S of the first touch)."""
    out = {}
    for name, signals in (("torque", ("torque",)), ("audio", ("audio",)), ("both", SIGNALS)):
        peaks = np.array([max(r["peak_ratio"][s] for s in signals) for r in nominal])
        nears = np.array([max(r["touch_ratio"][s] for s in signals) for r in touched])
        false = [float((peaks > k).mean()) for k in SCALES]
        caught = [float((nears > k).mean()) for k in SCALES]
        within = [c for f, c in zip(false, caught) if f <= 0.02]
        out[name] = {
            "false": false,
            "caught": caught,
            "caught_at_2pct_false": round(max(within), 3) if within else 0.0,
            "near_ratio_median": round(float(np.median(nears)), 3) if len(nears) else None,
            "nominal_ratio_median": round(float(np.median(peaks)), 3) if len(peaks) else None,
        }
    return out


def plot(curves: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4))
    for name, c in curves.items():
        ax.plot(c["false"], c["caught"], label=f"{name} ({c['caught_at_2pct_false']:.0%} at 2% false)")
    ax.axvline(0.02, ls=":", color="grey")
    ax.set_xlabel("false-trigger rate (held-out nominal runs)")
    ax.set_ylabel(f"collisions caught within {WINDOW_S * 1000:.0f} ms of the touch")
    ax.set_title("Reflex: every threshold scaled by one factor")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--nominal", type=int, default=100, help="held-out nominal runs (false triggers)")
    parser.add_argument("--collisions", type=int, default=60, help="collision episodes, each run off and on")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--calibration", default=str(DEFAULT_REFLEX), help="the reflex's thresholds (JSON)")
    parser.add_argument("--plot", type=Path, default=Path("docs/images/reflex_tradeoff.png"), help="trade-off plot")
    args = parser.parse_args()
    Thresholds.load(args.calibration)  # refuse a bad file before any work
    cpu_before = cpu_reference_s(REFERENCE)
    base = HELD_OUT + args.seed * 100_000
    jobs = [(ACTIONS[i % len(ACTIONS)], base + i, "success", False) for i in range(args.nominal)]
    for i in range(args.collisions):
        for stop in (False, True):
            jobs.append((COLLIDING[i % len(COLLIDING)], base + 50_000 + i, "collision", stop))
    results: dict[tuple, dict | None] = {}
    backend = "inline" if args.workers == 1 else "process"
    with pool.Pool(lambda: pool.make_backend(backend, args.workers, run)) as runs:
        for done in tqdm(
            runs.run(jobs, lambda job: (*job, args.calibration)), total=len(jobs), desc="reflex", unit="run"
        ):
            if done.error is not None:
                raise done.error
            results[done.job] = done.result
    requested = [results[j] for j in jobs[: args.nominal] if results[j] is not None]
    nominal = [r for r in requested if r["label"] == "success"]  # a nominal request can fail of its own
    false = [r for r in nominal if r["trigger"] is not None]
    failed = [r for r in requested if r["label"] != "success"]
    pairs = [
        (results[(a, s, i, False)], results[(a, s, i, True)])
        for a, s, i, stop in jobs[args.nominal :]
        if stop and results[(a, s, i, False)] is not None and results[(a, s, i, True)] is not None
    ]
    curves = tradeoff(nominal, [off for off, _ in pairs if off["touch_ratio"] is not None])
    plot(curves, args.plot)
    report = {
        "nominal": {
            "runs": len(nominal),
            "unreachable": args.nominal - len(requested),
            "failed_of_their_own": len(failed),
            "failed_of_their_own_caught": sum(r["trigger"] is not None for r in failed),
            "false_triggers": len(false),
            "false_trigger_rate": round(len(false) / len(nominal), 4) if nominal else None,
            "false_by": sorted(
                f"{r['action']}:{r['trigger']['phase']}/{r['trigger']['motion']}/{r['trigger']['signal']}"
                for r in false
            ),
        },
        "collision": collision_summary(pairs),
        "collision_by_action": {a: collision_summary([p for p in pairs if p[0]["action"] == a]) for a in COLLIDING},
        "tradeoff": {name: {k: v for k, v in c.items() if k not in ("false", "caught")} for name, c in curves.items()},
        "plot": str(args.plot),
        "goal": {"hit_displacement_cm_median_on_max": 1.0, "false_trigger_rate_max": 0.02},
        "calibration": args.calibration,
        "cpu_reference_s": [cpu_before, cpu_reference_s(REFERENCE)],
    }
    print(json.dumps(report))


if __name__ == "__main__":
    sys.exit(main())

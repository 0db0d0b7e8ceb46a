"""Can a joint-torque residual tell a collision from a nominal run, per phase? The reflex's de-risk.

    python benchmarks/torque_residual.py [--episodes 50] [--noise 0.1 0.3 1.0] [--seed 0] [--out docs/images]

Runs `--episodes` nominal and as many collision episodes (the paper's actions that can collide, in turn; no
camera or microphone) and logs, every control tick (240 Hz), the right arm's torque residual: the torque
PyBullet applied at each joint, with Gaussian sensor noise of `--noise` N m, less Pinocchio's inverse dynamics
(RNEA) of the same arm at the measured q, dq and the finite-difference ddq, smoothed over 25 ms. Per phase (approach, manipulate, retreat), a nominal episode
scores the statistic's peak over the phase; a collision episode the peak within 0.25 s of the first touch of a
secondary object by the arm or by what it moves (ground truth from PyBullet's contact list: the label only,
never the detector's input), in the phase where that touch happened. Prints one JSON object: per noise level and phase, the ROC's
area and the true-positive rate at false-positive rates 2% and 5%, the episodes it rests on, and the median
nominal peak, for two statistics (`statistic`: the residual's level, and its change over 0.1 s); writes
`torque_residual_roc_<statistic>.png` (one panel per phase, one curve per noise level) to `--out`.
"""

from __future__ import annotations

import argparse
import json
import os
from collections import defaultdict
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402
from sklearn.metrics import roc_auc_score, roc_curve  # noqa: E402

from twin.execution import Execution  # noqa: E402
from twin.failures import causes_for, sample_failure  # noqa: E402

PHASES = ("approach", "manipulate", "retreat")
COLLIDING = ("push", "pick_place", "put_in_container", "stack_tower")
WINDOW_S = 0.25
SMOOTH_S = 0.025
CHANGE_S = 0.1
STATISTICS = ("level", "change")


def episode_trace(action: str, seed: int, intended: str) -> dict:
    """Per tick: time, phase, the noise-free residual (7,); and the first touch of a secondary (s or None)."""
    rng = np.random.default_rng([seed, 2])
    failure = sample_failure(action, intended, rng)
    execution = Execution(action, seed, failure=failure)
    world, robot, kin = execution.world, execution.robot, execution.kinematics
    client, joints = world.client, robot.arm_ids["right"]
    dt = world.config.timestep_s
    model, data = kin.model, kin.model.createData()
    secondaries = [world.body(name) for name in execution.scene.secondary]
    movers = [robot.id] + [world.body(name) for name in execution.scene.primaries]  # the arm and what it moves
    times, phases, residuals, touch = [], [], [], None
    previous = None
    try:
        while execution.step():
            states = client.getJointStates(robot.id, joints)
            q = np.array([s[0] for s in states])
            v = np.array([s[1] for s in states])
            applied = np.array([s[3] for s in states])
            if previous is not None:
                a = (v - previous) / dt
                expected = pin.rnea(model, data, q, v, a)
                times.append(world.time_s - execution.start_s)
                phases.append(execution.primitive.phase)
                residuals.append(applied - expected)
            previous = v
            if touch is None and any(client.getContactPoints(bodyA=m, bodyB=b) for m in movers for b in secondaries):
                touch = world.time_s - execution.start_s
        label = execution.outcome().label
    finally:
        execution.close()
    return {
        "t": np.array(times),
        "phase": np.array(phases, dtype=object),
        "residual": np.array(residuals).reshape(-1, len(joints)),
        "touch": touch,
        "label": label,
    }


def statistic(residual: np.ndarray, noise: float, rng: np.random.Generator, dt: float, kind: str) -> np.ndarray:
    """Per tick, over the joints, the largest of the noisy residual after a moving average over SMOOTH_S
    ("level"), or of its change over the last CHANGE_S ("change": blind to what the residual carries for a
    while, such as a held object's weight or a model error along the nominal motion)."""
    noisy = residual + rng.normal(0.0, noise, residual.shape)
    k = max(1, round(SMOOTH_S / dt))
    kernel = np.ones(k) / k
    smooth = np.stack([np.convolve(noisy[:, j], kernel, mode="same") for j in range(noisy.shape[1])], 1)
    if kind == "change":
        lag = max(1, round(CHANGE_S / dt))
        smooth = np.vstack([np.zeros((lag, smooth.shape[1])), smooth[lag:] - smooth[:-lag]])
    return np.abs(smooth).max(axis=1)


def scores(nominal: list[dict], collision: list[dict], noise: float, seed: int, dt: float, kind: str) -> dict:
    """Per phase: nominal peaks and collision peaks near the touch."""
    rng = np.random.default_rng(seed)
    out: dict[str, dict[str, list]] = {p: {"nominal": [], "collision": []} for p in PHASES}
    for trace in nominal:
        s = statistic(trace["residual"], noise, rng, dt, kind)
        for phase in PHASES:
            mask = trace["phase"] == phase
            if mask.any():
                out[phase]["nominal"].append(float(s[mask].max()))
    for trace in collision:
        if trace["touch"] is None:
            continue
        s = statistic(trace["residual"], noise, rng, dt, kind)
        near = (trace["t"] >= trace["touch"]) & (trace["t"] <= trace["touch"] + WINDOW_S)
        if not near.any():
            continue
        phase = trace["phase"][np.flatnonzero(near)[0]]
        if phase in out:
            out[phase]["collision"].append(float(s[near].max()))
    return out


def roc(phase_scores: dict) -> dict:
    neg, pos = phase_scores["nominal"], phase_scores["collision"]
    if len(neg) < 2 or len(pos) < 2:
        return {"nominal": len(neg), "collision": len(pos)}
    y = np.r_[np.zeros(len(neg)), np.ones(len(pos))]
    x = np.r_[neg, pos]
    fpr, tpr, _ = roc_curve(y, x)
    return {
        "nominal": len(neg),
        "collision": len(pos),
        "auc": round(float(roc_auc_score(y, x)), 3),
        "tpr_at_fpr_2pct": round(float(np.interp(0.02, fpr, tpr)), 3),
        "tpr_at_fpr_5pct": round(float(np.interp(0.05, fpr, tpr)), 3),
        "nominal_peak_median_nm": round(float(np.median(neg)), 3),
        "collision_peak_median_nm": round(float(np.median(pos)), 3),
        "curve": (fpr.round(4).tolist(), tpr.round(4).tolist()),
    }


def plot(results: dict, path: Path, kind: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(PHASES), figsize=(4 * len(PHASES), 3.8), sharey=True)
    for ax, phase in zip(axes, PHASES):
        for noise, per_phase in results.items():
            r = per_phase[phase]
            if "curve" in r:
                ax.plot(*r["curve"], label=f"noise {noise} N m (AUC {r['auc']})")
        ax.plot([0, 1], [0, 1], ":", color="grey")
        ax.set_title(phase if ax.lines[:-1] else f"{phase}: too few collisions")
        ax.set_xlabel("false-positive rate (nominal runs)")
        if ax.lines[:-1]:
            ax.legend(loc="lower right", fontsize=7)
    axes[0].set_ylabel("true-positive rate (collisions, 0.25 s)")
    fig.suptitle(f"Torque residual (applied - RNEA), largest joint, {kind}, per phase")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=50, help="nominal episodes, and as many collision ones")
    parser.add_argument("--noise", type=float, nargs="+", default=[0.1, 0.3, 1.0], help="torque noise, N m")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("docs/images"))
    args = parser.parse_args()
    nominal, collision, labels = [], [], defaultdict(int)
    for i in range(args.episodes):
        action = COLLIDING[i % len(COLLIDING)]
        seed = args.seed * 1_000_000 + i
        nominal.append(episode_trace(action, seed, "success"))
        if causes_for(action, "collision"):
            trace = episode_trace(action, seed + 500_000, "collision")
            labels[trace["label"]] += 1
            collision.append(trace)
    dt = 1.0 / 240.0
    results = {}
    for kind in STATISTICS:
        results[kind] = {}
        for noise in args.noise:
            per_phase = scores(nominal, collision, noise, args.seed, dt, kind)
            results[kind][str(noise)] = {phase: roc(per_phase[phase]) for phase in PHASES}
        plot(results[kind], args.out / f"torque_residual_roc_{kind}.png", kind)
    for per_noise in results.values():
        for per_phase in per_noise.values():
            for r in per_phase.values():
                r.pop("curve", None)
    touched = sum(t["touch"] is not None for t in collision)
    print(
        json.dumps(
            {
                "episodes": {"nominal": len(nominal), "collision": len(collision), "collision_touched": touched},
                "collision_labels": dict(labels),
                "roc": results,
                "plots": [str(args.out / f"torque_residual_roc_{kind}.png") for kind in STATISTICS],
            }
        )
    )


if __name__ == "__main__":
    main()

"""The reflex: thresholds from nominal peaks, its file, and a reflex stop in the full twin (emergency brake,
back-off, time to rest)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from twin import reflex_calibration
from twin.execution import Execution
from twin.labels import ACTIONS
from twin.reflex import Reflex, ReflexConfig, Thresholds, check_thresholds, thresholds_from_peaks
from twin.reflex_calibration import CalibrationConfig, nominal_peaks


def test_thresholds_are_the_largest_nominal_peak_times_the_margin() -> None:
    config = ReflexConfig(margin=2.0, min_runs=2)
    peaks = [
        ("push", {"approach/move_line/torque": 1.0, "manipulate/hold/audio": 3.0}),
        ("push", {"approach/move_line/torque": 1.5}),
    ]
    thresholds = thresholds_from_peaks(peaks, config)
    assert thresholds.get("push", "approach", "move_line", "torque") == 3.0
    # seen in one run only: no threshold of its own, its phase's fallback (the largest of the phase) serves
    assert "manipulate/hold/audio" not in thresholds.values["push"]
    assert thresholds.get("push", "manipulate", "hold", "audio") == 6.0
    assert thresholds.get("push", "manipulate", "move_line", "audio") == 6.0
    assert thresholds.get("push", "retreat", "move_line", "torque") is None  # never seen: never triggers
    assert thresholds.runs == {"push": 2}


def test_thresholds_file_round_trip_and_bad_files(tmp_path) -> None:
    thresholds = thresholds_from_peaks([("pour", {"approach/tilt/torque": 2.0})], ReflexConfig(signals=("torque",)))
    path = tmp_path / "reflex.json"
    thresholds.save(path)
    again = Thresholds.load(path)
    assert again.values == thresholds.values and again.config == thresholds.config
    with pytest.raises(ValueError, match="no thresholds for push, pick_place"):
        check_thresholds(again)
    (tmp_path / "other.json").write_text(json.dumps({"format": "something else"}))
    with pytest.raises(ValueError, match="other.json: not a reflex calibration file"):
        Thresholds.load(tmp_path / "other.json")
    with pytest.raises(ValueError, match="missing.json"):
        Thresholds.load(tmp_path / "missing.json")


@pytest.mark.parametrize(
    "field, value", [("signals", ("touch",)), ("signals", ()), ("margin", -1.0), ("backoff_m", float("nan"))]
)
def test_bad_reflex_config_is_refused_by_name(field, value) -> None:
    with pytest.raises(ValueError, match=f"ReflexConfig.{field}"):
        ReflexConfig(**{field: value})


def test_calibration_needs_a_run_of_every_action() -> None:
    with pytest.raises(ValueError, match="--episodes must be at least 5"):
        CalibrationConfig(episodes=3)


def test_calibration_leaves_out_nominal_requests_that_failed(monkeypatch) -> None:
    def fake_run(action, seed, config):  # seed 7: a nominal request the oracle judged a collision
        return (
            action,
            "collision" if seed == 7 else "success",
            {"manipulate/move_line/torque": 99.0 if seed == 7 else 4.0},
        )

    monkeypatch.setattr(reflex_calibration, "nominal_peaks", fake_run)
    config = CalibrationConfig(episodes=15, workers=1, reflex=ReflexConfig(min_runs=2, margin=1.5), progress=False)
    thresholds = reflex_calibration.calibrate(config)
    assert thresholds.discarded == {"pour": 1} and thresholds.runs["pour"] == 2
    assert thresholds.get("pour", "manipulate", "move_line", "torque") == pytest.approx(6.0)


def test_nominal_run_records_peaks_per_phase_motion_and_signal() -> None:
    action, label, peaks = nominal_peaks("push", 3, ReflexConfig())
    assert action == "push" and label == "success"
    phases = {key.split("/")[0] for key in peaks}
    signals = {key.split("/")[2] for key in peaks}
    assert phases == {"approach", "manipulate", "retreat"} and signals == {"torque", "audio"}
    assert all(np.isfinite(v) and v > 0 for v in peaks.values())


def zero_thresholds() -> Thresholds:
    """Thresholds that every tick exceeds: the reflex triggers at its first reading."""
    table = {f"{p}/*/torque": 0.0 for p in ("approach", "manipulate", "retreat")}
    return Thresholds(ReflexConfig(signals=("torque",), backoff_m=0.02), {a: dict(table) for a in ACTIONS})


def test_reflex_stop_brakes_on_the_emergency_limits_and_backs_off() -> None:
    execution = Execution("pick_place", 2)
    controller = execution.controller
    try:
        # into the straight descent onto the object
        while not (controller.motions and controller.motions[-1].name == "move_line" and controller.moving):
            assert execution.step()
        for _ in range(24):
            execution.step()
        reflex = Reflex(execution, None, zero_thresholds(), np.random.default_rng(0))
        event = None
        while event is None:
            execution.step()
            event = reflex.tick()
        execution.primitive.request_stop(backoff_m=reflex.config.backoff_m)
        assert (event.signal, event.phase, event.motion) == ("torque", "approach", "move_line")
        z_trigger = execution.kinematics.fk(execution.robot.arm_state("right")[0])[0][2]
        motions = len(controller.motions)
        while len(controller.motions) < motions + 2:  # the emergency stop, then the back-off
            execution.step()
            reflex.tick()
        assert controller.motions[motions].name == "stop"
        z_stopped = execution.kinematics.fk(controller.reference()[0])[0][2]
        while len(controller.motions) < motions + 3:  # the back-off has ended once the next motion begins
            execution.step()
            reflex.tick()
        z_backed = execution.kinematics.fk(execution.robot.arm_state("right")[0])[0][2]
        assert z_trigger - 0.01 < z_stopped < z_trigger  # it stops within a centimetre of going on down
        assert z_backed - z_stopped == pytest.approx(0.02, abs=0.004)  # and backs off up the way it came
        assert event.rest_ms is not None and event.rest_ms < 200.0
        assert reflex.tick() is None  # one trigger per attempt
        reflex.rearm()
        assert execution.primitive.phase == "retreat" and reflex.tick() is None  # the retreat it only watches
    finally:
        execution.close()


def test_reflex_reports_how_near_each_signal_came_without_reacting() -> None:
    execution = Execution("push", 3)
    table = {"approach/*/torque": 1e-3}
    reflex = Reflex(
        execution, None, Thresholds(ReflexConfig(signals=("torque",)), {"push": table}), np.random.default_rng(0)
    )
    try:
        for _ in range(30):
            execution.step()
            assert reflex.tick(react=False) is None
        assert reflex.ratios["torque"] > 1.0 and not reflex.triggered  # over its threshold, but only watching
    finally:
        execution.close()

"""The five primitives in the full twin: nominal success, determinism, stopping, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from policies.cli import main as cli_main
from twin.execution import Execution, ExecutionConfig, run_action
from twin.kinematics import IKError
from twin.labels import ACTIONS
from twin.oracle import tilt_deg
from twin.world import PhysicsError


@pytest.mark.parametrize("action", ACTIONS)
@pytest.mark.parametrize("seed", [1, 2])
def test_nominal_action_succeeds(action: str, seed: int) -> None:
    result = run_action(action, seed)
    assert result.success, result.detail
    assert list(result.phases) == ["approach", "manipulate", "retreat"]
    starts = [v[0] for v in result.phases.values()]
    assert starts == sorted(starts)
    for t0, t1 in result.phases.values():
        assert t1 > t0
    assert result.tracking["max_cartesian_error_m"] < 0.01  # measured, not assumed


def test_same_seed_same_final_poses() -> None:
    a = run_action("pick_place", 7)
    b = run_action("pick_place", 7)
    assert a.final_poses.keys() == b.final_poses.keys()
    for name in a.final_poses:
        np.testing.assert_allclose(a.final_poses[name], b.final_poses[name], atol=1e-6, err_msg=name)


@pytest.mark.parametrize("action, seed, into_manipulate_s", [("pick_place", 3, 0.5), ("pour", 0, 4.0)])
def test_stop_mid_action_retreats_safely(action, seed, into_manipulate_s) -> None:
    """Stopping while carrying (pick_place) or while the cup is tilted over the target (pour)."""
    execution = Execution(action, seed)
    try:
        while execution.primitive.phase != "manipulate":
            assert execution.step()
        stop_at = execution.world.time_s + into_manipulate_s
        while execution.world.time_s < stop_at:
            execution.step()
        moving_q, _ = execution.robot.arm_state("right")
        execution.primitive.request_stop()
        while execution.step():
            pass
        result = execution.result()
        q, dq = execution.robot.arm_state("right")
        assert result.stopped
        assert "retreat" in result.phases
        np.testing.assert_allclose(q, execution.context.ready_q, atol=0.02)  # back at the ready pose
        assert np.abs(dq).max() < 0.05  # at rest, not jerking
        assert np.abs(moving_q - q).max() > 0.05  # it really moved away from where it was stopped
        if action == "pour":  # the cup comes upright, goes back to its place and keeps what it did not pour
            world, scene = execution.world, execution.scene
            assert tilt_deg(world.pose(scene.primary)[1]) < 10.0
            kept = scene.particles_inside(world, scene.primary)
            assert kept.any() and (kept | scene.particles_inside(world, scene.target)).all()
    finally:
        execution.close()


def test_unreachable_target_raises_typed_ik_error() -> None:
    execution = Execution("push", 0)
    try:
        execution.primitive.targets.object_position = np.array([2.5, -2.0, 0.65])
        execution.primitive.targets.goal_position = np.array([2.6, -2.0, 0.65])
        with pytest.raises(IKError) as info:
            while execution.step():
                pass
        assert info.value.position_error_m > 0.1
        assert "mm" in str(info.value)
    finally:
        execution.close()


def test_physics_blow_up_is_reported_not_recorded() -> None:
    execution = Execution("push", 0)
    try:
        body = execution.world.body(execution.scene.primary)
        execution.world.client.resetBasePositionAndOrientation(body, [0.7, -0.2, 80.0], [0, 0, 0, 1])
        with pytest.raises(PhysicsError, match="left the world"):
            for _ in range(200):
                execution.step()
    finally:
        execution.close()


def test_unknown_action_lists_the_valid_ones(capsys) -> None:
    with pytest.raises(ValueError, match="valid actions: push, pick_place, pour"):
        run_action("juggle", 0)
    with pytest.raises(SystemExit):
        cli_main(["act", "--action", "juggle"])
    assert "valid actions: push, pick_place, pour, put_in_container, stack_tower" in capsys.readouterr().err
    assert cli_main(["act", "--action", "push", "--seed", "-1"]) == 2
    assert "fino-twin act: seed must be >= 0, got -1" in capsys.readouterr().err


def test_act_json_prints_one_object(capsys) -> None:
    assert cli_main(["act", "--action", "push", "--seed", "4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"action", "seed", "success", "phases", "duration_s"} <= out.keys()
    assert out["action"] == "push" and out["seed"] == 4


def test_execution_config_is_respected() -> None:
    slow = ExecutionConfig()
    slow.params.line_speed_m_s = 0.06
    fast = run_action("push", 5)
    slower = run_action("push", 5, slow)
    assert slower.duration_s > fast.duration_s

"""benchmarks.sim.guard_sweep: the episode rows, the table, and the exit status."""

from __future__ import annotations

import json

import pytest

from benchmarks.sim import guard_sweep

ROW_KEYS = {"object", "policy", "seed", "boundary", "steps", "planned_steps", "coverage",
            "path_length_m", "stop_reason", "sim_failure", "failure_cause", "failure_step",
            "failure_detail", "failure_pose", "end_pose", "max_inverted_elements", "has_holes",
            "presses_over_holes", "points_in_holes", "wall_time_s", "steps_per_s"}
POSE_KEYS = {"pose_uv", "point_m", "normal_tilt_deg", "hole_fraction", "turn_deg", "move_uv",
             "tool_pose"}


def sweep(tmp_path, capsys, *argv: str) -> tuple[int, dict, str]:
    path = tmp_path / "sweep.json"
    rc = guard_sweep.main([*argv, "--json", str(path), "--no-progress"])
    return rc, json.loads(path.read_text()), capsys.readouterr().out


def test_short_mujoco_sweep_reports_every_episode(tmp_path, capsys) -> None:
    rc, result, out = sweep(tmp_path, capsys, "--objects", "plate", "--policies", "random",
                            "zigzag", "--steps", "5", "--seeds", "2", "--plan-steps", "4")
    assert rc == 0 and result["failed"] == 0 and result["contact"] == "mujoco"
    assert result["random_turn_deg"] == 45.0 and result["seeds"] == [0, 1]
    assert result["contact_config"]["backend"] == "mujoco"
    assert len(result["code"]["sim_digest"]) == 16 and len(result["commit"]) >= 40
    rows = result["episodes"]
    assert [(r["policy"], r["seed"]) for r in rows] == [("random", 0), ("random", 1),
                                                         ("zigzag", 0)]
    for r in rows:
        assert set(r) == ROW_KEYS
        assert r["sim_failure"] is False and r["failure_cause"] is None
        assert r["failure_step"] is None and r["failure_detail"] is None
        assert r["failure_pose"] is None and set(r["end_pose"]) == POSE_KEYS
        assert len(r["end_pose"]["tool_pose"]) == 7 and r["stop_reason"] == "max_steps"
        assert isinstance(r["max_inverted_elements"], int) and r["max_inverted_elements"] >= 0
        assert r["has_holes"] is False
        assert r["presses_over_holes"] == 0 and r["points_in_holes"] == 0
        assert 0 < r["coverage"] <= 1
    assert [r["steps"] for r in rows] == [5, 5, 4]
    assert rows[0]["planned_steps"] is None and rows[2]["planned_steps"] > 4
    assert rows[0]["end_pose"]["pose_uv"] != rows[1]["end_pose"]["pose_uv"]  # seeds differ
    assert abs(rows[0]["end_pose"]["turn_deg"]) <= 45.0 + 1e-9
    assert "| plate | zigzag | 0 | 4/" in out and "all 3 episodes passed the guard" in out


def test_a_guard_failure_is_reported_and_exits_1(tmp_path, capsys) -> None:
    # a tracking bound no handle can hold: the guard fires on the first check
    rc, result, out = sweep(tmp_path, capsys, "--objects", "plate", "--policies", "random",
                            "--steps", "5", "--set", "contact.max_tracking_error=1e-9")
    assert rc == 1 and result["failed"] == 1
    assert result["overrides"] == ["contact.max_tracking_error=1e-9"]
    (r,) = result["episodes"]
    assert r["sim_failure"] is True and r["failure_cause"] == "tracking"
    assert r["stop_reason"] == "sim_failure" and r["failure_step"] == r["steps"] < 5
    assert "mm" in r["failure_detail"] and r["end_pose"] is None
    assert set(r["failure_pose"]) == POSE_KEYS and len(r["failure_pose"]["pose_uv"]) == 3
    assert f"plate/random seed 0: tracking at step {r['failure_step']}" in out
    assert "1 of 1 episodes failed the guard" in out


def test_door_plans_keep_out_of_the_window(tmp_path, capsys) -> None:
    rc, result, out = sweep(tmp_path, capsys, "--objects", "car_door_wide_window", "--policies",
                            "zigzag", "spiral", "--contact", "footprint")
    assert rc == 0
    rows = result["episodes"]
    assert [r["boundary"] for r in rows] == ["square", "disk"]
    for r in rows:
        assert r["has_holes"] and r["stop_reason"] == "policy_done"
        assert r["steps"] == r["planned_steps"] > 300  # the whole plan
        assert r["points_in_holes"] == 0 and r["presses_over_holes"] == 0
        assert r["max_inverted_elements"] is None  # no tetrahedra outside MuJoCo


def test_failed_counts_errors_and_guard_failures() -> None:
    assert guard_sweep.failed({"sim_failure": True})
    assert guard_sweep.failed({"error": "no plan"})
    assert not guard_sweep.failed({"sim_failure": False})
    rows = [{"object": "plate", "policy": "random", "seed": 0, "error": "no plan"}]
    assert "1 of 1 episodes failed the guard" in guard_sweep.summary(rows)
    assert "| plate | random | 0 |  |  | error | no plan |" in guard_sweep.table(rows)


@pytest.mark.parametrize("argv", [["--objects", "bowl0"], ["--steps", "0"],
                                  ["--plan-steps", "-1"], ["--set", "contact.no_such_key=1"]])
def test_bad_input_exits_2_with_one_line(argv, capsys) -> None:
    with pytest.raises(SystemExit) as info:
        guard_sweep.main([*argv, "--no-progress"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1

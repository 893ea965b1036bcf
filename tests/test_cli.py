"""The ``swarm`` command line, run as a user would, in a child process."""

import subprocess
import sys

import pytest

TIMEOUT_S = 60


def _swarm(*args):
    return subprocess.run(
        [sys.executable, "-m", "swarm_cli", *args],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        check=False,
    )


def test_help_lists_subcommands():
    out = _swarm("--help")
    assert out.returncode == 0
    for command in ("demo", "scenario", "sitl", "gcs", "agent", "up", "mission", "log", "ping"):
        assert command in out.stdout


def test_offline_demo_prints_measured_and_predicted_distances():
    out = _swarm("demo", "--offline")
    assert out.returncode == 0, out.stderr
    assert "delta = sqrt(c ln(b/a)) = 9.3629 m" in out.stdout
    rows = [
        line.split() for line in out.stdout.splitlines() if line.strip().startswith(("1-", "2-"))
    ]
    assert len(rows) == 3
    for row in rows:
        assert float(row[2]) == pytest.approx(9.3629, rel=0.01)  # final distance
    assert "all pairs within 1% of delta" in out.stdout


def test_scenario_list_and_check():
    out = _swarm("scenario", "list")
    assert out.returncode == 0
    assert {line.split()[0] for line in out.stdout.splitlines()} >= {"case1", "case5"}
    out = _swarm("scenario", "check", "case4")
    assert out.returncode == 0
    assert "2 obstacles" in out.stdout


def test_bad_scenario_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        "[run]\nduration_s = 10\n[gains]\nk_xmax = 1\n[agents]\npositions_enu_m = [[0, 0, 0]]\n"
    )
    out = _swarm("scenario", "check", str(bad))
    assert out.returncode == 2
    assert "k_xmax" in out.stderr
    assert "bad.toml" in out.stderr
    assert "Traceback" not in out.stderr


def test_unknown_scenario_name():
    out = _swarm("demo", "--offline", "--scenario", "case9")
    assert out.returncode == 2
    assert "case9" in out.stderr


def test_scenario_run_writes_trajectory_and_summary(tmp_path):
    import json

    import numpy as np

    out = _swarm("scenario", "run", "case5", "--out", str(tmp_path / "run"), "--npz")
    assert out.returncode == 0, out.stderr
    assert "real-time factor" in out.stdout
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["backend"] == "quad"
    assert summary["distance_to_goal_m"] < 1.0
    data = np.load(tmp_path / "run" / "trajectory.npz")
    assert data["pos_enu_m"].shape == (801, 3, 3)  # 40 s at 20 Hz, and the start
    assert data["rotor_n"].shape == (801, 3, 4)
    assert data["pair_potential"].shape == (801, 3)  # J_ij per pair, b c / 2 out of range
    assert data["pairs"].tolist() == [[0, 1], [0, 2], [1, 2]]
    assert data["centre_enu_m"].shape == (801, 3)
    assert data["k_pot"].shape == (801, 3)
    assert not list((tmp_path / "run").glob("*.part"))
    assert (tmp_path / "run" / "run.mcap").stat().st_size > 10_000


def test_scenario_run_point_mass_and_norm_override():
    out = _swarm("scenario", "run", "case2", "--backend", "point-mass", "--saturation", "norm")
    assert out.returncode == 0, out.stderr
    line = next(x for x in out.stdout.splitlines() if "off the straight line" in x)
    assert float(line.split()[4]) < 1.0


def test_scenario_reproduce_prints_every_case():
    out = _swarm("scenario", "reproduce")
    assert out.returncode == 0, out.stderr
    for case in ("I:", "II-a", "II-b", "II-c", "III", "IV-a", "IV-b", "V-a", "V-b", "Rec. 5"):
        assert f"| {case}" in out.stdout

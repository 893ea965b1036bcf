"""Path missions offline: scenario files with [[path]], flown and recorded (issue 17).

The acceptance figures of a three-leg path: the outer loop's command never reaches
its limit (the A-to-B case it is compared with sits on it), and the swarm centre
stays within a stated cross-track bound of the path.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from flightlog.analysis import path_figures
from flightlog.logfile import read_run
from scenarios import ScenarioError, list_missions, list_scenarios, load_scenario
from scenarios.record import recorded_run
from scenarios.runner import begin_path, run_scenario

CROSS_TRACK_BOUND_M = 0.5
"""The centre of Case II-a's swarm stays this close to a 3 m/s path (quad backend)."""


@pytest.fixture(scope="module")
def three_legs():
    return load_scenario("path_three_legs")


def test_the_path_scenarios_ship_apart_from_the_papers_cases():
    assert "path_three_legs" in list_missions()
    assert not set(list_missions()) & set(list_scenarios())
    assert all(name.startswith("case") for name in list_scenarios())


def test_a_path_scenario_ends_at_its_last_waypoint(three_legs):
    s = three_legs
    assert s.path is not None
    assert len(s.path.waypoints) == 3
    np.testing.assert_array_equal(s.goal.position_enu_m, s.path.waypoints[-1].position_enu_m)
    assert s.path.waypoints[1].speed_mps == 2.0
    assert s.path.waypoints[2].loiter_s == 5.0


@pytest.mark.parametrize("backend", ["quad", "point-mass"])
def test_three_legs_never_saturate_and_keep_to_the_path(three_legs, backend):
    s = three_legs
    tr = run_scenario(s, backend=backend)
    limit = s.params.saturation.outer_max_mps
    # per-axis tanh: |outer| stays at the reference's own pace, far from 6 m/s
    assert np.abs(tr.outer_enu_mps).max() < 0.6 * limit
    ref = begin_path(s.path, s.state.pos_enu_m, s.params)
    fig = path_figures(tr, ref)
    assert fig["max_cross_track_m"] < CROSS_TRACK_BOUND_M
    assert fig["path_legs"] == 3
    end = tr.centre_enu_m[-1]
    assert np.linalg.norm(end - s.goal.position_enu_m) < 0.5


def test_the_a_to_b_case_it_is_compared_with_sits_on_the_limit():
    s = load_scenario("case2")
    tr = run_scenario(s, backend="point-mass", duration_s=20.0)
    assert np.abs(tr.outer_enu_mps).max() > 0.99 * s.params.saturation.outer_max_mps


def test_a_recorded_path_run_carries_the_path_in_mission_scene_and_metrics(three_legs, tmp_path):
    path = tmp_path / "run.mcap"
    recorded_run(three_legs, path, backend="point-mass", duration_s=30.0)
    run = read_run(path)
    mission_path = run.mission["path"]
    assert len(mission_path["waypoints"]) == 3
    assert mission_path["length_m"] == pytest.approx(236.1, abs=0.5)
    assert len(mission_path["polyline_enu_m"]) > 50
    scene_ids, metrics = set(), []
    with path.open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(
            topics=["/swarm/scene", "/swarm/metrics"]
        ):
            body = json.loads(message.data)
            if channel.topic == "/swarm/scene":
                scene_ids |= {e["id"] for e in body["entities"]}
            else:
                metrics.append(body["path"])
    assert {"path", "reference"} <= scene_ids
    assert np.nanmax(run.metrics["path_cross_track_m"]) < CROSS_TRACK_BOUND_M  # read back
    assert metrics[0]["leg"] == 0
    assert max(m["cross_track_m"] for m in metrics) < CROSS_TRACK_BOUND_M
    # 30 s in, the reference is on the first leg, 60-odd metres along
    assert metrics[-1]["along_m"] > 50.0


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ("[goal]\nposition_enu_m = [1.0, 0, 0]\n", "give \\[goal\\] or \\[\\[path\\]\\], not both"),
        ("[[path]]\nposition = [1.0, 0, 0]\n", r"\[\[path\]\] number 2.*unknown key 'position'"),
        ("[path_shaping]\ncruise_mps = 0.0\n", r"\[path_shaping\].*cruise_mps must be > 0"),
    ],
)
def test_a_bad_path_table_is_refused_by_name(tmp_path, extra, match):
    text = (
        "[run]\nduration_s = 10.0\n\n[[path]]\nposition_enu_m = [10.0, 0, 5]\n\n"
        + extra
        + "\n[agents]\npositions_enu_m = [[0.0, 0.0, 5.0]]\n"
    )
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ScenarioError, match=match):
        load_scenario(f)


def test_path_shaping_without_a_path_is_refused(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text(
        "[run]\nduration_s = 10.0\n[path_shaping]\ncruise_mps = 2.0\n"
        "[agents]\npositions_enu_m = [[0.0, 0.0, 5.0]]\n"
    )
    with pytest.raises(ScenarioError, match="without a"):
        load_scenario(f)

"""The Foxglove layout: it names only topics, fields and frames a recorded run has,
and ``swarm log layout`` writes it whole or reports one clear error."""

import errno
import json
import math
import os

import pytest
from mcap.reader import make_reader

from flightlog.foxglove import WORLD
from flightlog.foxglove_layout import layout_json, swarm_layout
from flightlog.recorder import (
    TOPIC_EVENTS,
    TOPIC_METRICS,
    TOPIC_MISSION,
    TOPIC_POSES,
    TOPIC_SCENE,
    TOPIC_TF,
)
from scenarios import load_scenario
from scenarios.record import recorded_run
from swarm_cli.main import main

PANEL_SCHEMAS = {
    "Log": {"foxglove.Log"},
    "Map": {"foxglove.LocationFix"},
}
"""Panels that take one kind of message, and that kind."""
THREE_DEE_SCHEMAS = {"foxglove.SceneUpdate", "foxglove.PosesInFrame"}
FRAME_KEYS = ("followTf", "fixedFrame", "enuFrameId", "frameId")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A short point-mass run of case2: {topic: (schema name, [messages])}."""
    path = tmp_path_factory.mktemp("layout") / "run.mcap"
    recorded_run(
        load_scenario("case2"),
        path,
        backend="point-mass",
        duration_s=3.0,
        start_ns=1_700_000_000_000_000_000,
    )
    topics: dict[str, tuple[str, list[dict]]] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            entry = topics.setdefault(channel.topic, (schema.name, []))
            entry[1].append(json.loads(message.data))
    return topics


@pytest.fixture(scope="module")
def layout():
    return json.loads(layout_json())


def _walk(node):
    """Every (key, value) pair of a JSON tree, depth first."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield k, v
            yield from _walk(v)
    elif isinstance(node, list):
        for v in node:
            yield from _walk(v)


def _panels(node):
    return [v for _, v in _walk({"root": node}) if isinstance(v, dict) and v.get("type") == "panel"]


def _named_paths(node) -> set[str]:
    """Every topic or message path the layout names: keys and string values that start with /."""
    named = set()
    for k, v in _walk(node):
        if k.startswith("/"):
            named.add(k)
        if isinstance(v, str) and v.startswith("/"):
            named.add(v)
    return named


def _split(path: str) -> tuple[str, list[str]]:
    """'/swarm/metrics.min_separation_m' -> ('/swarm/metrics', ['min_separation_m'])."""
    topic, _, fields = path.partition(".")
    return topic, [f for f in fields.split(".") if f]


def test_the_json_is_a_layout(layout):
    assert layout["version"] == 1
    assert layout["content"]["type"] == "split"
    kinds = sorted(p["panelType"] for p in _panels(layout["content"]))
    assert kinds == ["Log", "Map", "Plot", "Plot", "Plot", "RawMessages", "ThreeDee"]
    assert all(p.get("title") for p in _panels(layout["content"]))
    # the SDK's own serialisation, only indented
    assert layout == json.loads(swarm_layout().to_json())


def test_every_topic_it_names_is_recorded(layout, recorded):
    named = _named_paths(layout)
    topics = {_split(p)[0] for p in named}
    assert topics == {TOPIC_SCENE, TOPIC_POSES, TOPIC_METRICS, TOPIC_EVENTS, TOPIC_MISSION}
    missing = topics - set(recorded)
    assert not missing, f"the layout names topics the recorder never wrote: {missing}"


def test_every_plotted_field_is_a_number_in_the_recorded_messages(layout, recorded):
    paths = [
        s["value"]
        for p in _panels(layout["content"])
        if p["panelType"] == "Plot"
        for s in p["config"]["paths"]
    ]
    fields = {_split(v)[1][0] for v in paths}
    assert fields == {
        "distance_to_goal_m",
        "min_separation_m",
        "formation_error_m",
        "total_potential",
    }
    for value in paths:
        topic, path = _split(value)
        assert topic == TOPIC_METRICS
        messages = recorded[topic][1]
        for m in messages:
            for f in path:
                assert f in m, f"{value}: {f} missing from a recorded {topic} message"
                m = m[f]
            assert m is None or isinstance(m, int | float)
        last = messages[-1]
        for f in path:
            last = last[f]
        assert isinstance(last, int | float), value
        assert math.isfinite(last), value


def test_each_panel_gets_the_schema_it_draws(layout, recorded):
    for panel in _panels(layout["content"]):
        config = panel["config"]
        if panel["panelType"] == "ThreeDee":
            assert config["topics"], "a 3D panel showing no topic"
            for topic, settings in config["topics"].items():
                assert settings["visible"] is True
                assert recorded[topic][0] in THREE_DEE_SCHEMAS, topic
        elif panel["panelType"] == "Log":
            assert recorded[config["topicToRender"]][0] in PANEL_SCHEMAS["Log"]
        elif panel["panelType"] == "RawMessages":
            assert recorded[config["topicPath"]][0] == "swarm.Mission"
        elif panel["panelType"] == "Map":
            # The Map panel draws every LocationFix topic that is not disabled: the
            # per-vehicle fixes need no ids in the layout, and none may be switched off.
            assert not config.get("disabledTopics")
            fixes = [t for t, (schema, _) in recorded.items() if schema in PANEL_SCHEMAS["Map"]]
            assert sorted(fixes) == ["/vehicles/1/fix", "/vehicles/2/fix", "/vehicles/3/fix"]


def test_its_frames_are_the_recorded_ones(layout, recorded):
    frames = {v for k, v in _walk(layout) if k in FRAME_KEYS}
    assert frames == {WORLD}
    tf_frames = {
        f
        for m in recorded[TOPIC_TF][1]
        for t in m["transforms"]
        for f in (t["parent_frame_id"], t["child_frame_id"])
    }
    assert frames <= tf_frames
    assert {m["frame_id"] for m in recorded[TOPIC_POSES][1]} == {WORLD}
    three_dee = next(p for p in _panels(layout["content"]) if p["panelType"] == "ThreeDee")
    assert three_dee["config"]["followTf"] == three_dee["config"]["fixedFrame"] == WORLD


def test_cli_writes_the_same_json_to_a_file_and_to_stdout(tmp_path, capsys):
    out = tmp_path / "swarm.json"
    out.write_text("old content, longer than nothing " * 500)
    assert main(["log", "layout", "-o", str(out)]) == 0
    assert out.read_text() == layout_json()
    assert capsys.readouterr().out.strip() == str(out)
    assert sorted(os.listdir(tmp_path)) == ["swarm.json"]  # no temporary file left
    assert main(["log", "layout"]) == 0
    assert capsys.readouterr().out == layout_json()


@pytest.mark.parametrize("where", ["missing_dir", "a_directory"])
def test_cli_bad_out_path_is_one_line_and_exit_2(tmp_path, capsys, where):
    (tmp_path / "a_directory").mkdir()
    target = tmp_path / "missing_dir" / "x.json" if where == "missing_dir" else tmp_path / where
    before = sorted(p.name for p in tmp_path.rglob("*"))
    assert main(["log", "layout", "-o", str(target)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("swarm log: error: cannot write the layout to ")
    assert str(target) in lines[0]
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing half-written


def test_cli_failed_write_keeps_the_old_file(tmp_path, capsys, monkeypatch):
    out = tmp_path / "swarm.json"
    out.write_text("the operator's edited layout")

    def full_disk(src, dst):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "replace", full_disk)
    assert main(["log", "layout", "-o", str(out)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [f"swarm log: error: cannot write the layout to {out}: No space left on device"]
    assert out.read_text() == "the operator's edited layout"
    assert sorted(os.listdir(tmp_path)) == ["swarm.json"]


def test_cli_writes_through_a_link_and_into_a_device(tmp_path, capsys):
    real = tmp_path / "real.json"
    real.write_text("old")
    (tmp_path / "link.json").symlink_to(real)
    assert main(["log", "layout", "-o", str(tmp_path / "link.json")]) == 0
    assert (tmp_path / "link.json").is_symlink()  # the link kept, its file replaced
    assert real.read_text() == layout_json()
    capsys.readouterr()
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full on this machine")
    # a device is written in place (never renamed over), and its failure is one line
    assert main(["log", "layout", "-o", "/dev/full"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [
        "swarm log: error: cannot write the layout to /dev/full: No space left on device"
    ]

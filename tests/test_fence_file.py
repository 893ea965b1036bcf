"""``swarm gcs|up --fence FILE``: a fence record or a QGroundControl plan's geoFence, read
by the flags' wiring (swarm_cli.serving.fence_of); a bad file is an error naming it."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from gcs.fence import Fence, FenceError
from swarm_cli.serving import fence_of

DATA = Path(__file__).parent / "data"


def args(fence=None, radius=500.0, alt=120.0):
    return argparse.Namespace(fence=fence, geofence_radius=radius, geofence_alt=alt)


def test_without_a_file_the_fence_is_the_circle_and_ceiling_of_the_flags():
    fence = fence_of(args(radius=300.0, alt=60.0))
    assert fence == Fence.cylinder(300.0, 60.0)


def test_a_fence_record_is_read_as_get_fence_gives_it(tmp_path):
    record = Fence.cylinder(250.0, 40.0).to_record()
    f = tmp_path / "fence.json"
    f.write_text(json.dumps(record))
    assert fence_of(args(str(f))).to_record() == record


def test_a_plans_geofence_is_taken_within_the_flags_limits():
    fence = fence_of(args(str(DATA / "short_field.plan"), radius=450.0, alt=70.0))
    assert [z.inclusion for z in fence.zones] == [True, False]
    assert (fence.radius_m, fence.alt_max_m) == (450.0, 70.0)


@pytest.mark.parametrize(
    ("text", "named"),
    [
        (None, "cannot read it"),
        ("{not json", "not JSON"),
        ('{"radius_m": -5}', "radius_m"),
        ('{"colour": "red"}', "colour"),
    ],
)
def test_a_bad_fence_file_is_refused_naming_the_file(tmp_path, text, named):
    f = tmp_path / "fence.json"
    if text is not None:
        f.write_text(text)
    with pytest.raises(FenceError, match=named) as info:
        fence_of(args(str(f)))
    assert str(f) in str(info.value)

"""The geofence's geometry: what is inside, what is refused, and what its errors say."""

import numpy as np
import pytest

from gcs.geofence import Geofence, GeofenceError
from swarm_core import ObstacleSet, Sphere


def test_cylinder_and_box_contain_what_they_should():
    c = Geofence(radius_m=100.0, max_alt_m=50.0)
    points = [
        [0.0, 0.0, 10.0],
        [70.0, 70.0, 10.0],  # 99 m out
        [71.0, 71.0, 10.0],  # 100.4 m out
        [0.0, 0.0, 51.0],  # too high
        [0.0, 0.0, -0.05],  # a landed vehicle a few cm under home's estimate
        [0.0, 0.0, -11.0],  # below FENCE_ALT_MIN's default
    ]
    np.testing.assert_array_equal(c.inside(points), [True, True, False, False, True, False])
    b = Geofence(shape="box", half_east_m=10.0, half_north_m=20.0, max_alt_m=50.0)
    np.testing.assert_array_equal(
        b.inside([[9.0, 19.0, 1.0], [11.0, 0.0, 1.0], [0.0, 21.0, 1.0]]), [True, False, False]
    )
    assert "10 m east" in b.describe()
    assert "-10 to 50 m up" in b.describe()


def test_goals_and_obstacles_outside_are_refused_by_name():
    fence = Geofence(radius_m=100.0)
    fence.check_goal([10.0, 10.0, 10.0])
    with pytest.raises(GeofenceError, match=r"goal \[200.0, 0.0, 10.0\].*outside"):
        fence.check_goal([200.0, 0.0, 10.0])
    with pytest.raises(GeofenceError, match="obstacle"):
        fence.check_obstacles(ObstacleSet((Sphere(centre_enu_m=(150.0, 0.0, 5.0), radius_m=2.0),)))


@pytest.mark.parametrize(
    ("kw", "named"),
    [
        ({"shape": "dome"}, "shape"),
        ({"radius_m": 0.0}, "radius_m"),
        ({"max_alt_m": float("nan")}, "max_alt_m"),
        ({"min_alt_m": 130.0}, "min_alt_m"),
        ({"min_alt_m": float("-inf")}, "min_alt_m"),
    ],
)
def test_bad_settings_are_refused_naming_the_field(kw, named):
    with pytest.raises(GeofenceError, match=named):
        Geofence(**kw)

"""Both saturation modes respect their bound; ``norm`` keeps the direction."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm_core.outer_loop import saturate

vectors = arrays(np.float64, (5, 3), elements=st.floats(-1e4, 1e4, allow_nan=False))
limits = st.floats(0.1, 50.0)


@given(vectors, limits)
def test_per_axis_bounds_each_axis(v, limit):
    out = saturate(v, "per_axis", limit)
    assert np.all(np.abs(out) <= limit * (1 + 1e-12))
    assert np.all(np.sign(out) * np.sign(v) >= 0)  # never flips (tiny values may round to 0)


@given(vectors, limits)
def test_norm_bounds_the_magnitude_and_keeps_direction(v, limit):
    out = saturate(v, "norm", limit)
    speed = np.linalg.norm(out, axis=1)
    assert np.all(speed <= limit * (1 + 1e-12))
    moving = np.linalg.norm(v, axis=1) > 1e-9
    cross = np.linalg.norm(np.cross(out[moving], v[moving]), axis=1)
    assert np.all(cross <= 1e-9 * np.linalg.norm(v[moving], axis=1) * (speed[moving] + 1e-300))
    assert np.all(np.einsum("ij,ij->i", out[moving], v[moving]) > 0)


def test_per_axis_bends_to_45_degrees_and_norm_does_not():
    v = np.array([[300.0, 100.0, 0.0]])  # goal far away, 18 degrees off the x axis
    per_axis = saturate(v, "per_axis", 6.0)[0]
    norm = saturate(v, "norm", 6.0)[0]
    assert np.degrees(np.arctan2(per_axis[1], per_axis[0])) > 44.0
    assert np.arctan2(norm[1], norm[0]) == pytest.approx(np.arctan2(100.0, 300.0), abs=1e-12)
    assert np.linalg.norm(norm) <= 6.0 * (1 + 1e-12)


def test_small_commands_pass_almost_unchanged():
    v = np.array([[0.01, -0.02, 0.005]])
    for mode in ("per_axis", "norm"):
        np.testing.assert_allclose(saturate(v, mode, 6.0), v, rtol=1e-5)
    assert np.all(saturate(np.zeros((1, 3)), "norm", 6.0) == 0.0)


@given(vectors, limits)
def test_clip_norm_is_exact_below_the_limit_and_bounds_above(v, limit):
    from swarm_core.outer_loop import clip_norm

    out = clip_norm(v, limit)
    speed = np.linalg.norm(v, axis=1)
    below = speed <= limit
    np.testing.assert_array_equal(out[below], v[below])
    assert np.all(np.linalg.norm(out, axis=1) <= limit * (1 + 1e-12))
    above = ~below
    scaled_back = out[above] * speed[above, None] / limit
    np.testing.assert_allclose(scaled_back, v[above], rtol=1e-9, atol=1e-12)

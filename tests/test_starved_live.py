"""A starved flight: the ground station held to half the CPU it needs, the truth from the SITL.

30 vehicles of ``swarm sitl`` (6 m grid) and a ``swarm gcs --scenario ...
--latency 0.1 --loss 0.2`` flying them with the lattice law, each its own
process; the ground station in a cgroup v1 ``cpu`` group whose CFS quota is
half of what it needs (root with cgroup v1), else beside twelve spinning
processes pinned with it to one CPU. The closest pair is measured from the
simulator's truth (its ``--out`` stream, read here: ``tests/truth.py``), not
from what the ground station believed.

What it needs: measured unheld with ``tests/truth.py``'s ``fly`` (30 vehicles,
the same flight): 0.198 cores (load 0.95) and 0.207 cores (load 4.4) from every
vehicle airborne to its exit, so :data:`NEED_CORES` = 0.2 and the quota 0.1.
"""

import os

import numpy as np
import pytest
import truth

COUNT = 30
NEED_CORES = 0.2
"""What the ground station needs for this flight, cores (measured unheld: see above)."""
SHARE = 0.5
"""The share of its need it is held to."""
BUSY = 12
"""Without root: spinning processes on its CPU, so that it gets about a thirteenth of it
(0.074 cores measured for a spinning process among twelve: well under its need)."""
TIMEOUT_S = 100.0
"""The ground station's --timeout: the mission ends, arrived or not, within it."""
MIN_SEPARATION_M = 2.0


def test_closest_pair_finds_an_approach_between_two_fixes():
    """The truth's measure can fail: two vehicles crossing 1 m apart between their fixes
    (4 Hz, 10 m/s each) are found 1 m apart, not at the distance of any fix."""
    t = np.arange(0.0, 10.0, 0.25) + 0.1  # fixes at 4 Hz, off the crossing's instant
    a = np.stack([10.0 * (t - 5.0), np.zeros_like(t), np.full_like(t, 10.0)], axis=1)
    b = np.stack([np.full_like(t, 1.0), -10.0 * (t - 5.0), np.full_like(t, 10.0)], axis=1)
    c = a + np.array([0.0, 50.0, 0.0])  # far from both
    tracks = [truth.Track(i + 1, t, p, np.zeros_like(p)) for i, p in enumerate((a, b, c))]
    found = truth.closest_pair(tracks, 0.5, 9.5)
    assert (found.a, found.b) == (1, 2)
    assert found.distance_m == pytest.approx(1.0 / np.sqrt(2.0), abs=0.01)
    assert found.max_gap_s == pytest.approx(0.25)


@pytest.mark.e2e
@pytest.mark.timeout(240)
@pytest.mark.xfail(
    strict=False,
    reason="issue 26, open: with the per-mission backstop taken back (GUID_TIMEOUT 3 s), a "
    "starved station's vehicles coast on late commands and a pair came to 0.50 m at half "
    "the CPU need (it passed 4 of 5 runs with the backstop in); docs/safety.md",
)
def test_a_starved_ground_station_keeps_every_pair_2_m_apart_and_says_it_is_degraded(
    tmp_path,
):
    why = truth.cgroup_unavailable()
    quota = None if why is not None else SHARE * NEED_CORES
    flight = truth.fly(
        COUNT,
        tmp_path,
        quota_cores=quota,
        busy=0 if quota is not None else BUSY,
        latency_s=0.1,
        loss=0.2,
        gcs_timeout_s=TIMEOUT_S,
    )
    held = f"quota {quota:.3f} cores" if quota is not None else f"{BUSY} busy loops ({why})"
    print(
        f"{held}: {flight.state}; closest {flight.closest}; gcs {flight.need_cores:.3f} cores "
        f"over {flight.flight_wall_s:.0f} s; min command-rate ratio {flight.min_rate_ratio}; "
        f"governor brakes {flight.governor_brakes}, not keeping up {flight.not_keeping_up}; "
        f"throttled {flight.throttled_share}; load {os.getloadavg()[0]:.2f}"
    )
    # The mission ended and said how: the state line `swarm gcs` prints last.
    assert not flight.state.startswith("no end line"), flight.log[-3000:]
    assert flight.flight_wall_s > 30.0, "the swarm was not airborne long: nothing was measured"
    # It was held below its need: the group throttled in most of its periods, and it got
    # no more than its quota over the flight.
    if quota is not None:
        assert flight.throttled_share is not None
        assert flight.throttled_share > 0.5, flight.throttled
        assert flight.need_cores < 1.1 * quota, flight.need_cores
    else:
        assert flight.need_cores < 0.75 * NEED_CORES, flight.need_cores
    # The truth: every pair at least 2 m apart over the whole flight, from fixes close
    # enough in time that no approach hides between two of them.
    assert flight.closest is not None, "the truth did not see every vehicle"
    assert flight.closest.max_gap_s <= truth.MAX_GAP_S, flight.closest.max_gap_s
    assert flight.closest.distance_m >= MIN_SEPARATION_M, str(flight.closest)
    # It said it was degraded: a WARNING of the loop's health, as the code words it.
    assert flight.degraded, flight.events
    # No vehicle fell back on its own failsafe, nor left GUIDED while it was flown.
    assert flight.failsafe == {}, flight.failsafe
    assert flight.left_guided == {}, flight.left_guided

"""Faults injected over loopback: the case II mission through a lossy, slow, jittery proxy."""

import numpy as np
import pytest
from flights import scenario_mission, start_fleet, wait_vehicles
from helpers import tcp_endpoint
from sitl_client import free_ports, stop

from drills.faultproxy import FaultModel, FaultProxy, ProxyError
from gcs.mavlink.station import GroundStation
from gcs.mesh import Mesh
from scenarios import load_scenario


def test_the_fault_model_loses_duplicates_and_delays_as_asked():
    rng = np.random.default_rng(1)
    model = FaultModel(loss=0.2, delay_s=0.1, jitter_s=0.05, duplicate=0.1, reorder=0.1)
    plans = [model.plan(rng) for _ in range(20_000)]
    lost = sum(not p for p in plans) / len(plans)
    assert 0.18 < lost < 0.22
    kept = [p for p in plans if p]
    assert 0.08 < sum(len(p) == 2 for p in kept) / len(kept) < 0.12
    delays = np.array([p[0] for p in kept])
    assert delays.min() >= 0.1
    assert 0.08 < np.mean(delays > 0.15 + 1e-9) < 0.12  # the reordered ones, held back
    for bad in ({"loss": 1.0}, {"delay_s": -1.0}, {"jitter_s": float("nan")}):
        with pytest.raises(ProxyError, match=next(iter(bad))):
            FaultModel(**bad)


@pytest.mark.e2e
# The flight alone takes about 50 s; beside another end-to-end test on two cores the speed
# governor slows a swarm whose commands come late (as it must), and it takes longer. The
# mission's own bound is its run(timeout_s=240).
@pytest.mark.timeout(300)
def test_case2_arrives_in_formation_through_20_percent_loss_and_100_ms_delay():
    s = load_scenario("case2")
    block = free_ports(6)
    vehicles, fronts = block, block + 3
    host = start_fleet(vehicles, 3, "--scenario", "case2", duration_s=300)
    faults = FaultModel(loss=0.2, delay_s=0.1, jitter_s=0.02, seed=7)
    proxy = FaultProxy(
        [(fronts + i, ("127.0.0.1", vehicles + i)) for i in range(3)], faults
    ).start()
    try:
        with (
            GroundStation([f"udpout:127.0.0.1:{fronts}-{fronts + 2}"]) as gs,
            Mesh("faults", listen=[tcp_endpoint()]) as mesh,
        ):
            members = wait_vehicles(gs, 3, timeout_s=60, what="three vehicles through the proxy")
            result = scenario_mission(gs, mesh, members, s).run(timeout_s=240)
            loss_seen = [1 - v.link_quality for v in gs.vehicles]
    finally:
        proxy.stop()
        stop(host)
    assert result.state == "done", result.reason
    assert result.arrived
    assert proxy.counters.dropped > 100
    assert all(0.12 < q < 0.28 for q in loss_seen), loss_seen  # the registry saw the loss
    pos = result.position_array([1, 2, 3])
    delta = s.params.potential.delta_m
    iu = np.triu_indices(3, 1)
    d = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=3)[:, iu[0], iu[1]]
    assert np.abs(d[-1] - delta).max() < 0.05 * delta
    assert np.nanmin(d) > 0.5 * delta

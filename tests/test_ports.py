"""Free loopback UDP blocks: inside the range asked, and each pytest-xdist worker in its own."""

import socket

import pytest
from helpers import UDP_PORTS, free_udp_block

from gcs.errors import GcsError
from swarm_cli.ports import free_udp_block as free_block_between

pytestmark = pytest.mark.e2e  # binds loopback sockets


def test_a_block_is_free_and_inside_the_range_asked():
    base = free_block_between(4, start=30000, stop=30100)
    assert 30000 <= base <= 30096
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(4)]
    try:
        for i, s in enumerate(socks):
            s.bind(("127.0.0.1", base + i))  # all four really free
    finally:
        for s in socks:
            s.close()
    with pytest.raises(GcsError, match="no room for 8 ports"):
        free_block_between(8, start=30000, stop=30005)


@pytest.mark.parametrize(("worker", "half"), [("gw0", 0), ("gw1", 1)])
def test_each_xdist_worker_draws_from_its_own_half(monkeypatch, worker, half):
    monkeypatch.setenv("PYTEST_XDIST_WORKER", worker)
    monkeypatch.setenv("PYTEST_XDIST_WORKER_COUNT", "2")
    lo, hi = UDP_PORTS
    span = (hi - lo) // 2
    base = free_udp_block(6)
    assert lo + half * span <= base < lo + (half + 1) * span - 6

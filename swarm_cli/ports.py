"""Free loopback ports for the processes a command starts (below the ephemeral range)."""

from __future__ import annotations

import os
import socket

from gcs.errors import GcsError


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 the kernel says is free now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_udp_block(count: int, start: int = 21000, stop: int = 32000) -> int:
    """A base port with ``count`` consecutive free UDP ports on 127.0.0.1.

    Chosen below Linux's ephemeral range (32768+) so the ground station's own
    udpout sockets cannot take one of them before the vehicles bind it.
    """
    span = stop - start - count
    if span <= 0:
        raise GcsError(f"no room for {count} ports between {start} and {stop}")
    first = os.getpid() * 7 % span  # processes side by side start apart, then wrap around
    for step in range(0, span, 53):
        base = start + (first + step) % span
        socks = []
        try:
            for i in range(count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + i))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise GcsError(f"no {count} consecutive free UDP ports between {start} and {stop}")

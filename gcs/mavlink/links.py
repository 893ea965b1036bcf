"""MAVLink links over UDP: the only part of the ground station's MAVLink side that touches sockets.

Connection strings follow pymavlink's spelling:

- ``udpout:HOST:PORT``: we talk to a vehicle listening there (as our SITL and
  ArduPilot's SITL do); a port range ``udpout:HOST:P1-P2`` is one link per port;
- ``udpin:HOST:PORT``: we listen, and vehicles (or a router) send to us; one
  socket serves several vehicles, replies go to the address each sysid spoke
  from.

Links are non-blocking and expose ``fileno()`` so one selector serves them all.
Sending is thread-safe (the heartbeat has a thread of its own, see
:mod:`gcs.mavlink.heartbeat`); receiving belongs to the one loop that pumps.
Every datagram is parsed on its own (per source address), so a cut frame
never joins the next datagram; by :func:`swarm_mavlink.fastwire.parse_datagram_fast`,
pymavlink's result 2.6 times faster on the telemetry streamed at rate (and pymavlink
itself on anything else).
"""

from __future__ import annotations

import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, cast

from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs.errors import LinkError
from swarm_mavlink.fastwire import parse_datagram_fast
from swarm_mavlink.signing import Verifier, sign_outgoing
from swarm_mavlink.wire import new_parser

RCVBUF_BYTES = 4 << 20
MAX_DATAGRAMS = 512


MAX_NETWORK = 255
"""Highest MAVLink network number: agent ids are network * 256 + sysid, within 16 bits."""


def split_network(url: str) -> tuple[str, int]:
    """``udpout:H:P#net=K`` -> (``udpout:H:P``, K); no fragment is network 0.

    One MAVLink network holds at most 254 vehicles (sysids 1-254), so a
    larger swarm spans several: each is numbered, and a vehicle's agent id
    (the name the mesh, the agents and the log know it by) is
    ``network * 256 + sysid``. On network 0 the agent id is the sysid.
    """
    base, sep, fragment = url.partition("#")
    if not sep:
        return url, 0
    key, eq, value = fragment.partition("=")
    if key != "net" or not eq or not value.isdigit() or int(value) > MAX_NETWORK:
        raise LinkError(f"{url!r}: the fragment must be #net=K with K in 0..{MAX_NETWORK}")
    return base, int(value)


def network_of(link_name: str) -> int:
    """The network number a link's name carries (see :func:`split_network`)."""
    return split_network(link_name)[1]


def expand(url: str) -> list[str]:
    """One connection string per link: ``udpout:H:P1-P2`` becomes P2 - P1 + 1 strings.

    A ``#net=K`` fragment is kept on each, so every link knows its network.
    """
    url, net = split_network(url)
    suffix = f"#net={net}" if net else ""
    scheme, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    if scheme not in ("udpout", "udpin") or not host:
        raise LinkError(f"{url!r}: expected udpout:HOST:PORT[-PORT] or udpin:HOST:PORT")
    lo, dash, hi = port.partition("-")
    if not lo.isdigit() or (dash and not hi.isdigit()):
        raise LinkError(f"{url!r}: bad port {port!r}")
    first, last = int(lo), int(hi) if dash else int(lo)
    if not 1 <= first <= last <= 65535 or (dash and scheme == "udpin"):
        raise LinkError(f"{url!r}: bad port range (ranges only for udpout)")
    return [f"{scheme}:{host}:{p}{suffix}" for p in range(first, last + 1)]


@dataclass
class Link:
    """One UDP socket and the vehicles reached through it."""

    name: str
    """The connection string."""
    sock: socket.socket
    remote: tuple | None
    """udpout: the vehicle's address; udpin: None (replies go where each sysid spoke from)."""
    packer: mav.MAVLink
    addresses: dict = field(default_factory=dict)
    """sysid -> the address it last spoke from."""
    parsers: dict = field(default_factory=dict)
    bad_datagrams: int = 0
    sent: int = 0
    verifier: Verifier | None = None
    """With signing on, the :class:`~swarm_mavlink.signing.Verifier` every datagram passes first."""
    on_send: Callable[[Link, bytes, Any, int | None], None] | None = None
    """Called as on_send(link, packet_bytes, msg, sysid) for every message sent (the tlog),
    in the sending thread, after the packet went out; ``send(tap=False)`` skips it."""
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)
    """Held across pack, sequence number and sendto: the packer's sequence and signing
    timestamp are shared by every thread that sends on this link."""

    def fileno(self) -> int:
        return self.sock.fileno()

    def receive(self) -> list[tuple[tuple, object]]:
        """Every (source address, message) waiting on the socket, bounded per call."""
        out = []
        for _ in range(MAX_DATAGRAMS):
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port unreachable from a vehicle that went away
                break
            if self.verifier is not None:
                data = self.verifier.filter(data)
                if not data:
                    continue
            parser = self.parsers.get(addr)
            if parser is None:
                parser = self.parsers[addr] = new_parser()
            good, bad = parse_datagram_fast(parser, data)
            if bad:
                self.bad_datagrams += 1
            for m in good:
                sysid = m.get_srcSystem()
                if self.addresses.get(sysid) != addr:  # rare: under the lock senders read it in
                    with self._lock:
                        self.addresses[sysid] = addr
                out.append((addr, m))
        return out

    def send(self, msg, sysid: int | None = None, *, tap: bool = True) -> bytes:
        """Pack once and send: to the vehicle (udpout) or to where ``sysid`` spoke from (udpin).

        With ``sysid`` None on a listening link, to every address heard (the HEARTBEAT).
        Safe from several threads: each packet gets its own sequence number and signature.
        ``on_send`` is called after, outside the lock (a tap writing to disk must not hold
        up the other thread's send), unless ``tap`` is False. Returns the packet.
        """
        with self._lock:
            buf = msg.pack(self.packer)
            self.packer.seq = (self.packer.seq + 1) % 256
            if self.remote is not None:
                dests = [self.remote]
            elif sysid is not None:
                dests = [self.addresses[sysid]] if sysid in self.addresses else []
            else:
                dests = list(set(self.addresses.values()))
            for dest in dests:
                try:
                    self.sock.sendto(buf, dest)
                    self.sent += 1
                except OSError:
                    pass  # a full buffer or a vehicle gone: the fleet registry notices the silence
        on_send = self.on_send
        if tap and on_send is not None:
            on_send(self, buf, msg, sysid)
        return buf

    def close(self) -> None:
        self.sock.close()


def open_link(
    url: str,
    *,
    sysid: int = 255,
    compid: int = mav.MAV_COMP_ID_MISSIONPLANNER,
    signing_key: bytes | None = None,
) -> Link:
    """Open one link from a connection string (no ranges: see :func:`expand`).

    With ``signing_key``, every packet sent is signed and only validly signed
    packets are received (see :mod:`swarm_mavlink.signing`).
    """
    (name,) = expand(url)
    url, _ = split_network(name)
    scheme, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    try:
        addr = cast(  # AF_INET: (host, port)
            tuple[str, int],
            socket.getaddrinfo(host, int(port), socket.AF_INET, socket.SOCK_DGRAM)[0][4],
        )
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        if scheme == "udpin":
            sock.bind(addr)
            remote = None
        else:
            sock.bind(("127.0.0.1" if addr[0].startswith("127.") else "0.0.0.0", 0))
            remote = addr
        sock.setblocking(False)
    except OSError as e:
        raise LinkError(f"{url}: {e.strerror or e}") from e
    packer = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    verifier = None
    if signing_key is not None:
        sign_outgoing(packer, signing_key)
        verifier = Verifier(signing_key)
    return Link(name=name, sock=sock, remote=remote, packer=packer, verifier=verifier)

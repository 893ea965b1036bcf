"""One simulated vehicle's UDP endpoint: its socket, who it answers, and the frames it accepts.

A vehicle answers whoever talked to it last (as ArduPilot's UDP server does),
and keeps answering the few others that talked within PEER_KEEP_S, so a
second client (MAVSDK beside a ground station) does not steal the stream;
with ``out`` it also streams to that address (QGC's 14550 convention).
What comes in passes one gate before the vehicle sees it: MAVLink 2 signing
(with a key, unsigned, wrongly signed and replayed frames are refused). As on
ArduCopter, every sysid is obeyed; SYSID_MYGCS only names whose HEARTBEAT
feeds the GCS failsafe (the vehicle's business, not the socket's).
:meth:`Endpoint.receive` says, per datagram, what passed and what was
refused; the host does the counting and hands the messages on.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mav

from swarm_mavlink.fastwire import parse_datagram_fast
from swarm_mavlink.signing import Verifier, sign_outgoing
from swarm_mavlink.wire import new_parser

RCVBUF_BYTES = 4 << 20
"""Receive buffer per socket: loopback drops datagrams above ~50k/s with the default."""
MAX_DATAGRAMS_PER_WAKE = 256
"""Datagrams read from one socket before serving the others (fairness, bounded work)."""
MAX_PEERS = 4
"""Clients answered at once: the last one that talked and up to three before it."""
PEER_KEEP_S = 10.0
"""A client other than the last one is dropped after this long silent, wall s."""


class Sender:
    """The file pymavlink writes to: one datagram to each current destination."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self._heard: dict[tuple, float] = {}
        """Client address -> wall time it last sent something accepted (oldest first)."""
        self._dests: tuple = ()
        self.out: tuple | None = None
        self.sent = 0
        self.send_errors = 0

    @property
    def peer(self) -> tuple | None:
        """The client that talked last (None: nobody yet)."""
        return next(reversed(self._heard)) if self._heard else None

    @property
    def peers(self) -> tuple:
        """Every client answered now, the last talker last."""
        return tuple(self._heard)

    def heard(self, addr: tuple, now_wall_s: float | None = None) -> None:
        """``addr`` sent something accepted: answer it from now on (with the recent others)."""
        now = time.monotonic() if now_wall_s is None else now_wall_s
        self._heard.pop(addr, None)
        self._heard[addr] = now
        last = addr
        for a, t in list(self._heard.items()):
            if a != last and (now - t > PEER_KEEP_S or len(self._heard) > MAX_PEERS):
                del self._heard[a]
        self._dests = tuple(self._heard) + (
            (self.out,) if self.out is not None and self.out not in self._heard else ()
        )

    def write(self, buf: bytes) -> None:
        dests = self._dests or ((self.out,) if self.out is not None else ())
        for dest in dests:  # a client on the --out address gets each message once
            try:
                self.sock.sendto(buf, dest)
                self.sent += 1
            except OSError:  # a full buffer or an unreachable peer must not stop the host
                self.send_errors += 1


@dataclass
class Datagram:
    """What one received datagram held once signing had its say."""

    addr: tuple
    messages: list = field(default_factory=list)
    """The messages the vehicle should handle, in order."""
    rejected_signing: int = 0
    """Frames refused by signing: unsigned, wrongly signed, replayed."""
    bad: bool = False
    """Garbage, a truncated frame, a bad CRC or an unknown id somewhere in it."""


class Endpoint:
    """The socket, MAVLink link (signing outgoing frames) and parser of one vehicle."""

    def __init__(
        self,
        sock: socket.socket,
        sysid: int,
        *,
        out: tuple[str, int] | None = None,
        signing_key: bytes | None = None,
    ) -> None:
        self.sock = sock
        self.sender = Sender(sock)
        self.sender.out = out
        self.link = mav.MAVLink(
            self.sender, srcSystem=sysid, srcComponent=mav.MAV_COMP_ID_AUTOPILOT1
        )
        self.verifier: Verifier | None = None
        if signing_key is not None:
            sign_outgoing(self.link, signing_key)
            self.verifier = Verifier(signing_key)
        self.parser = new_parser()

    @classmethod
    def bind(
        cls,
        address: tuple[str, int],
        sysid: int,
        *,
        out: tuple[str, int] | None = None,
        signing_key: bytes | None = None,
    ) -> Endpoint:
        """A non-blocking UDP socket bound to ``address``; raises OSError if it cannot be."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
            sock.bind(address)
            sock.setblocking(False)
        except OSError:
            sock.close()
            raise
        return cls(sock, sysid, out=out, signing_key=signing_key)

    def close(self) -> None:
        self.sock.close()

    def send(self, msg) -> None:
        """Pack (and sign) one message and send it to the peer and the ``out`` address."""
        self.link.send(msg)

    @property
    def has_listener(self) -> bool:
        """Someone to stream to: a client has talked to it, or ``out`` is set."""
        return self.sender.peer is not None or self.sender.out is not None

    def receive(self) -> Iterator[Datagram]:
        """The datagrams waiting on the socket, at most MAX_DATAGRAMS_PER_WAKE of them."""
        for _ in range(MAX_DATAGRAMS_PER_WAKE):
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return  # e.g. ICMP port unreachable reported on a UDP socket
            yield self._accept(data, addr)

    def _accept(self, data: bytes, addr: tuple) -> Datagram:
        d = Datagram(addr)
        if self.verifier is not None:
            before = self.verifier.counters.rejected
            data = self.verifier.filter(data)
            d.rejected_signing = self.verifier.counters.rejected - before
            if not data:
                return d
        d.messages, d.bad = parse_datagram_fast(self.parser, data)
        if d.messages:
            self.sender.heard(addr)  # replies go to it from now on
        return d

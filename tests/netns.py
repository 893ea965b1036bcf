"""A private network of "hosts" made of Linux network namespaces, for the multi-host tests.

Each host is a namespace of its own with one interface, ``eth0``, the end of a
veth pair whose other end is a port of a Linux bridge in one more namespace,
the switch. Nothing is put in the namespace the tests run in (the root one): no
interface, no address, no route. The addresses (``10.77.0.0/24`` by default)
exist only inside the hosts, none of which has a default route, so whatever the
processes started in them send stays between them; a host's ``127.0.0.1`` is
its own loopback, not the machine's.

Names carry this process's pid and a counter (``sw<pid>n<k>-<host>``), so two
runs, or a run after a crashed one, never meet. :class:`PrivateNetwork` is a
context manager: on the way out, even after a failure half-way through the
build, every process it started is ended by its pid (SIGTERM, then SIGKILL
after a bound), anything still alive in its namespaces too (their children),
and every namespace it made is deleted, which deletes the veths and the bridge
in them.

Needs root and iproute2's ``ip``; :func:`available` says in one line why not.
"""

from __future__ import annotations

import contextlib
import ctypes
import itertools
import os
import shutil
import signal
import socket
import subprocess
import threading
from collections.abc import Sequence
from typing import Any

from helpers import stop_process

__all__ = ["NetnsError", "PrivateNetwork", "available"]

CLONE_NEWNET = 0x40000000
"""setns(2)'s namespace type for a network namespace."""
IP_TIMEOUT_S = 10.0
"""Bound on one ``ip`` command."""
STOP_GRACE_S = 5.0
"""How long a process has to end after SIGTERM before it is killed."""

_networks = itertools.count()
_available: str | bool | None = False  # False: not checked yet


class NetnsError(RuntimeError):
    """A namespace, link or address could not be made; the message has ``ip``'s words."""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    """``ip ARGS...``, its output captured; NetnsError with its stderr when it fails."""
    done = subprocess.run(
        ["ip", *args], capture_output=True, text=True, timeout=IP_TIMEOUT_S, check=False
    )
    if check and done.returncode != 0:
        raise NetnsError(f"ip {' '.join(args)}: {done.stderr.strip() or done.returncode}")
    return done


def available() -> str | None:
    """None when private networks can be built here, else why not, in one line.

    Checked once per process: root, iproute2's ``ip``, and a namespace made and deleted.
    """
    global _available
    if _available is False:
        _available = _check()
    return _available  # type: ignore[return-value]


def _check() -> str | None:
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2) for network namespaces"
    probe = f"sw{os.getpid()}probe"
    try:
        made = _ip("netns", "add", probe, check=False)
        if made.returncode != 0:
            return f"cannot create a network namespace: {made.stderr.strip()}"
        _ip("netns", "delete", probe, check=False)
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"cannot create a network namespace: {e}"
    return None


class PrivateNetwork:
    """Hosts on one switch, each a network namespace with one address of ``prefix``.

    ``hosts`` are short names (``"router"``, ``"sitl"``...); host ``k`` gets
    ``prefix.(first + k)``. Use as a context manager.
    """

    def __init__(self, hosts: Sequence[str], *, prefix: str = "10.77.0", first: int = 10) -> None:
        if len(set(hosts)) != len(hosts) or not hosts:
            raise NetnsError(f"host names must be distinct and at least one, got {list(hosts)}")
        if first < 1 or first + len(hosts) > 254:
            raise NetnsError(f"{len(hosts)} hosts from .{first} do not fit in a /24")
        self.tag = f"sw{os.getpid()}n{next(_networks)}"
        self.hosts = list(hosts)
        self.prefix = prefix
        self._address = {h: f"{prefix}.{first + k}" for k, h in enumerate(hosts)}
        self._port = {h: f"port{k}" for k, h in enumerate(hosts)}
        self.switch = f"{self.tag}-switch"
        self._made: list[str] = []
        self._procs: list[subprocess.Popen] = []

    # ------------------------------------------------------------ names

    def ns(self, host: str) -> str:
        """The namespace of ``host``."""
        if host not in self._address:
            raise NetnsError(f"no host {host!r} (hosts: {', '.join(self.hosts)})")
        return f"{self.tag}-{host}"

    def address(self, host: str) -> str:
        """``host``'s IPv4 address (inside the private network only)."""
        self.ns(host)
        return self._address[host]

    # ------------------------------------------------------------ build and tear down

    def __enter__(self) -> PrivateNetwork:
        try:
            self._build()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _add_ns(self, name: str) -> None:
        _ip("netns", "add", name)
        self._made.append(name)
        _ip("-n", name, "link", "set", "lo", "up")

    def _build(self) -> None:
        self._add_ns(self.switch)
        _ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.switch, "link", "set", "br0", "up")
        for host in self.hosts:
            ns, port = self.ns(host), self._port[host]
            self._add_ns(ns)
            # Both ends are born in namespaces of ours: nothing ever sits in the root one.
            _ip("-n", self.switch, "link", "add", port, "type", "veth", "peer", "eth0", "netns", ns)
            _ip("-n", self.switch, "link", "set", port, "master", "br0", "up")
            _ip("-n", ns, "addr", "add", f"{self._address[host]}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")

    def close(self) -> None:
        """End every process started here (and any left in the namespaces), delete them all."""
        for proc in reversed(self._procs):
            with contextlib.suppress(OSError, subprocess.SubprocessError):
                stop_process(proc, grace_s=STOP_GRACE_S)
        self._procs.clear()
        for name in reversed(self._made):
            self._kill_what_is_left(name)
            _ip("netns", "delete", name, check=False)
        self._made.clear()

    @staticmethod
    def _kill_what_is_left(name: str) -> None:
        """SIGKILL, by pid, whatever still runs in namespace ``name`` (children of ours)."""
        try:
            pids = _ip("netns", "pids", name, check=False).stdout.split()
        except (OSError, subprocess.TimeoutExpired):
            return
        for pid in pids:
            with contextlib.suppress(ValueError, ProcessLookupError, PermissionError):
                os.kill(int(pid), signal.SIGKILL)

    # ------------------------------------------------------------ processes and sockets

    def popen(self, host: str, argv: Sequence[str], **popen: Any) -> subprocess.Popen:
        """Start ``argv`` in ``host`` (``ip netns exec`` execs it: the pid is the program's).

        Ended by :meth:`close` if still running; ``popen``: Popen's own keywords.
        """
        proc = subprocess.Popen(["ip", "netns", "exec", self.ns(host), *argv], **popen)
        self._procs.append(proc)
        return proc

    def run(
        self, host: str, argv: Sequence[str], *, timeout_s: float = 30.0, **kw: Any
    ) -> subprocess.CompletedProcess:
        """Run ``argv`` in ``host`` to its end (at most ``timeout_s``), output captured."""
        return subprocess.run(
            ["ip", "netns", "exec", self.ns(host), *argv],
            capture_output=True,
            text=True,
            timeout=timeout_s,
            check=False,
            **kw,
        )

    def socket(self, host: str, kind: int = socket.SOCK_DGRAM) -> socket.socket:
        """An IPv4 socket living in ``host``'s namespace, for this process to use.

        Made by a short-lived thread that enters the namespace (setns(2) moves only
        the calling thread); a socket stays in the namespace it was made in.
        """
        box: dict[str, Any] = {}

        def make() -> None:
            try:
                libc = ctypes.CDLL(None, use_errno=True)
                with open(f"/run/netns/{self.ns(host)}", "rb") as f:
                    if libc.setns(f.fileno(), CLONE_NEWNET) != 0:
                        err = ctypes.get_errno()
                        raise OSError(err, f"setns into {self.ns(host)}: {os.strerror(err)}")
                box["sock"] = socket.socket(socket.AF_INET, kind)
            except BaseException as e:  # handed to the caller's thread
                box["error"] = e

        thread = threading.Thread(target=make, name=f"setns-{host}")
        thread.start()
        thread.join(timeout=IP_TIMEOUT_S)
        if "error" in box:
            raise box["error"]
        if "sock" not in box:
            raise NetnsError(f"no socket made in {self.ns(host)}")
        return box["sock"]

    # ------------------------------------------------------------ links

    def _port_of(self, host: str) -> str:
        self.ns(host)  # a NetnsError for a host that is not here
        return self._port[host]

    def cut(self, host: str) -> None:
        """Take ``host``'s link down at the switch (its cable pulled): it hears nobody."""
        _ip("-n", self.switch, "link", "set", self._port_of(host), "down")

    def restore(self, host: str) -> None:
        """Bring ``host``'s link back up at the switch."""
        _ip("-n", self.switch, "link", "set", self._port_of(host), "up")

    def link_up(self, host: str) -> bool:
        """Whether ``host``'s switch port is administratively up."""
        out = _ip("-n", self.switch, "-o", "link", "show", self._port_of(host)).stdout
        flags = out.partition("<")[2].partition(">")[0].split(",")
        return "UP" in flags

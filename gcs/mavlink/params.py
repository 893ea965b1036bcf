"""One parameter read or write in flight, polled without blocking: PARAM_* request-reply.

The PARAM protocol has no ACK: a PARAM_REQUEST_READ is answered by the
parameter's PARAM_VALUE, and a PARAM_SET by a PARAM_VALUE with the value the
vehicle now holds, which need not be the one asked for: ArduPilot echoes the
old value of a read-only parameter (after a "Param write denied" STATUSTEXT),
an autopilot may clamp, and an unknown name or a wrong type is met by silence
(PX4 says why in a STATUSTEXT). So a write is confirmed by an echo of its own
value; an echo of another value is believed (and kept) once the vehicle says
it again to a second try, since the first may be a late answer to something
earlier (a read's retry, another ground station's write); silence after every
try is a :class:`ParamError`.

The station folds each vehicle's last PARAM_VALUE per name
(:meth:`GroundStation.pop_param`) and sends (:meth:`GroundStation.send`); this
class only decides, as :class:`~gcs.mavlink.commands.PendingCommand` does for
commands. Only REAL32 parameters are written: both autopilots encode a float
the same way, where integers differ (ArduPilot's C cast, PX4's bytes).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs.errors import GcsError
from gcs.mavlink.fleet import VehicleRecord

if TYPE_CHECKING:
    from gcs.mavlink.station import GroundStation

PARAM_ID_LEN = 16
"""MAVLink's param_id: 16 characters, NUL-padded unless all 16 are used."""
REAL32 = mav.MAV_PARAM_TYPE_REAL32


class ParamError(GcsError):
    """A parameter could not be read or written: no answer after every try, or not REAL32.

    ``name`` is the parameter; ``value`` the value asked for (None for a read).
    """

    def __init__(self, message: str, *, name: str, value: float | None) -> None:
        super().__init__(message)
        self.name = name
        self.value = value


def param_name(raw) -> str:
    """A PARAM_VALUE's param_id as text (pymavlink gives str or bytes, NUL-padded)."""
    if isinstance(raw, bytes | bytearray):
        raw = bytes(raw).decode("ascii", errors="replace")
    return str(raw).split("\0", 1)[0]


def _param_id(name: str) -> bytes:
    if not name or len(name) > PARAM_ID_LEN or not name.isascii():
        raise ValueError(f"param_id must be 1 to {PARAM_ID_LEN} ASCII characters, got {name!r}")
    return name.encode("ascii")


def param_request_read(sysid: int, name: str, compid: int = 1):
    """PARAM_REQUEST_READ of ``name`` (param_index -1: by name)."""
    return mav.MAVLink_param_request_read_message(sysid, compid, _param_id(name), -1)


def param_set(sysid: int, name: str, value: float, compid: int = 1):
    """PARAM_SET of a REAL32 parameter."""
    if not math.isfinite(value):
        raise ValueError(f"{name}: the value must be finite, got {value}")
    return mav.MAVLink_param_set_message(sysid, compid, _param_id(name), float(value), REAL32)


def same_value(a: float, b: float) -> bool:
    """Equal as a float32 on the wire carries them."""
    return abs(a - b) <= 1e-6 + 1e-6 * abs(b)


class PendingParam:
    """One PARAM_REQUEST_READ (``value`` None) or PARAM_SET in flight, resent until answered.

    :meth:`poll` returns False while waiting and True once answered; then
    :attr:`value` is what the vehicle says it holds (for a write: the value set,
    or the one it kept or clamped to, which :attr:`as_asked` tells apart) and
    :attr:`rtt_s` the round trip of the try answered. It raises
    :class:`ParamError` when every try went unanswered or the parameter is not
    REAL32.
    """

    def __init__(
        self,
        gs: GroundStation,
        vehicle: VehicleRecord,
        name: str,
        value: float | None,
        *,
        timeout_s: float,
        retries: int,
    ) -> None:
        self.gs, self.vehicle, self.name, self.asked = gs, vehicle, name, value
        self.timeout_s, self.retries = timeout_s, retries
        self.key = (vehicle.link, vehicle.sysid, name)
        self._msg = (
            param_request_read(vehicle.sysid, name, vehicle.compid)
            if value is None
            else param_set(vehicle.sysid, name, value, vehicle.compid)
        )
        self._texts_before = vehicle.statustext_count
        self._attempt = 0
        self._other: float | None = None
        """A value other than the one set, heard in answer to an earlier try."""
        self.value: float | None = None
        self.rtt_s: float | None = None
        self.done = False
        self._send()

    @property
    def attempts(self) -> int:
        """How many times it has been sent so far (1 + retries used)."""
        return self._attempt + 1

    @property
    def as_asked(self) -> bool:
        """Answered with the value asked for (always, for a read)."""
        return self.done and (
            self.asked is None or (self.value is not None and same_value(self.value, self.asked))
        )

    def describe(self) -> str:
        what = "read" if self.asked is None else f"set to {self.asked:g}"
        return f"vehicle {self.vehicle.key}: {self.name} {what}"

    def _send(self) -> None:
        self.gs.pop_param(*self.key)  # an answer to an earlier try is not this one's
        self.gs.send(self.vehicle, self._msg)
        self._sent_s = self.gs.now_s()
        self._deadline = self._sent_s + self.timeout_s

    def _finish(self, value: float, now: float) -> bool:
        self.value, self.rtt_s, self.done = value, now - self._sent_s, True
        return True

    def poll(self) -> bool:
        if self.done:
            return True
        now = self.gs.now_s()
        answer = self.gs.pop_param(*self.key)
        if answer is not None:
            value, param_type = answer
            if param_type != REAL32:
                raise ParamError(
                    f"{self.describe()}: it is not a REAL32 parameter (type {param_type})",
                    name=self.name,
                    value=self.asked,
                )
            if self.asked is None or same_value(value, self.asked):
                return self._finish(value, now)
            if (self._other is not None and same_value(value, self._other)) or (
                self._attempt >= self.retries
            ):
                return self._finish(value, now)  # it says so again: kept, or clamped
            self._other = value
            self._attempt += 1
            self._send()
            return False
        if now <= self._deadline:
            return False
        if self._attempt < self.retries:
            self._attempt += 1
            self._send()
            return False
        if self._other is not None:
            return self._finish(self._other, now)
        v = self.vehicle
        fresh = min(v.statustext_count - self._texts_before, len(v.statustexts))
        reason = "; ".join(v.statustexts[-fresh:]) if fresh > 0 else ""
        raise ParamError(
            f"{self.describe()}: no answer after {self.retries + 1} tries"
            + (f" ({reason})" if reason else ""),
            name=self.name,
            value=self.asked,
        )

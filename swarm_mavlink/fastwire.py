"""A faster parse of one UDP datagram, for the telemetry a fleet streams at rate.

:func:`parse_datagram_fast` keeps the contract of
:func:`swarm_mavlink.wire.parse_datagram` to the letter (the same messages,
in the same order, the same ``bad`` flag, the same parser counters), and
pymavlink stays the parser of record: this module only takes over the frames
it knows to be plain, and hands everything else to pymavlink unchanged.

Why it is faster: pymavlink's parser walks a datagram through a byte-buffer
state machine (two calls and a buffer copy per frame, a slice and a CRC
object per check, a generic re-ordering loop per message). Here a frame is
sliced once, its CRC is one C call, its payload one precompiled
``struct.unpack_from`` and its fields one ``itemgetter``; the message object
is then built with pymavlink's own class constructor and given the same
header, buffer, payload and CRC attributes pymavlink's ``decode`` gives it,
so a consumer cannot tell the two apart (``tests/test_fastwire.py`` proves it
for every type in :data:`HOT_TYPES`).

Who does what, frame by frame:

- a whole v1 or v2 frame (signed or not) of a type in :data:`HOT_TYPES` with
  a good CRC: decoded here;
- a whole frame of any other id, or a hot one whose CRC fails: handed to
  pymavlink's ``decode``, with the same error handling pymavlink's robust
  parser wraps around it;
- anything that is not a sequence of whole frames (bytes before or between
  frames, a cut frame at the end, unknown incompatibility flags, an empty
  datagram), or a parser not in the plain state :func:`wire.new_parser`
  makes (a signing key, a callback, buffered bytes, CRCs ignored): the whole
  datagram goes to :func:`wire.parse_datagram`, as if this module did not
  exist.
"""

from __future__ import annotations

import binascii
import struct
from collections.abc import Callable, Sequence
from operator import itemgetter
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mav

from swarm_mavlink.wire import new_parser, parse_datagram

HOT_TYPES: tuple[str, ...] = (
    # What our SITL streams (and the ground station asks for on first contact).
    "HEARTBEAT",
    "SYS_STATUS",
    "GPS_RAW_INT",
    "ATTITUDE",
    "LOCAL_POSITION_NED",
    "GLOBAL_POSITION_INT",
    "VFR_HUD",
    "COMMAND_ACK",
    "POSITION_TARGET_LOCAL_NED",
    "EKF_STATUS_REPORT",
    "EXTENDED_SYS_STATE",
    "BATTERY_STATUS",
    "HOME_POSITION",
    "GPS_GLOBAL_ORIGIN",
    "STATUSTEXT",
    "TIMESYNC",
    "SYSTEM_TIME",
    "PARAM_VALUE",
    # What ArduCopter streams in its default stream groups besides.
    "POSITION_TARGET_GLOBAL_INT",
    "MISSION_CURRENT",
    "NAV_CONTROLLER_OUTPUT",
    "RAW_IMU",
    "SCALED_IMU2",
    "SCALED_IMU3",
    "SCALED_PRESSURE",
    "SCALED_PRESSURE2",
    "SCALED_PRESSURE3",
    "SERVO_OUTPUT_RAW",
    "RC_CHANNELS",
    "RC_CHANNELS_RAW",
    "AHRS",
    "AHRS2",
    "SIMSTATE",
    "HWSTATUS",
    "MEMINFO",
    "MCU_STATUS",
    "POWER_STATUS",
    "VIBRATION",
    "TERRAIN_REPORT",
    "ESC_TELEMETRY_1_TO_4",
    "DISTANCE_SENSOR",
    "RANGEFINDER",
    "WIND",
    "FENCE_STATUS",
    "GPS2_RAW",
    # What PX4 streams on a ground-station link.
    "ALTITUDE",
    "ATTITUDE_QUATERNION",
    "ATTITUDE_TARGET",
    "ESTIMATOR_STATUS",
    "UTM_GLOBAL_POSITION",
    "ODOMETRY",
    "HIGHRES_IMU",
    "PING",
    # What a ground station sends a vehicle at rate (the SITL's side of the wire).
    "SET_POSITION_TARGET_LOCAL_NED",
    "SET_POSITION_TARGET_GLOBAL_INT",
    "COMMAND_LONG",
    "COMMAND_INT",
)
"""The message types decoded here; every other id goes to pymavlink."""

MAGIC_V1, MAGIC_V2 = mav.PROTOCOL_MARKER_V1, mav.PROTOCOL_MARKER_V2
SIGNED = mav.MAVLINK_IFLAG_SIGNED
SIGNATURE_LEN = mav.MAVLINK_SIGNATURE_BLOCK_LEN
_MAVLINK = mav.MAVLink
_V1_HEADER = struct.Struct("<BBBBBB")
_V2_HEADER = struct.Struct("<BBBBBBBHB")
_ZEROS = bytes(256)
_EXPECTED_LENGTH = mav.HEADER_LEN_V1 + 2
"""What pymavlink's parser expects next between datagrams (wire.parse_datagram sets it)."""

_BIT_REVERSED = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))


def _crc_stdlib(data: bytes, crc: int) -> int:
    """CRC-16/MCRF4XX (MAVLink's X.25) from the standard library's CRC-CCITT.

    MCRF4XX is CCITT with input and output bit-reflected, so it is
    ``binascii.crc_hqx`` of the byte-reversed input with the state reversed
    on the way in and out (both C calls, against a per-byte Python loop).
    """
    r = (_BIT_REVERSED[crc & 0xFF] << 8) | _BIT_REVERSED[crc >> 8]
    r = binascii.crc_hqx(data.translate(_BIT_REVERSED), r)
    return (_BIT_REVERSED[r & 0xFF] << 8) | _BIT_REVERSED[r >> 8]


_crc: Callable[[bytes, int], int] = (
    mav.mcrf4xx if mav.mcrf4xx is not None else _crc_stdlib  # fastcrc when pymavlink has it
)


class _Layout(NamedTuple):
    """How one message type is decoded, worked out once from the dialect's tables."""

    cls: type
    crc_extra: bytes
    """The type's CRC_EXTRA byte, fed to the CRC after the frame."""
    unpacker: struct.Struct
    size: int
    arrange: Callable[[tuple[Any, ...]], Sequence[Any]]
    """Wire order to constructor order, arrays gathered into lists."""
    strings: tuple[int, ...]
    """Constructor positions of char fields (NUL-stripped, as pymavlink does)."""


def _arrays(plan: tuple[tuple[int, int], ...]) -> Callable[[tuple[Any, ...]], list[Any]]:
    def arrange(t: tuple[Any, ...]) -> list[Any]:
        return [t[a] if b == 0 else list(t[a:b]) for a, b in plan]

    return arrange


def _single(index: int) -> Callable[[tuple[Any, ...]], tuple[Any]]:
    def arrange(t: tuple[Any, ...]) -> tuple[Any]:
        return (t[index],)

    return arrange


def _zero_frame(cls: Any) -> bytearray:
    """A valid unsigned v2 frame of ``cls`` with an all-zero payload (one zero byte on the wire)."""
    header = _V2_HEADER.pack(MAGIC_V2, 1, 0, 0, 0, 1, 1, cls.id & 0xFFFF, cls.id >> 16)
    body = header[1:] + b"\x00"
    crc = _crc(bytes([cls.crc_extra]), _crc(body, 0xFFFF))
    return bytearray(header + b"\x00" + struct.pack("<H", crc))


def _layout(cls: Any) -> _Layout | None:
    """The decoding plan for ``cls``, or None if it does not reproduce pymavlink's object.

    The plan is tried on one frame against pymavlink's own decode, so a
    pymavlink whose decode sets other attributes turns the type back over to
    pymavlink rather than yielding objects that differ from its own.
    """
    orders, lengths = list(cls.orders), list(cls.lengths)
    zero = cls.unpacker.unpack(bytes(cls.unpacker.size))
    arrange: Callable[[tuple[Any, ...]], Sequence[Any]]
    if sum(lengths) == len(lengths):  # no arrays: a permutation (one field: a 1-tuple)
        arrange = itemgetter(*orders) if len(orders) > 1 else _single(orders[0])
    else:
        plan = []
        for order in orders:
            tip, n = sum(lengths[:order]), lengths[order]
            scalar = n == 1 or isinstance(zero[tip], bytes)
            plan.append((tip, 0 if scalar else tip + n))
        arrange = _arrays(tuple(plan))
    strings = tuple(i for i, v in enumerate(arrange(zero)) if isinstance(v, bytes))
    layout = _Layout(cls, bytes([cls.crc_extra]), cls.unpacker, cls.unpacker.size, arrange, strings)
    frame = bytes(_zero_frame(cls))
    theirs, _ = parse_datagram(new_parser(), frame)
    LAYOUTS[cls.id] = layout  # on trial
    try:
        ours, _ = parse_datagram_fast(new_parser(), frame)
    finally:
        del LAYOUTS[cls.id]
    if len(theirs) != 1 or len(ours) != 1 or type(ours[0]) is not type(theirs[0]):
        return None
    a, b = dict(vars(ours[0])), dict(vars(theirs[0]))
    a["_header"], b["_header"] = vars(a["_header"]), vars(b["_header"])
    return layout if a == b else None


def _layouts(names: Sequence[str]) -> dict[int, _Layout]:
    by_name = {cls.msgname: cls for cls in mav.mavlink_map.values()}
    out = {}
    for name in names:
        layout = _layout(by_name[name])
        if layout is not None:
            out[layout.cls.id] = layout  # type: ignore[attr-defined]
    return out


LAYOUTS: dict[int, _Layout] = {}
"""Message id -> decoding plan, for the hot types this pymavlink lets us decode."""


def parse_datagram_fast(parser: mav.MAVLink, data: bytes) -> tuple[list[mav.MAVLink_message], bool]:
    """What :func:`swarm_mavlink.wire.parse_datagram` returns for ``data``, sooner.

    The meaningful messages of one datagram, and whether any of it was bad;
    ``parser`` ends in the same state (counters included) as there.
    """
    if not (  # only a parser in the state new_parser() and parse_datagram() leave it in
        data
        and type(parser) is _MAVLINK
        and parser.robust_parsing
        and parser.callback is None
        and parser.signing.secret_key is None
        and parser.buf_index == len(parser.buf)
        and not mav.MAVLINK_IGNORE_CRC
    ):
        return parse_datagram(parser, data)
    if type(data) is not bytes:
        data = bytes(data)
    signing = parser.signing
    sig_count = signing.sig_count
    good: list[mav.MAVLink_message] = []
    bad = False
    frames = errors = signed = 0
    crc_of, header_cls, layouts = _crc, mav.MAVLink_header, LAYOUTS
    n, i = len(data), 0
    while i < n:
        magic = data[i]
        if magic == MAGIC_V2 and i + 12 <= n:
            _, mlen, incompat, compat, seq, src, comp, low, high = _V2_HEADER.unpack_from(data, i)
            if incompat & ~SIGNED:
                break  # pymavlink's BAD_DATA: the whole datagram goes to it
            sig = SIGNATURE_LEN if incompat else 0
            end = i + 12 + mlen + sig
            if end > n:
                break
            msg_id, start = low | high << 16, i + 10
        elif magic == MAGIC_V1 and i + 8 <= n:
            _, mlen, seq, src, comp, msg_id = _V1_HEADER.unpack_from(data, i)
            end = i + 8 + mlen
            if end > n:
                break
            incompat = compat = sig = 0
            start = i + 6
        else:
            break  # bytes that are not a frame, or a frame cut shorter than its header
        crc_at = end - 2 - sig
        crc = data[crc_at] | data[crc_at + 1] << 8
        layout = layouts.get(msg_id)
        hot = False
        if layout is not None:
            cls, crc_extra, unpacker, size, arrange, strings = layout
            hot = crc == crc_of(crc_extra, crc_of(data[i + 1 : crc_at], 0xFFFF))
        if hot:
            try:
                if mlen >= size:
                    t = unpacker.unpack_from(data, start)
                else:  # MAVLink 2 drops the payload's trailing zeros: put them back
                    t = unpacker.unpack(data[start:crc_at] + _ZEROS[: size - mlen])
                values = arrange(t)
                if strings:
                    values = list(values)
                    for k in strings:
                        values[k] = values[k].rstrip(b"\x00")
                m = cls(*values)
            except Exception:  # a constructor refusing a value: pymavlink says what it is
                hot = False
            else:
                msgbuf = bytearray(data[i:end])
                m._signed = False
                m._msgbuf = msgbuf
                m._payload = msgbuf[6 : end - i - 2 - sig]
                m._crc = crc
                m._header = header_cls(msg_id, incompat, compat, mlen, seq, src, comp)
                good.append(m)
                signed += sig != 0
        if not hot:
            frame = bytearray(data[i:end])
            try:
                m = parser.decode(frame)
            except mav.MAVError:
                m = None
                errors += 1
            except Exception:  # escapes pymavlink's parser too: parse_datagram's verdict
                _settle(parser, n, frames, errors, signed)
                return [], True
            if m is None or m.get_type().startswith("UNKNOWN"):
                bad = True
            else:
                good.append(m)
        frames += 1
        i = end
    if i < n:  # not whole frames: all of it to the parser of record
        signing.sig_count = sig_count
        return parse_datagram(parser, data)
    _settle(parser, n, frames, errors, signed)
    return good, bad


def _settle(parser: mav.MAVLink, nbytes: int, frames: int, errors: int, signed: int) -> None:
    """Leave ``parser`` as pymavlink's parse and :func:`wire.parse_datagram` would."""
    parser.total_bytes_received += nbytes
    parser.total_packets_received += frames
    if errors:
        parser.total_receive_errors += errors
    if signed:
        parser.signing.sig_count += signed
    if parser.buf_index:  # (the buffer is empty: parsing starts only then)
        parser.buf, parser.buf_index = bytearray(), 0
    if parser.expected_length != _EXPECTED_LENGTH:
        parser.expected_length = _EXPECTED_LENGTH
    if parser.have_prefix_error:
        parser.have_prefix_error = False


LAYOUTS.update(_layouts(HOT_TYPES))

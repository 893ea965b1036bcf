"""The fast datagram parser is pymavlink's parser, only sooner: a property test.

For every type in ``fastwire.HOT_TYPES`` and for every kind of datagram a
link can carry (pymavlink-packed v1 and v2 frames, signed or not, with random
field values over their whole ranges; hand-made frames with random payload
bytes, zero-truncated or over-long payloads; several frames per datagram;
frames of other types and unknown ids; corrupted, cut and garbage bytes),
``parse_datagram_fast`` and ``wire.parse_datagram`` must return the same
messages (type, every attribute bit for bit, header, frame bytes), the same
``bad`` flag, and leave their parsers with the same counters.
``FASTWIRE_EXAMPLES=20000`` makes it a long hunt (250 examples per property
by default, a few seconds).
"""

import math
import os
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mav

from swarm_mavlink import fastwire, wire
from swarm_mavlink.fastwire import HOT_TYPES, LAYOUTS, parse_datagram_fast
from swarm_mavlink.signing import sign_outgoing
from swarm_mavlink.wire import new_parser, parse_datagram

EXAMPLES = int(os.environ.get("FASTWIRE_EXAMPLES", "250"))
"""Examples per property: 250 in the suite (a few seconds); set higher for a long hunt."""
PROPERTY = settings(
    max_examples=EXAMPLES,
    deadline=None,
    database=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
HOT = sorted((cls.msgname, cls) for cls in (layout.cls for layout in LAYOUTS.values()))
HOT_CLASSES = [cls for _, cls in HOT]
OTHER_CLASSES = [
    mav.MAVLink_param_set_message,
    mav.MAVLink_mission_item_int_message,
    mav.MAVLink_radio_status_message,
    mav.MAVLink_request_data_stream_message,
    mav.MAVLink_file_transfer_protocol_message,
]
"""Types left to pymavlink, mixed in with the hot ones."""
assert not {cls.id for cls in OTHER_CLASSES} & set(LAYOUTS)
UNKNOWN_IDS = [60000, 255, 16777215]  # ids this dialect does not define
assert all(i not in mav.mavlink_map for i in UNKNOWN_IDS)

INTS = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}


def _scalar(kind: str, length: int):
    if kind == "float":
        return st.floats(width=32)  # NaN and infinities included
    if kind == "double":
        return st.floats()
    if kind == "char":
        return st.binary(max_size=length) if length else st.binary(min_size=1, max_size=1)
    lo, hi = INTS[kind]
    return st.one_of(st.integers(lo, hi), st.sampled_from([lo, hi, 0]))


def _field(kind: str, length: int):
    if length and kind != "char":
        return st.lists(_scalar(kind, 0), min_size=length, max_size=length)
    return _scalar(kind, length)


def array_lengths(cls) -> list[int]:
    """Each field's array length (0: not an array), in constructor order."""
    by_name = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    return [by_name[name] for name in cls.fieldnames]


def message_of(cls):
    """Random field values for ``cls``, over each field's whole range."""
    fields = [
        _field(kind, length)
        for kind, length in zip(cls.fieldtypes, array_lengths(cls), strict=True)
    ]
    return st.tuples(*fields).map(lambda values: cls(*values))


senders = st.fixed_dictionaries(
    {
        "sysid": st.integers(0, 255),
        "compid": st.integers(0, 255),
        "seq": st.integers(0, 255),
        "v1": st.booleans(),
        "signed": st.one_of(
            st.none(), st.tuples(st.binary(min_size=32, max_size=32), st.integers(0, 255))
        ),
    }
)


def pack(msg, sender) -> bytes:
    """``msg`` packed by pymavlink as ``sender`` would send it."""
    packer = mav.MAVLink(None, srcSystem=sender["sysid"], srcComponent=sender["compid"])
    packer.seq = sender["seq"]
    v1 = sender["v1"] and msg.get_msgId() < 256
    if sender["signed"] is not None and not v1:
        key, link_id = sender["signed"]
        sign_outgoing(packer, key, link_id)
    return msg.pack(packer, force_mavlink1=v1)


def frame(
    msg_id: int,
    payload: bytes,
    *,
    v1: bool,
    incompat: int,
    compat: int = 0,
    seq: int,
    sysid: int,
    compid: int,
    signature: bytes,
    crc_extra: int | None = None,
) -> bytes:
    """A frame built by hand around any payload (pymavlink's CRC, unless told otherwise)."""
    if v1:
        header = struct.pack("<BBBBBB", 0xFE, len(payload), seq, sysid, compid, msg_id & 0xFF)
        signature = b""
    else:
        header = struct.pack(
            "<BBBBBBBHB",
            0xFD,
            len(payload),
            incompat,
            compat,
            seq,
            sysid,
            compid,
            msg_id & 0xFFFF,
            msg_id >> 16,
        )
        signature = signature if incompat & 1 else b""
    if crc_extra is None:
        cls = mav.mavlink_map.get(msg_id)
        crc_extra = cls.crc_extra if cls is not None else 0
    crc = mav.x25crc(header[1:] + payload + bytes([crc_extra])).crc
    return header + payload + struct.pack("<H", crc) + signature


@st.composite
def handmade(draw, classes):
    """A hand-made frame of one of ``classes``: random payload bytes of any length."""
    cls = draw(st.sampled_from(classes))
    size = cls.unpacker.size
    v1 = draw(st.booleans()) and cls.id < 256
    length = draw(st.one_of(st.just(size), st.integers(0, min(255, size + 8)), st.integers(0, 255)))
    payload = draw(st.binary(min_size=length, max_size=length))
    if draw(st.booleans()):  # trailing zeros dropped, as MAVLink 2 senders do
        payload = payload.rstrip(b"\x00")
    return frame(
        cls.id,
        payload,
        v1=v1,
        incompat=draw(st.sampled_from([0, 1])),
        compat=draw(st.sampled_from([0, 0, 1, 255])),  # ignored by MAVLink 2 receivers
        seq=draw(st.integers(0, 255)),
        sysid=draw(st.integers(0, 255)),
        compid=draw(st.integers(0, 255)),
        signature=draw(st.binary(min_size=13, max_size=13)),
    )


@st.composite
def packed(draw, classes):
    """One message of ``classes`` with random fields, packed by pymavlink."""
    cls = draw(st.sampled_from(classes))
    return pack(draw(message_of(cls)), draw(senders))


@st.composite
def unknown(draw):
    """A well-formed frame of an id the dialect does not know."""
    msg_id = draw(st.sampled_from(UNKNOWN_IDS))
    return frame(
        msg_id,
        draw(st.binary(max_size=40)),
        v1=msg_id < 256 and draw(st.booleans()),
        incompat=draw(st.sampled_from([0, 1])),
        seq=1,
        sysid=1,
        compid=1,
        signature=bytes(13),
        crc_extra=draw(st.integers(0, 255)),
    )


hot_frames = st.one_of(packed(HOT_CLASSES), handmade(HOT_CLASSES))
any_frames = st.one_of(
    hot_frames,
    packed(OTHER_CLASSES),
    handmade(OTHER_CLASSES),
    unknown(),
)
good_datagrams = st.lists(hot_frames, min_size=1, max_size=4).map(b"".join)
mixed_datagrams = st.lists(any_frames, min_size=1, max_size=5).map(b"".join)


@st.composite
def damaged(draw):
    """A datagram corrupted one way or another: flipped, cut, padded, flagged, garbage."""
    data = bytearray(draw(mixed_datagrams))
    how = draw(st.sampled_from(["flip", "cut", "insert", "append", "flags", "garbage", "empty"]))
    if how == "flip":
        at = draw(st.integers(0, len(data) - 1))
        data[at] ^= draw(st.integers(1, 255))
    elif how == "cut":
        data = data[: draw(st.integers(0, len(data) - 1))]
    elif how == "insert":
        at = draw(st.integers(0, len(data)))
        data[at:at] = draw(st.binary(min_size=1, max_size=8))
    elif how == "append":
        data += draw(st.one_of(st.binary(min_size=1, max_size=12), st.sampled_from(CUT_HEADERS)))
    elif how == "flags" and data[0] == 0xFD:
        data[2] = draw(st.integers(2, 255))
    elif how == "garbage":
        data = bytearray(draw(st.binary(max_size=64)))
    elif how == "empty":
        data = bytearray()
    return bytes(data)


CUT_HEADERS = [b"\xfd", b"\xfe", b"\xfd\x05", b"\xfe\x09\x00", b"\xfd\x00\x00\x00"]
"""Starts of frames that end before their header does."""

datagrams = st.one_of(good_datagrams, mixed_datagrams, damaged())


# ----------------------------------------------------------------- comparison


def _canon(value):
    """A value in a form where equal means bit-for-bit equal (NaN included)."""
    if isinstance(value, float):
        return ("float", struct.pack("<d", value))
    if isinstance(value, list):
        return ("list", tuple(_canon(v) for v in value))
    if isinstance(value, tuple):
        return ("tuple", tuple(_canon(v) for v in value))
    if isinstance(value, mav.MAVLink_header):
        return ("header", _canon(vars(value)))
    if isinstance(value, dict):
        return ("dict", tuple((k, _canon(v)) for k, v in value.items()))
    return (type(value).__name__, value)


def snapshot(m):
    """Everything a consumer can read off a message."""
    return (
        type(m),
        _canon(vars(m)),
        m.get_type(),
        m.get_msgId(),
        m.get_srcSystem(),
        m.get_srcComponent(),
        m.get_seq(),
        _canon(m.get_header()),
        (type(m.get_msgbuf()), bytes(m.get_msgbuf())),
        (type(m.get_payload()), bytes(m.get_payload())),
        m.get_crc(),
        m.get_signed(),
        m.get_link_id(),
        m.get_fieldnames(),
        _canon(m.to_dict()),
        str(m),
    )


def parser_state(p):
    return (
        p.total_packets_received,
        p.total_bytes_received,
        p.total_receive_errors,
        p.signing.sig_count,
        bytes(p.buf),
        p.buf_index,
        p.expected_length,
        p.have_prefix_error,
    )


def assert_same(datagram_list):
    """Both parsers, each with its own parser kept across the datagrams, agree on each."""
    ours, theirs = new_parser(), new_parser()
    for data in datagram_list:
        fast_good, fast_bad = parse_datagram_fast(ours, data)
        ref_good, ref_bad = parse_datagram(theirs, data)
        assert fast_bad == ref_bad, data.hex()
        assert [snapshot(m) for m in fast_good] == [snapshot(m) for m in ref_good], data.hex()
        assert parser_state(ours) == parser_state(theirs), data.hex()


# ------------------------------------------------------------------- properties


@PROPERTY
@given(st.lists(good_datagrams, min_size=1, max_size=3))
def test_hot_frames_decode_as_pymavlink_does(datagram_list):
    assert_same(datagram_list)


@PROPERTY
@given(st.lists(datagrams, min_size=1, max_size=4))
def test_any_datagram_parses_as_pymavlink_parses_it(datagram_list):
    assert_same(datagram_list)


@pytest.mark.parametrize("name", HOT_TYPES)
def test_every_hot_type_is_decoded_here_and_equal(name, monkeypatch):
    """Each hot type is really taken by the fast path (not handed back), for v1 and v2,
    signed and not, and still equals pymavlink; a test of equality alone would pass
    just as well if the fast path never ran."""
    cls = next(c for c in mav.mavlink_map.values() if c.msgname == name)
    assert cls.id in LAYOUTS, f"{name} is not decoded by the fast path with this pymavlink"
    senders_used = [
        {"sysid": 7, "compid": 1, "seq": 200, "v1": False, "signed": None},
        {"sysid": 7, "compid": 1, "seq": 201, "v1": True, "signed": None},
        {"sysid": 7, "compid": 1, "seq": 202, "v1": False, "signed": (bytes(range(32)), 3)},
    ]
    msgs = [_extreme(cls)]
    data = [pack(m, s) for m in msgs for s in senders_used]
    expected = [parse_datagram(new_parser(), d) for d in data]

    def refuse(*args, **kwargs):
        raise AssertionError("handed to pymavlink")

    monkeypatch.setattr(fastwire, "parse_datagram", refuse)
    monkeypatch.setattr(mav.MAVLink, "decode", refuse)
    got = [parse_datagram_fast(new_parser(), d) for d in data]
    monkeypatch.undo()
    for (g, gb), (e, eb) in zip(got, expected, strict=True):
        assert gb is eb is False
        assert [snapshot(m) for m in g] == [snapshot(m) for m in e]


def _extreme(cls):
    """A message of ``cls`` with every field at an awkward value (NaN, extremes, full strings)."""
    values = []
    for kind, length in zip(cls.fieldtypes, array_lengths(cls), strict=True):
        if kind == "float":
            one = math.nan
        elif kind == "char":
            one = b"A\x00\xffz" * 20
            one = one[: length or 1]
        else:
            one = INTS[kind][0] if kind.startswith("int") else INTS[kind][1]
        values.append([one] * length if length and kind != "char" else one)
    return cls(*values)


# ------------------------------------------------------------------ fall-backs

PLAIN = {"sysid": 1, "compid": 1, "seq": 0, "v1": False, "signed": None}


@pytest.mark.parametrize(
    "make_odd",
    [
        lambda p: setattr(p, "robust_parsing", False),
        lambda p: p.set_callback(lambda m: None),
        lambda p: setattr(p.signing, "secret_key", bytes(32)),
        lambda p: p.buf.extend(b"\xfd\x09"),
    ],
    ids=["not-robust", "callback", "signing-key", "buffered-bytes"],
)
def test_a_parser_not_in_the_plain_state_is_left_to_pymavlink(make_odd, monkeypatch):
    data = pack(_extreme(mav.MAVLink_attitude_message), PLAIN)
    calls = []
    real = fastwire.parse_datagram
    monkeypatch.setattr(fastwire, "parse_datagram", lambda p, d: calls.append(d) or real(p, d))
    ours, theirs = new_parser(), new_parser()
    make_odd(ours)
    make_odd(theirs)
    got, expected = parse_datagram_fast(ours, data), parse_datagram(theirs, data)
    assert calls == [data]
    assert got[1] == expected[1]
    assert [snapshot(m) for m in got[0]] == [snapshot(m) for m in expected[0]]


def test_ignored_crcs_are_left_to_pymavlink(monkeypatch):
    data = bytearray(pack(_extreme(mav.MAVLink_attitude_message), PLAIN))
    data[-1] ^= 0xFF  # a bad CRC, which MAV_IGNORE_CRC lets through
    monkeypatch.setattr(mav, "MAVLINK_IGNORE_CRC", 1)
    got = parse_datagram_fast(new_parser(), bytes(data))
    expected = parse_datagram(new_parser(), bytes(data))
    assert len(expected[0]) == 1
    assert not expected[1]
    assert [snapshot(m) for m in got[0]] == [snapshot(m) for m in expected[0]]


@PROPERTY
@given(st.binary(max_size=300), st.integers(0, 0xFFFF))
def test_stdlib_crc_is_mavlinks_x25(data, start):
    slow = mav._x25crc_slow()
    slow.crc = start
    slow.accumulate(data)
    assert fastwire._crc_stdlib(data, start) == slow.crc


def test_wire_is_still_the_parser_of_record():
    """The fall-back is ``wire.parse_datagram`` itself, not a copy of it."""
    assert fastwire.parse_datagram is wire.parse_datagram


def test_a_constructor_that_refuses_is_pymavlinks_to_judge(monkeypatch):
    """A hot type whose constructor raises: the frame is handed to pymavlink (BAD_DATA)."""

    def refuse(self, *args, **kwargs):
        raise ValueError("no")

    data = pack(_extreme(mav.MAVLink_attitude_message), PLAIN) + pack(
        _extreme(mav.MAVLink_heartbeat_message), PLAIN
    )
    monkeypatch.setattr(mav.MAVLink_attitude_message, "__init__", refuse)
    ours, theirs = new_parser(), new_parser()
    got, expected = parse_datagram_fast(ours, data), parse_datagram(theirs, data)
    assert expected[1] is True
    assert [m.get_type() for m in expected[0]] == ["HEARTBEAT"]
    assert got[1] is True
    assert [snapshot(m) for m in got[0]] == [snapshot(m) for m in expected[0]]
    assert parser_state(ours) == parser_state(theirs)


def test_an_exception_out_of_pymavlink_loses_the_datagram_as_there(monkeypatch):
    """parse_datagram returns nothing, bad, when pymavlink raises past its robust parsing."""
    real = mav.MAVLink.decode

    def fragile(self, msgbuf):
        if msgbuf[7] == mav.MAVLINK_MSG_ID_PARAM_SET:
            raise RuntimeError("a pymavlink bug")
        return real(self, msgbuf)

    hot = pack(_extreme(mav.MAVLink_attitude_message), PLAIN)
    other = pack(mav.MAVLink_param_set_message(1, 1, b"X", 1.0, 9), PLAIN)
    monkeypatch.setattr(mav.MAVLink, "decode", fragile)
    for data in (hot + other, other + hot, hot + other + hot):
        ours, theirs = new_parser(), new_parser()
        got, expected = parse_datagram_fast(ours, data), parse_datagram(theirs, data)
        assert expected == ([], True)
        assert got == ([], True)
        assert parser_state(ours) == parser_state(theirs)

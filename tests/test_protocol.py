"""The Python codec against the shared vectors (also read by firmware/test/test_core.cpp)."""

import random
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from inchworm_lab.board.protocol import (
    MAX_PAYLOAD,
    FrameDecoder,
    FrameError,
    GaitCommand,
    Msg,
    Packet,
    SideGait,
    cobs_decode,
    cobs_encode,
    crc16,
    decode_frame,
    encode,
    make,
)

VECTORS = Path(__file__).resolve().parents[1] / "firmware" / "test" / "protocol_vectors.txt"


def _lines(kind):
    for line in VECTORS.read_text().splitlines():
        if line.startswith(kind + " "):
            yield line.split()[1:]


def _hex(s):
    return b"" if s == "-" else bytes.fromhex(s)


@pytest.mark.parametrize("data,crc", list(_lines("crc")))
def test_crc_known_answers(data, crc):
    assert crc16(_hex(data)) == int(crc, 16)


@pytest.mark.parametrize("raw,enc", list(_lines("cobs")))
def test_cobs_known_answers(raw, enc):
    assert cobs_encode(_hex(raw)) == _hex(enc)
    assert cobs_decode(_hex(enc)) == _hex(raw)


@pytest.mark.parametrize("name,typ,seq,payload,wire", list(_lines("ok")))
def test_valid_frames(name, typ, seq, payload, wire):
    p = Packet(int(typ, 16), int(seq, 16), _hex(payload))
    assert encode(p) == _hex(wire)
    dec = FrameDecoder()
    assert dec.feed(_hex(wire)) == [p] and dec.errors == 0


@pytest.mark.parametrize("name,wire", list(_lines("bad")))
def test_invalid_frames_are_counted(name, wire):
    dec = FrameDecoder()
    assert dec.feed(_hex(wire)) == [] and dec.errors == 1


def test_layouts_round_trip():
    g = GaitCommand(11000, SideGait(0, 1500, 3500, 500, 700), SideGait(2500, 2500, 4500, 0, 820))
    p = make(Msg.SET_GAIT, 7, *g.values())
    assert len(p.payload) == 40
    assert GaitCommand.from_values(decode_frame(encode(p)[:-1]).fields()) == g
    assert g.valid() and g.direction == 1 and g.lead == 0
    rev = GaitCommand.symmetric(2000, 4000, 0, 2000, 12000, 750, -1)
    assert rev.direction == -1 and rev.right.start_ms == 0 and rev.left.start_ms == 2000
    assert GaitCommand.from_dict(__import__("dataclasses").asdict(rev)) == rev


packets = st.builds(Packet, st.integers(0, 255), st.integers(0, 255),
                    st.binary(max_size=MAX_PAYLOAD))


@settings(max_examples=300, deadline=None)
@given(st.lists(packets, max_size=5), st.binary(max_size=40))
def test_stream_recovers_after_garbage(pkts, garbage):
    """Garbage before a stream of frames costs at most one counted error per 0x00-delimited
    chunk of it, then every frame comes through."""
    dec = FrameDecoder()
    wire = garbage + b"\x00" + b"".join(encode(p) for p in pkts)
    assert dec.feed(wire) == pkts
    assert dec.errors <= garbage.count(0) + 1


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_cobs_round_trip(data):
    enc = cobs_encode(data)
    assert 0 not in enc
    assert cobs_decode(enc) == data


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=1, max_size=120).filter(lambda b: 0 not in b))
def test_decoder_never_raises(frame):
    try:
        p = decode_frame(frame)
    except FrameError:
        return
    assert encode(p)[:-1] == frame  # anything accepted is a canonical valid frame


def test_seeded_fuzz_100k_frames():
    """10^5 random and mutated frames: no crash, no hang, every corrupt frame counted."""
    rng = random.Random(2024)
    good = encode(make(Msg.START, 9, 1))
    dec = FrameDecoder()
    corrupt_accepted = 0
    for i in range(100_000):
        if i % 2:
            f = bytearray(rng.randbytes(rng.randrange(90)))
        else:
            f = bytearray(good)
            for _ in range(rng.randrange(1, 4)):
                pos = rng.randrange(len(f))
                op = rng.randrange(3)
                if op == 0:
                    f[pos] ^= 1 << rng.randrange(8)
                elif op == 1:
                    f.insert(pos, rng.randrange(256))
                elif len(f) > 1:
                    del f[pos]
        out = dec.feed(bytes(f) + b"\x00")
        if any(p.type == Msg.START for p in out) and good not in bytes(f) + b"\x00":
            corrupt_accepted += 1
    assert dec.errors > 50_000
    assert corrupt_accepted <= 3 * 50_000 // 65536 + 1

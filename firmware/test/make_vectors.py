"""Regenerate protocol_vectors.txt from the Python codec (run from the repository root).

The file is the shared specification-by-example read by tests/test_protocol.py and
firmware/test/test_core.cpp. Known-answer lines (crc, cobs) come from the CRC catalogue and the
COBS paper's examples and do not depend on this codec.
"""

from pathlib import Path

from inchworm_lab.board.protocol import GaitCommand, Msg, Packet, SideGait, encode, make

OUT = Path(__file__).with_name("protocol_vectors.txt")

lines = [
    "# Shared protocol vectors (docs/protocol.md); regenerate: firmware/test/make_vectors.py",
    "# crc <data hex> <crc16 hex>            known answers of CRC-16/CCITT-FALSE",
    "# cobs <raw hex> <encoded hex>           known COBS encodings (no delimiter)",
    "# ok <name> <type> <seq> <payload hex|-> <wire hex>   a valid frame and its packet",
    "# bad <name> <wire hex>                   a frame that must be rejected and counted",
    "crc 313233343536373839 29b1",
    "crc - ffff",
    "cobs 00 0101",
    "cobs 0000 010101",
    "cobs 11220033 0311220233",
    "cobs 11223344 0511223344",
    "cobs 11000000 0211010101",
]
oks = [
    ("hello", make(Msg.HELLO, 1)),
    ("set_gait_paper", make(Msg.SET_GAIT, 2, *GaitCommand().values())),
    ("set_gait_reverse", make(Msg.SET_GAIT, 3, *GaitCommand.symmetric(
        2000, 4000, 500, 2000, 12000, 600, -1).values())),
    ("set_gait_per_side", make(Msg.SET_GAIT, 10, *GaitCommand(
        11000, SideGait(0, 1500, 3500, 500, 700), SideGait(2500, 2500, 4500, 0, 820)).values())),
    ("start_3", make(Msg.START, 4, 3)),
    ("stop", make(Msg.STOP, 5)),
    ("status", make(Msg.STATUS, 6)),
    ("limits", make(Msg.SET_LIMITS, 7, 800, 6000, 2000, 200, 500, 0)),
    ("limits_hotter", make(Msg.SET_LIMITS, 8, 900, 8000, 1000, 240, 600, 1)),
    ("set_next_gait", make(Msg.SET_NEXT_GAIT, 11, *GaitCommand.symmetric(
        500, 1500, 200, 700, 4000, 600, -1).values())),
    ("clear_faults_mask", make(Msg.CLEAR_FAULTS, 12, 0x0100)),
    ("heartbeat", make(Msg.HEARTBEAT, 255)),
    ("estop", make(Msg.ESTOP, 0)),
    ("ack_ok", make(Msg.ACK, 2, 0x02, 0)),
    ("hello_ack", make(Msg.HELLO_ACK, 1, 3, 0, 3, 0xC0FFEE, 0x03FF, 900, 8000, 1000, 20000, 600,
                       0x2F4ACC47)),
    ("status_reply", make(Msg.STATUS_REPLY, 6, 1, 0x0110, 3, 123456, 2, 400, 12, 5, 2, 3, 1,
                          4)),
    ("telemetry", make(Msg.TELEMETRY, 0, 123456789, 2, 4321, 750, 0, 1, 0, 250, 0, 65535)),
    ("led_edge", make(Msg.LED_EDGE, 0, 2000000, 1, 1, 17)),
    ("zeros_payload", Packet(0x7E, 0, bytes(40))),
]
for name, p in oks:
    lines.append(f"ok {name} {p.type:02x} {p.seq:02x} {p.payload.hex() or '-'} {encode(p).hex()}")
good = encode(make(Msg.START, 9, 1))
flipped = bytearray(good)
flipped[2] ^= 0x01  # the seq byte: one frame, CRC mismatch
lines += [
    f"bad crc_flip {flipped.hex()}",
    f"bad truncated {good[:-3].hex()}00",
    "bad too_short 02010100",
    "bad cobs_overrun 05112200",
    "bad too_long " + ("ff" + "11" * 254) + "00",
]
OUT.write_text("\n".join(lines) + "\n")
print(f"wrote {OUT}")

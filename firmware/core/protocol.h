// Wire protocol v3 (docs/protocol.md): COBS framing, CRC-16/CCITT-FALSE, packet codec.
// Portable C++17: no heap, no exceptions, no Arduino.h.
#pragma once
#include <stddef.h>
#include <stdint.h>

namespace iw {

constexpr uint8_t kProtocolVersion = 3;
constexpr size_t kMaxPayload = 64;
constexpr size_t kMaxPacket = kMaxPayload + 4;             // type, seq, payload, crc
constexpr size_t kMaxWire = kMaxPacket + kMaxPacket / 254 + 2;  // COBS overhead + delimiter

enum MsgType : uint8_t {
  kHello = 0x01, kSetGait = 0x02, kStart = 0x03, kStop = 0x04, kStatus = 0x05,
  kSetLimits = 0x06, kHeartbeat = 0x07, kEstop = 0x08, kClearFaults = 0x09,
  kSetNextGait = 0x0A,
  kAck = 0x80, kHelloAck = 0x81, kStatusReply = 0x85, kTelemetry = 0x90, kLedEdge = 0x91,
};

enum AckError : uint8_t {
  kOk = 0, kBadLength = 1, kBadValue = 2, kBusy = 3, kFaultActive = 4, kUnknownType = 5,
  kNotConfirmed = 6,  // SET_LIMITS looser than the defaults without kAllowHotter
  kTooHot = 7,        // SET_NEXT_GAIT: a side's mean duty over a cycle exceeds the heat budget
  kTooLong = 8,       // SET_NEXT_GAIT: a side's pulse is longer than the on-time limit
};

uint16_t crc16(const uint8_t* data, size_t len);

// COBS-encode `len` bytes into `out` (capacity `cap`), without the trailing 0x00.
// Returns the encoded length, or 0 if `cap` is too small.
size_t cobs_encode(const uint8_t* in, size_t len, uint8_t* out, size_t cap);
// Decode a COBS frame (no 0x00 inside). Returns decoded length, or -1 if malformed/too long.
int cobs_decode(const uint8_t* in, size_t len, uint8_t* out, size_t cap);

struct Packet {
  uint8_t type = 0;
  uint8_t seq = 0;
  uint8_t len = 0;
  uint8_t payload[kMaxPayload] = {};
};

// Packet -> wire bytes including the trailing 0x00. Returns the byte count (0 on overflow).
size_t encode_packet(const Packet& p, uint8_t* out, size_t cap);

// Byte-stream reader: feed bytes, get whole packets. Garbage, partial and corrupt frames are
// dropped and counted, never returned.
class FrameReader {
 public:
  // Returns true when `b` completed a valid packet, stored in `out`.
  bool push(uint8_t b, Packet& out);
  uint32_t errors() const { return errors_; }

 private:
  uint8_t buf_[kMaxWire] = {};
  size_t n_ = 0;
  bool overflow_ = false;
  uint32_t errors_ = 0;
};

// Little-endian helpers.
inline void put_u16(uint8_t* p, uint16_t v) { p[0] = v & 0xff; p[1] = v >> 8; }
inline void put_u32(uint8_t* p, uint32_t v) {
  for (int i = 0; i < 4; ++i) p[i] = (v >> (8 * i)) & 0xff;
}
inline uint16_t get_u16(const uint8_t* p) { return uint16_t(p[0] | (p[1] << 8)); }
inline uint32_t get_u32(const uint8_t* p) {
  return uint32_t(p[0]) | (uint32_t(p[1]) << 8) | (uint32_t(p[2]) << 16) |
         (uint32_t(p[3]) << 24);
}

}  // namespace iw

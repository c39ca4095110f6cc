#include "protocol.h"

namespace iw {

uint16_t crc16(const uint8_t* data, size_t len) {
  uint16_t crc = 0xFFFF;
  for (size_t i = 0; i < len; ++i) {
    crc ^= uint16_t(data[i]) << 8;
    for (int b = 0; b < 8; ++b) crc = (crc & 0x8000) ? uint16_t((crc << 1) ^ 0x1021) : uint16_t(crc << 1);
  }
  return crc;
}

size_t cobs_encode(const uint8_t* in, size_t len, uint8_t* out, size_t cap) {
  if (cap < len + len / 254 + 1) return 0;
  size_t code_at = 0, o = 1;
  uint8_t code = 1;
  for (size_t i = 0; i < len; ++i) {
    if (in[i] == 0) {
      out[code_at] = code;
      code_at = o++;
      code = 1;
    } else {
      out[o++] = in[i];
      if (++code == 0xFF) {
        out[code_at] = code;
        code_at = o++;
        code = 1;
      }
    }
  }
  out[code_at] = code;
  return o;
}

int cobs_decode(const uint8_t* in, size_t len, uint8_t* out, size_t cap) {
  size_t i = 0, o = 0;
  while (i < len) {
    uint8_t code = in[i++];
    if (code == 0) return -1;
    for (uint8_t k = 1; k < code; ++k) {
      if (i >= len || in[i] == 0 || o >= cap) return -1;
      out[o++] = in[i++];
    }
    if (code != 0xFF && i < len) {
      if (o >= cap) return -1;
      out[o++] = 0;
    }
  }
  return int(o);
}

size_t encode_packet(const Packet& p, uint8_t* out, size_t cap) {
  if (p.len > kMaxPayload) return 0;
  uint8_t raw[kMaxPacket];
  raw[0] = p.type;
  raw[1] = p.seq;
  for (size_t i = 0; i < p.len; ++i) raw[2 + i] = p.payload[i];
  put_u16(raw + 2 + p.len, crc16(raw, 2 + p.len));
  size_t n = cobs_encode(raw, size_t(p.len) + 4, out, cap > 0 ? cap - 1 : 0);
  if (n == 0) return 0;
  out[n] = 0;
  return n + 1;
}

bool FrameReader::push(uint8_t b, Packet& out) {
  if (b != 0) {
    if (n_ < sizeof(buf_)) buf_[n_++] = b;
    else overflow_ = true;
    return false;
  }
  // delimiter: decode what was collected
  size_t n = n_;
  bool overflow = overflow_;
  n_ = 0;
  overflow_ = false;
  if (n == 0) return false;  // empty frame (back-to-back delimiters): not an error
  uint8_t raw[kMaxPacket];
  int m = overflow ? -1 : cobs_decode(buf_, n, raw, sizeof(raw));
  if (m < 4 || crc16(raw, size_t(m) - 2) != get_u16(raw + m - 2)) {
    ++errors_;
    return false;
  }
  out.type = raw[0];
  out.seq = raw[1];
  out.len = uint8_t(m - 4);
  for (int i = 0; i < m - 4; ++i) out.payload[i] = raw[2 + i];
  return true;
}

}  // namespace iw

#include "board.h"

namespace iw {

void BoardCore::begin(uint32_t now_us) {
  state_ = kIdle;
  faults_ = kFaultReset;
  for (int s = 0; s < 2; ++s) {
    duty_[s] = 1;  // force the first write
    set_output(s, 0, now_us);
    led_[s] = false;
    hal_.set_led(s, false);
    ever_on_[s] = false;
  }
  last_tel_us_ = now_us;
}

void BoardCore::on_byte(uint8_t b, uint32_t now_us) {
  Packet p;
  if (reader_.push(b, p)) handle(p, now_us);
}

void BoardCore::send(uint8_t type, uint8_t seq, const uint8_t* payload, uint8_t len) {
  Packet p;
  p.type = type;
  p.seq = seq;
  p.len = len;
  for (uint8_t i = 0; i < len; ++i) p.payload[i] = payload[i];
  uint8_t wire[kMaxWire];
  size_t n = encode_packet(p, wire, sizeof(wire));
  if (n) hal_.write(wire, n);
}

void BoardCore::ack(uint8_t type, uint8_t seq, uint8_t err) {
  uint8_t pl[2] = {type, err};
  send(kAck, seq, pl, 2);
}

void BoardCore::set_output(int side, uint16_t duty, uint32_t now_us) {
  if (duty == duty_[side]) return;
  bool was_on = duty_[side] > 0, on = duty > 0;
  if (on && !was_on) on_since_us_[side] = now_us;
  if (!on && was_on) off_since_us_[side] = now_us;
  if (on) ever_on_[side] = true;
  duty_[side] = duty;
  hal_.set_duty(side, duty);
  if (on != led_[side]) {
    led_[side] = on;
    hal_.set_led(side, on);
    uint8_t pl[6];
    put_u32(pl, now_us);
    pl[4] = uint8_t(side);
    pl[5] = on ? 1 : 0;
    send(kLedEdge, 0, pl, 6);
  }
}

void BoardCore::all_off(uint32_t now_us) {
  set_output(0, 0, now_us);
  set_output(1, 0, now_us);
}

void BoardCore::raise(uint16_t flag, uint32_t now_us) {
  all_off(now_us);
  faults_ |= flag;
  state_ = kFaulted;
}

void BoardCore::handle(const Packet& p, uint32_t now_us) {
  last_host_us_ = now_us;  // any valid frame proves the host alive
  const uint8_t* d = p.payload;
  switch (p.type) {
    case kHello: {
      uint8_t pl[9] = {kProtocolVersion, kFwMajor, kFwMinor};
      put_u32(pl + 3, board_id_);
      put_u16(pl + 7, kCapabilities);
      if (p.len != 0) return ack(p.type, p.seq, kBadLength);
      return send(kHelloAck, p.seq, pl, 9);
    }
    case kSetGait: {
      if (p.len != 23) return ack(p.type, p.seq, kBadLength);
      if (state_ == kRunning) return ack(p.type, p.seq, kBusy);
      Gait g;
      g.rise_ms = get_u32(d);
      g.on_ms = get_u32(d + 4);
      g.fall_ms = get_u32(d + 8);
      g.phase_ms = get_u32(d + 12);
      g.period_ms = get_u32(d + 16);
      g.duty_permille = get_u16(d + 20);
      g.direction = int8_t(d[22]);
      if (!gait_valid(g)) return ack(p.type, p.seq, kBadValue);
      gait_ = g;
      return ack(p.type, p.seq, kOk);
    }
    case kStart: {
      if (p.len != 2) return ack(p.type, p.seq, kBadLength);
      uint16_t n = get_u16(d);
      if (n == 0 || n > 10000) return ack(p.type, p.seq, kBadValue);
      if (state_ == kRunning) return ack(p.type, p.seq, kBusy);
      if (faults_) return ack(p.type, p.seq, kFaultActive);
      cycles_total_ = n;
      cycle_ = 0;
      start_us_ = now_us;
      state_ = kRunning;
      return ack(p.type, p.seq, kOk);
    }
    case kStop:
      if (p.len != 0) return ack(p.type, p.seq, kBadLength);
      all_off(now_us);
      if (state_ == kRunning) state_ = kIdle;
      return ack(p.type, p.seq, kOk);
    case kStatus: {
      if (p.len != 0) return ack(p.type, p.seq, kBadLength);
      uint8_t pl[11];
      pl[0] = state_;
      put_u16(pl + 1, faults_);
      put_u16(pl + 3, cycle_);
      put_u32(pl + 5, now_us);
      uint32_t errs = reader_.errors();
      put_u16(pl + 9, uint16_t(errs > 0xFFFF ? 0xFFFF : errs));  // saturating
      return send(kStatusReply, p.seq, pl, 11);
    }
    case kSetLimits: {
      if (p.len != 12) return ack(p.type, p.seq, kBadLength);
      if (state_ == kRunning) return ack(p.type, p.seq, kBusy);
      Limits l;
      l.duty_cap_permille = get_u16(d);
      l.max_on_ms = get_u32(d + 2);
      l.min_cool_ms = get_u32(d + 6);
      l.heartbeat_ms = get_u16(d + 10);
      if (l.duty_cap_permille > 1000 || l.max_on_ms < 100 || l.max_on_ms > 60000 ||
          l.heartbeat_ms < 10 || l.heartbeat_ms > 240)
        return ack(p.type, p.seq, kBadValue);
      limits_ = l;
      return ack(p.type, p.seq, kOk);
    }
    case kHeartbeat:
      if (p.len != 0) return ack(p.type, p.seq, kBadLength);
      return ack(p.type, p.seq, kOk);
    case kEstop:
      raise(kFaultEstop, now_us);
      return ack(p.type, p.seq, kOk);
    case kClearFaults:
      if (p.len != 0) return ack(p.type, p.seq, kBadLength);
      faults_ = 0;
      if (state_ == kFaulted) state_ = kIdle;
      return ack(p.type, p.seq, kOk);
    default:
      return ack(p.type, p.seq, kUnknownType);
  }
}

void BoardCore::telemetry(uint32_t now_us, uint32_t phase_ms) {
  uint8_t pl[17];
  put_u32(pl, now_us);
  put_u16(pl + 4, cycle_);
  put_u32(pl + 6, phase_ms);
  put_u16(pl + 10, duty_[0]);
  put_u16(pl + 12, duty_[1]);
  pl[14] = uint8_t((led_[0] ? 1 : 0) | (led_[1] ? 2 : 0));
  put_u16(pl + 15, faults_);
  send(kTelemetry, 0, pl, 17);
  last_tel_us_ = now_us;
}

void BoardCore::tick(uint32_t now_us) {
  uint32_t phase_ms = 0;
  if (state_ == kRunning) {
    // signed: a frame stamped just after the last tick must not look 71 minutes old
    if (int32_t(now_us - last_host_us_) > int32_t(limits_.heartbeat_ms) * 1000) {
      raise(kFaultHeartbeat, now_us);
    } else {
      uint32_t elapsed_ms = (now_us - start_us_) / 1000u;
      uint32_t cyc = elapsed_ms / gait_.period_ms;
      if (cyc >= cycles_total_) {
        all_off(now_us);
        state_ = kIdle;
        cycle_ = cycles_total_;
      } else {
        cycle_ = uint16_t(cyc);
        phase_ms = elapsed_ms % gait_.period_ms;
        for (int s = 0; s < 2; ++s) {
          uint32_t want = gait_duty(gait_, phase_ms, s);
          if (want > limits_.duty_cap_permille) want = limits_.duty_cap_permille;
          bool cooling = duty_[s] == 0 && ever_on_[s] &&
                         now_us - off_since_us_[s] < limits_.min_cool_ms * 1000u;
          if (cooling) want = 0;
          set_output(s, uint16_t(want), now_us);
          if (duty_[s] > 0 && now_us - on_since_us_[s] > limits_.max_on_ms * 1000u) {
            raise(s == 0 ? kFaultOnTimeLeft : kFaultOnTimeRight, now_us);
            break;
          }
        }
      }
    }
  } else {
    all_off(now_us);
  }
  uint32_t every_us = state_ == kRunning ? 20000u : 500000u;
  if (now_us - last_tel_us_ >= every_us) telemetry(now_us, phase_ms);
}

}  // namespace iw

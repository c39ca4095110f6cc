#include "board.h"

namespace iw {

// b - a, or 0 when a is later (a command stamped just after the last tick)
static inline uint64_t since(uint64_t b, uint64_t a) { return b > a ? b - a : 0; }

bool limits_valid(const Limits& l) {
  return l.duty_cap_permille <= kCeilDutyPermille && l.max_on_ms >= 100 &&
         l.max_on_ms <= kCeilOnMs && l.min_cool_ms >= kFloorCoolMs &&
         l.min_cool_ms <= 600000u && l.heartbeat_ms >= kMinHeartbeatMs &&
         l.heartbeat_ms <= kMaxHeartbeatMs && l.heat_permille <= kCeilHeatPermille;
}

const char* reset_cause_name(uint8_t cause) {
  static const char* const names[] = {"power-on", "brown-out", "watchdog", "software",
                                      "external", "unknown"};
  return names[cause <= kResetUnknown ? cause : uint8_t(kResetUnknown)];
}

static uint16_t header_crc(const Retained& r) {
  return crc16(reinterpret_cast<const uint8_t*>(&r), offsetof(Retained, header_crc));
}

bool BoardCore::retained_valid() const {
  if (r_.magic != kRetainedMagic || r_.header_crc != header_crc(r_)) return false;
  if (r_.bucket >= kHeatBuckets || r_.running > 1) return false;
  const uint64_t most = 1000ull * kHeatBucketMs * 1000u;  // a bucket at 100 % duty
  for (int s = 0; s < 2; ++s) {
    if (r_.cool_left_ms[s] > 600000u) return false;
    uint64_t sum = 0;
    for (uint32_t b = 0; b < kHeatBuckets; ++b) {
      if (r_.heat[s][b] > most) return false;
      sum += r_.heat[s][b];
    }
    if (sum != r_.heat_sum[s]) return false;  // torn by the reset mid-update, or random
  }
  return true;
}

void BoardCore::save_retained(uint64_t t) {
  for (int s = 0; s < 2; ++s) {
    // what this coil would owe if the chip reset now (its output then goes off at once)
    uint64_t owed = 0;
    const uint64_t cool = uint64_t(limits_.min_cool_ms) * 1000u;
    if (duty_[s] > 0) owed = cool;
    else if (ever_on_[s] && since(t, off_since_[s]) < cool) owed = cool - since(t, off_since_[s]);
    if (cool_until_[s] > t && cool_until_[s] - t > owed) owed = cool_until_[s] - t;
    r_.cool_left_ms[s] = uint32_t((owed + 999u) / 1000u);
  }
  r_.bucket = uint32_t(heat_bucket_ % kHeatBuckets);
  r_.running = state_ == kRunning ? 1 : 0;
  r_.magic = kRetainedMagic;
  r_.header_crc = header_crc(r_);
}

// the area under a linear ramp from 0 to a over `len` ms, the duty capped at c (permille x ms)
static uint64_t ramp_energy(uint64_t a, uint64_t c, uint64_t len) {
  if (len == 0 || a == 0) return 0;
  if (a <= c) return (a * len + 1) / 2;
  const uint64_t t_cap = len * c / a;  // when the ramp reaches the cap
  return (c * t_cap + 1) / 2 + c * (len - t_cap) + 1;
}

uint64_t side_energy(const SideGait& s, uint16_t cap) {
  const uint64_t a = s.duty_permille, c = cap, eff = a < c ? a : c;
  return ramp_energy(a, c, s.rise_ms) + eff * (s.on_ms - s.rise_ms) +
         ramp_energy(a, c, s.fall_ms);
}

bool limits_hotter(const Limits& l) {
  const Limits d;
  return l.duty_cap_permille > d.duty_cap_permille || l.max_on_ms > d.max_on_ms ||
         l.min_cool_ms < d.min_cool_ms || l.heartbeat_ms > d.heartbeat_ms ||
         l.heat_permille > d.heat_permille;
}

void BoardCore::begin(uint32_t now_us, ResetCause cause) {
  last_raw_ = now_us;
  t_ = now_us;
  state_ = kIdle;
  cause_ = cause;
  faults_ = uint16_t(kFaultReset | (cause == kResetWatchdog ? kFaultWatchdog : 0));
  restored_ = cause != kResetPowerOn && retained_valid();
  const uint64_t bucket_us = uint64_t(kHeatBucketMs) * 1000u;
  heat_bucket_ = t_ / bucket_us;
  if (restored_) {
    // the window goes on from where it was (the time the reset took counts as none: the
    // coils were off, so this errs hot): rotate the ring onto the new clock's bucket
    const uint32_t from = r_.bucket, to = uint32_t(heat_bucket_ % kHeatBuckets);
    uint64_t old[kHeatBuckets];
    for (int s = 0; s < 2; ++s) {
      for (uint32_t b = 0; b < kHeatBuckets; ++b) old[b] = r_.heat[s][b];
      for (uint32_t k = 0; k < kHeatBuckets; ++k) {
        r_.heat[s][(to + kHeatBuckets - k) % kHeatBuckets] =
            old[(from + kHeatBuckets - k) % kHeatBuckets];
      }
    }
    if (r_.running) faults_ |= kFaultResetInRun;
  } else {
    for (int s = 0; s < 2; ++s) {
      for (uint32_t b = 0; b < kHeatBuckets; ++b) r_.heat[s][b] = 0;
      r_.heat_sum[s] = 0;
      // a cold boot may follow a power cut in mid-pulse: both coils start with a cool-down
      r_.cool_left_ms[s] = Limits().min_cool_ms;
    }
  }
  for (int s = 0; s < 2; ++s) {
    duty_[s] = 1;  // force the first write
    set_output(s, 0, t_);
    led_[s] = false;
    hal_.set_led(s, false);
    ever_on_[s] = false;
    cool_until_[s] = t_ + uint64_t(r_.cool_left_ms[s]) * 1000u;
  }
  last_tel_ = last_tick_ = last_host_ = t_;
  last_type_ = last_seq_ = last_err_ = last_len_ = 0;
  limits_ = Limits();
  next_pending_ = false;
  gait_swaps_ = 0;
  hotter_count_ = 0;
  tx_dropped_ = 0;
  save_retained(t_);
}

uint64_t BoardCore::extend(uint32_t now_us) {
  // signed difference: a byte stamped just before the last tick is a little earlier, not
  // 71 minutes later
  int32_t d = int32_t(now_us - last_raw_);
  if (d > 0) {
    t_ += uint32_t(d);
    last_raw_ = now_us;
    return t_;
  }
  return t_ - uint32_t(-int64_t(d));
}

void BoardCore::on_byte(uint8_t b, uint32_t now_us) {
  Packet p;
  if (reader_.push(b, p)) handle(p, extend(now_us));
}

void BoardCore::send(uint8_t type, uint8_t seq, const uint8_t* payload, uint8_t len) {
  Packet p;
  p.type = type;
  p.seq = seq;
  p.len = len;
  for (uint8_t i = 0; i < len; ++i) p.payload[i] = payload[i];
  uint8_t wire[kMaxWire];
  size_t n = encode_packet(p, wire, sizeof(wire));
  if (n == 0) return;
  if (seq == 0 && hal_.writable() < n) {  // nobody waits for it: dropped, counted
    ++tx_dropped_;
    return;
  }
  hal_.write(wire, n);
}

// Commands whose retry must not be done twice; HEARTBEAT, STATUS and HELLO change nothing
static bool changes_state(uint8_t type) {
  return type != kHeartbeat && type != kStatus && type != kHello;
}

bool BoardCore::is_retry(const Packet& p) const {
  if (p.seq == 0 || p.type == kStop || p.type == kEstop) return false;  // always done
  if (p.type != last_type_ || p.seq != last_seq_ || p.len != last_len_) return false;
  for (uint8_t i = 0; i < p.len; ++i) {
    if (p.payload[i] != last_payload_[i]) return false;  // same seq, other command
  }
  return true;
}

void BoardCore::remember(const Packet& p) {
  last_type_ = p.type;
  last_seq_ = p.seq;
  last_len_ = p.len;
  for (uint8_t i = 0; i < p.len; ++i) last_payload_[i] = p.payload[i];
}

void BoardCore::ack(uint8_t type, uint8_t seq, uint8_t err) {
  // the answer to the command being handled is remembered with it: a retry gets the same
  if (current_ != nullptr && current_->type == type && changes_state(type)) {
    remember(*current_);
    last_err_ = err;
  }
  uint8_t pl[2] = {type, err};
  send(kAck, seq, pl, 2);
}

void BoardCore::set_output(int side, uint16_t duty, uint64_t t) {
  if (duty == duty_[side]) return;
  bool was_on = duty_[side] > 0, on = duty > 0;
  if (on && !was_on) on_since_[side] = t;
  if (!on && was_on) off_since_[side] = t;
  if (on) ever_on_[side] = true;
  duty_[side] = duty;
  hal_.set_duty(side, duty);
  if (on != led_[side]) {
    led_[side] = on;
    hal_.set_led(side, on);
    uint8_t pl[8];
    put_u32(pl, uint32_t(t));
    pl[4] = uint8_t(side);
    pl[5] = on ? 1 : 0;
    put_u16(pl + 6, edge_count_++);
    send(kLedEdge, 0, pl, 8);
  }
}

void BoardCore::all_off(uint64_t t) {
  set_output(0, 0, t);
  set_output(1, 0, t);
}

void BoardCore::raise(uint16_t flag, uint64_t t) {
  all_off(t);
  next_pending_ = false;
  faults_ |= flag;
  state_ = kFaulted;
}

uint16_t BoardCore::heat_permille(int side) const {
  return uint16_t(r_.heat_sum[side] / (uint64_t(kHeatWindowMs) * 1000u));
}

void BoardCore::integrate_heat(uint64_t t) {
  // the duty held since the last tick, into its bucket(s); buckets that leave the window are
  // subtracted from the running sum
  const uint64_t bucket_us = uint64_t(kHeatBucketMs) * 1000u;
  uint64_t from = last_tick_;
  while (from < t) {
    uint64_t idx = from / bucket_us;
    if (idx != heat_bucket_) {
      uint64_t steps = idx - heat_bucket_;
      if (steps > kHeatBuckets) steps = kHeatBuckets;
      for (uint64_t k = 1; k <= steps; ++k) {
        uint32_t b = uint32_t((heat_bucket_ + k) % kHeatBuckets);
        for (int s = 0; s < 2; ++s) {
          r_.heat_sum[s] -= r_.heat[s][b];
          r_.heat[s][b] = 0;
        }
      }
      heat_bucket_ = idx;
    }
    uint64_t to = (idx + 1) * bucket_us;
    if (to > t) to = t;
    uint32_t b = uint32_t(idx % kHeatBuckets);
    for (int s = 0; s < 2; ++s) {
      uint64_t e = uint64_t(duty_[s]) * (to - from);
      r_.heat[s][b] += e;
      r_.heat_sum[s] += e;
    }
    from = to;
  }
  last_tick_ = t;
}

void BoardCore::handle(const Packet& p, uint64_t t) {
  last_host_ = t;  // any valid frame proves the host alive
  if (changes_state(p.type) && is_retry(p)) {
    uint8_t pl[2] = {p.type, last_err_};  // a retry of the command just done: its answer
    return send(kAck, p.seq, pl, 2);
  }
  current_ = &p;
  dispatch(p, t);
  current_ = nullptr;
}

void BoardCore::dispatch(const Packet& p, uint64_t t) {
  const uint8_t* d = p.payload;
  switch (p.type) {
    case kHello: {
      if (p.len != 0) return ack(p.type, p.seq, kBadLength);
      last_type_ = last_seq_ = last_len_ = 0;  // a new session: no retry of the last one's
      uint8_t pl[29] = {kProtocolVersion, kFwMajor, kFwMinor};
      put_u32(pl + 3, board_id_);
      put_u16(pl + 7, kCapabilities);
      put_u16(pl + 9, kCeilDutyPermille);
      put_u32(pl + 11, kCeilOnMs);
      put_u32(pl + 15, kFloorCoolMs);
      put_u32(pl + 19, kHeatWindowMs);
      put_u16(pl + 23, kCeilHeatPermille);
      put_u32(pl + 25, kBuildHash);
      return send(kHelloAck, p.seq, pl, 29);
    }
    case kSetGait: {
      if (p.len != 40) return ack(p.type, p.seq, kBadLength);
      if (state_ == kRunning) return ack(p.type, p.seq, kBusy);
      Gait g;
      if (!parse_gait(p, g)) return ack(p.type, p.seq, kBadValue);
      gait_ = g;
      next_pending_ = false;
      return ack(p.type, p.seq, kOk);
    }
    case kSetNextGait: {
      // while a gait runs: the gait of the next cycle (the last one sent before the
      // boundary wins), checked against the limits now; when idle: the gait, as SET_GAIT
      if (p.len != 40) return ack(p.type, p.seq, kBadLength);
      Gait g;
      if (!parse_gait(p, g)) return ack(p.type, p.seq, kBadValue);
      const uint8_t why = check_next(g);
      if (why != kOk) return ack(p.type, p.seq, why);
      if (state_ == kRunning) {
        next_gait_ = g;
        next_pending_ = true;
      } else {
        gait_ = g;
        next_pending_ = false;
      }
      return ack(p.type, p.seq, kOk);
    }
    case kStart: {
      if (p.len != 2) return ack(p.type, p.seq, kBadLength);
      uint16_t n = get_u16(d);
      if (n == 0 || n > kMaxCycles) return ack(p.type, p.seq, kBadValue);
      if (state_ == kRunning) return ack(p.type, p.seq, kBusy);
      if (faults_) return ack(p.type, p.seq, kFaultActive);
      cycles_total_ = n;
      cycle_ = 0;
      start_ = cycle_start_ = t;
      next_pending_ = false;  // a next-cycle gait belongs to the run it was sent into
      state_ = kRunning;
      return ack(p.type, p.seq, kOk);
    }
    case kStop:
      if (p.len != 0) return ack(p.type, p.seq, kBadLength);
      all_off(t);
      next_pending_ = false;
      if (state_ == kRunning) state_ = kIdle;
      return ack(p.type, p.seq, kOk);
    case kStatus: {
      if (p.len != 0) return ack(p.type, p.seq, kBadLength);
      uint8_t pl[23];
      pl[0] = state_;
      put_u16(pl + 1, faults_);
      put_u16(pl + 3, cycle_);
      put_u32(pl + 5, uint32_t(t));
      uint32_t errs = reader_.errors();
      put_u16(pl + 9, uint16_t(errs > 0xFFFF ? 0xFFFF : errs));  // saturating
      // what was numbered so far (sent, or dropped for want of room): the host counts what
      // it lost; and how many seq-0 frames the link had no room for (saturating)
      put_u16(pl + 11, tel_count_);
      put_u16(pl + 13, edge_count_);
      put_u16(pl + 15, uint16_t(tx_dropped_ > 0xFFFF ? 0xFFFF : tx_dropped_));
      pl[17] = cause_;  // why the board last reset
      // whether its heat history survived it; whether the limits are hotter than the defaults
      // and whether a next-cycle gait waits for the boundary
      pl[18] = uint8_t((restored_ ? 1 : 0) | (limits_hotter(limits_) ? 2 : 0) |
                       (next_pending_ ? 4 : 0));
      put_u16(pl + 19, hotter_count_);  // hotter limits accepted since boot
      put_u16(pl + 21, gait_swaps_);    // next-cycle gaits swapped in since boot
      return send(kStatusReply, p.seq, pl, 23);
    }
    case kSetLimits: {
      // the limits, then a flags byte: kAllowHotter confirms limits looser than the defaults
      if (p.len != 15) return ack(p.type, p.seq, kBadLength);
      if (state_ == kRunning) return ack(p.type, p.seq, kBusy);
      Limits l;
      l.duty_cap_permille = get_u16(d);
      l.max_on_ms = get_u32(d + 2);
      l.min_cool_ms = get_u32(d + 6);
      l.heartbeat_ms = get_u16(d + 10);
      l.heat_permille = get_u16(d + 12);
      if (!limits_valid(l) || (d[14] & ~kAllowHotter) != 0) return ack(p.type, p.seq, kBadValue);
      const bool hotter = limits_hotter(l);
      if (hotter && !(d[14] & kAllowHotter)) return ack(p.type, p.seq, kNotConfirmed);
      if (hotter && hotter_count_ < 0xFFFF) ++hotter_count_;
      limits_ = l;
      return ack(p.type, p.seq, kOk);
    }
    case kHeartbeat:
      if (p.len != 0) return ack(p.type, p.seq, kBadLength);
      return ack(p.type, p.seq, kOk);
    case kEstop:
      raise(kFaultEstop, t);
      return ack(p.type, p.seq, kOk);
    case kClearFaults: {
      // no payload: every fault but a reset during a run; a u16 mask: the faults it names
      if (p.len != 0 && p.len != 2) return ack(p.type, p.seq, kBadLength);
      const uint16_t mask = p.len == 2 ? get_u16(d) : uint16_t(~kFaultResetInRun);
      faults_ = uint16_t(faults_ & ~mask);
      if (state_ == kFaulted && faults_ == 0) state_ = kIdle;
      return ack(p.type, p.seq, kOk);
    }
    default:
      return ack(p.type, p.seq, kUnknownType);
  }
}

bool BoardCore::parse_gait(const Packet& p, Gait& g) const {
  const uint8_t* d = p.payload;
  g.period_ms = get_u32(d);
  for (int s = 0; s < 2; ++s) {
    const uint8_t* q = d + 4 + 18 * s;
    g.side[s] = SideGait{get_u32(q), get_u32(q + 4), get_u32(q + 8), get_u32(q + 12),
                         get_u16(q + 16)};
  }
  return gait_valid(g);
}

// The checks a next-cycle gait passes before it is accepted: each side's pulse no longer
// than the on-time limit, and its mean duty over a cycle (capped as it will run) within the
// heat budget. (The supervisor's runtime checks still hold for the transition itself.)
uint8_t BoardCore::check_next(const Gait& g) const {
  for (const SideGait& s : g.side) {
    if (s.duty_permille == 0) continue;
    if (uint64_t(s.on_ms) + s.fall_ms > limits_.max_on_ms) return kTooLong;
    if (side_energy(s, limits_.duty_cap_permille) >
        uint64_t(limits_.heat_permille) * g.period_ms) {
      return kTooHot;
    }
  }
  return kOk;
}

void BoardCore::telemetry(uint64_t t, uint32_t phase_ms) {
  uint8_t pl[23];
  put_u32(pl, uint32_t(t));
  put_u16(pl + 4, cycle_);
  put_u32(pl + 6, phase_ms);
  put_u16(pl + 10, duty_[0]);
  put_u16(pl + 12, duty_[1]);
  pl[14] = uint8_t((led_[0] ? 1 : 0) | (led_[1] ? 2 : 0));
  put_u16(pl + 15, faults_);
  put_u16(pl + 17, heat_permille(0));
  put_u16(pl + 19, heat_permille(1));
  put_u16(pl + 21, tel_count_++);
  send(kTelemetry, 0, pl, 23);
  last_tel_ = t;
}


void BoardCore::tick(uint32_t now_us) {
  hal_.feed_watchdog();
  const uint64_t t = extend(now_us);
  integrate_heat(t);
  const uint64_t heat_limit = uint64_t(limits_.heat_permille) * kHeatWindowMs * 1000u;
  for (int s = 0; s < 2; ++s) {
    if (r_.heat_sum[s] > heat_limit) raise(s == 0 ? kFaultHeatLeft : kFaultHeatRight, t);
  }
  uint32_t phase_ms = 0;
  if (state_ == kRunning) {
    if (since(t, last_host_) > uint64_t(limits_.heartbeat_ms) * 1000u) {
      raise(kFaultHeartbeat, t);
    } else {
      // each cycle begins exactly one period (of the gait it ran) after the last: no drift,
      // and a next-cycle gait takes over at the boundary
      while (cycle_ < cycles_total_ && since(t, cycle_start_) / 1000u >= gait_.period_ms) {
        cycle_start_ += uint64_t(gait_.period_ms) * 1000u;
        ++cycle_;
        if (next_pending_) {
          gait_ = next_gait_;
          next_pending_ = false;
          ++gait_swaps_;
        }
      }
      if (cycle_ >= cycles_total_) {
        all_off(t);
        state_ = kIdle;
        cycle_ = cycles_total_;
        next_pending_ = false;
      } else {
        phase_ms = uint32_t(since(t, cycle_start_) / 1000u);
        for (int s = 0; s < 2; ++s) {
          uint32_t want = gait_duty(gait_, phase_ms, s);
          if (want > limits_.duty_cap_permille) want = limits_.duty_cap_permille;
          bool cooling = duty_[s] == 0 &&
                         ((ever_on_[s] &&
                           since(t, off_since_[s]) < uint64_t(limits_.min_cool_ms) * 1000u) ||
                          t < cool_until_[s]);
          if (cooling) want = 0;
          set_output(s, uint16_t(want), t);
          if (duty_[s] > 0 && since(t, on_since_[s]) > uint64_t(limits_.max_on_ms) * 1000u) {
            raise(s == 0 ? kFaultOnTimeLeft : kFaultOnTimeRight, t);
            break;
          }
        }
      }
    }
  } else {
    all_off(t);
  }
  const uint64_t every_us = state_ == kRunning ? 20000u : 500000u;
  if (since(t, last_tel_) >= every_us) telemetry(t, phase_ms);
  save_retained(t);
}

}  // namespace iw

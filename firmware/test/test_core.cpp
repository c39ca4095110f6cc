// Host unit tests of the portable firmware core: shared protocol vectors, waveform, safety
// supervisor, and a fuzzing loop over random and mutated frames.
// Usage: test_core <protocol_vectors.txt> [fuzz_frames]
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <algorithm>
#include <memory>
#include <fstream>
#include <cmath>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "../core/board.h"

using namespace iw;

static int g_failures = 0, g_checks = 0;
#define CHECK(cond)                                                         \
  do {                                                                      \
    ++g_checks;                                                             \
    if (!(cond)) {                                                          \
      ++g_failures;                                                         \
      fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
    }                                                                       \
  } while (0)

// memcmp is undefined for null pointers, even with n == 0 (an empty vector's data())
static bool same(const uint8_t* a, const uint8_t* b, size_t n) { return n == 0 || memcmp(a, b, n) == 0; }

static std::vector<uint8_t> unhex(const std::string& s) {
  std::vector<uint8_t> out;
  if (s == "-") return out;
  for (size_t i = 0; i + 1 < s.size(); i += 2) out.push_back(uint8_t(strtoul(s.substr(i, 2).c_str(), nullptr, 16)));
  return out;
}

struct FakeHal : Hal {
  uint16_t duty[2] = {0, 0};
  bool led[2] = {false, false};
  std::vector<uint8_t> tx;
  uint32_t max_duty_seen = 0;
  long feeds = 0;
  void set_duty(int side, uint16_t d) override {
    duty[side] = d;
    if (d > max_duty_seen) max_duty_seen = d;
  }
  void feed_watchdog() override { ++feeds; }
  void set_led(int i, bool on) override { led[i] = on; }
  void write(const uint8_t* d, size_t n) override { tx.insert(tx.end(), d, d + n); }
  std::vector<Packet> replies() {
    FrameReader r;
    std::vector<Packet> out;
    Packet p;
    for (uint8_t b : tx) if (r.push(b, p)) out.push_back(p);
    tx.clear();
    return out;
  }
};

static void send(BoardCore& b, const Packet& p, uint32_t now) {
  uint8_t wire[kMaxWire];
  size_t n = encode_packet(p, wire, sizeof(wire));
  for (size_t i = 0; i < n; ++i) b.on_byte(wire[i], now);
}

static Packet pkt(uint8_t type, uint8_t seq, std::vector<uint8_t> pl = {}) {
  Packet p;
  p.type = type;
  p.seq = seq;
  p.len = uint8_t(pl.size());
  for (size_t i = 0; i < pl.size(); ++i) p.payload[i] = pl[i];
  return p;
}

static Packet gait_packet(const Gait& g, uint8_t seq) {
  std::vector<uint8_t> pl(40);
  put_u32(&pl[0], g.period_ms);
  for (int s = 0; s < 2; ++s) {
    uint8_t* q = &pl[4 + 18 * s];
    const SideGait& d = g.side[s];
    put_u32(q, d.start_ms); put_u32(q + 4, d.rise_ms); put_u32(q + 8, d.on_ms);
    put_u32(q + 12, d.fall_ms); put_u16(q + 16, d.duty_permille);
  }
  return pkt(kSetGait, seq, pl);
}

// kAllowHotter by default: most tests play a host that confirms (the ceilings hold anyway)
static Packet next_gait_packet(const Gait& g, uint8_t seq) {
  Packet p = gait_packet(g, seq);
  p.type = kSetNextGait;
  return p;
}

static Packet limits_packet(const Limits& l, uint8_t seq, uint8_t flags = kAllowHotter) {
  std::vector<uint8_t> pl(15);
  pl[14] = flags;
  put_u16(&pl[0], l.duty_cap_permille); put_u32(&pl[2], l.max_on_ms);
  put_u32(&pl[6], l.min_cool_ms); put_u16(&pl[10], l.heartbeat_ms);
  put_u16(&pl[12], l.heat_permille);
  return pkt(kSetLimits, seq, pl);
}

static Packet start_packet(uint16_t cycles, uint8_t seq) {
  std::vector<uint8_t> pl(2);
  put_u16(&pl[0], cycles);
  return pkt(kStart, seq, pl);
}

static void test_vectors(const char* path) {
  std::ifstream f(path);
  CHECK(f.good());
  std::string line;
  int n = 0;
  while (std::getline(f, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ss(line);
    std::string kind;
    ss >> kind;
    if (kind == "crc") {
      std::string d, c;
      ss >> d >> c;
      auto data = unhex(d);
      CHECK(crc16(data.data(), data.size()) == strtoul(c.c_str(), nullptr, 16));
    } else if (kind == "cobs") {
      std::string r, e;
      ss >> r >> e;
      auto raw = unhex(r), enc = unhex(e);
      uint8_t out[600];
      size_t m = cobs_encode(raw.data(), raw.size(), out, sizeof(out));
      CHECK(m == enc.size() && same(out, enc.data(), m));
      uint8_t back[600];
      int k = cobs_decode(enc.data(), enc.size(), back, sizeof(back));
      CHECK(k == int(raw.size()) && same(back, raw.data(), raw.size()));
    } else if (kind == "ok") {
      std::string name, t, s, pl, wire;
      ss >> name >> t >> s >> pl >> wire;
      auto w = unhex(wire), payload = unhex(pl);
      FrameReader r;
      Packet p;
      int got = 0;
      for (uint8_t b : w) got += r.push(b, p);
      CHECK(got == 1 && r.errors() == 0);
      CHECK(p.type == strtoul(t.c_str(), nullptr, 16) && p.seq == strtoul(s.c_str(), nullptr, 16));
      CHECK(p.len == payload.size() && same(p.payload, payload.data(), p.len));
      uint8_t enc[kMaxWire];
      size_t m = encode_packet(p, enc, sizeof(enc));
      CHECK(m == w.size() && same(enc, w.data(), m));
    } else if (kind == "bad") {
      std::string name, wire;
      ss >> name >> wire;
      auto w = unhex(wire);
      FrameReader r;
      Packet p;
      int got = 0;
      for (uint8_t b : w) got += r.push(b, p);
      if (!(got == 0 && r.errors() == 1)) fprintf(stderr, "bad vector %s accepted\n", name.c_str());
      CHECK(got == 0 && r.errors() == 1);
    }
    ++n;
  }
  CHECK(n >= 20);
  printf("vectors: %d lines checked\n", n);
}

static void test_waveform() {
  Gait g;  // the paper's gait: 2 s rise, 4 s on, step off, 2 s phase, 12 s period, 75%
  CHECK(gait_valid(g));
  for (uint32_t t = 0; t < g.period_ms; ++t) {
    // the specification, written independently in floating point
    double a = 750;
    auto spec = [&](double s) -> double {
      if (s < 0) return 0;
      if (s < 2000) return a * s / 2000;
      if (s < 4000) return a;
      return 0;
    };
    double l = spec(t), r = spec(double(t) - 2000);
    CHECK(fabs(gait_duty(g, t, 0) - l) <= 0.5);
    CHECK(fabs(gait_duty(g, t, 1) - r) <= 0.5);
  }
  Gait f = symmetric_gait(2000, 4000, 1000, 2000, 12000, 750, 1);
  CHECK(gait_valid(f));
  CHECK(trapezoid_duty(f.side[0], 4500) == 375 && trapezoid_duty(f.side[0], 5000) == 0);
  Gait rev = symmetric_gait(2000, 4000, 0, 2000, 12000, 750, -1);
  CHECK(gait_duty(rev, 1000, 1) == gait_duty(g, 1000, 0) &&
        gait_duty(rev, 3000, 0) == gait_duty(g, 3000, 1));
  // each side its own timing and amplitude (the paper's two sides differ)
  Gait own;
  own.side[0] = SideGait{0, 1500, 3500, 500, 700};
  own.side[1] = SideGait{2500, 2500, 4500, 0, 820};
  CHECK(gait_valid(own) && gait_duty(own, 1500, 0) == 700 && gait_duty(own, 3750, 0) == 350);
  CHECK(gait_duty(own, 2499, 1) == 0 && gait_duty(own, 5000, 1) == 820);
  Gait bad = g;
  bad.side[1].rise_ms = 5000;
  CHECK(!gait_valid(bad));
  bad = g;
  bad.period_ms = 5000;
  CHECK(!gait_valid(bad));
  bad = g;
  bad.side[0].start_ms = 0xFFFFFFFFu;  // start + on + fall overflows 32 bits: still refused
  CHECK(!gait_valid(bad));
  printf("waveform: every ms of a cycle matches the trapezoid, per side\n");
}

// Run the board at 1 kHz ticks with heartbeats every `hb_ms` until `until_ms`.
static void run(BoardCore& b, FakeHal& hal, uint32_t& now_us, uint32_t until_ms, uint32_t hb_ms,
                std::vector<uint16_t>* left = nullptr) {
  uint8_t seq = 100;
  while (now_us < until_ms * 1000u) {
    now_us += 1000;
    if (hb_ms && (now_us / 1000) % hb_ms == 0) send(b, pkt(kHeartbeat, seq++), now_us);
    b.tick(now_us);
    if (left) left->push_back(hal.duty[0]);
  }
}

static void test_board() {
  FakeHal hal;
  Retained ram{};
  BoardCore b(hal, 0xC0FFEE, ram);
  uint32_t now = 5000;
  b.begin(now);
  CHECK(hal.duty[0] == 0 && hal.duty[1] == 0 && (b.faults() & kFaultReset));
  // a start before the reset flag is cleared is refused
  send(b, start_packet(1, 1), now);
  auto r = hal.replies();
  CHECK(r.size() == 1 && r[0].type == kAck && r[0].payload[1] == kFaultActive && r[0].seq == 1);
  send(b, pkt(kClearFaults, 2), now);
  send(b, pkt(kHello, 3), now);
  r = hal.replies();
  CHECK(r.size() == 2 && r[1].type == kHelloAck && r[1].payload[0] == kProtocolVersion &&
        get_u32(r[1].payload + 3) == 0xC0FFEE && r[1].len == 29 &&
        get_u32(r[1].payload + 25) == kBuildHash && kBuildHash != 0 &&
        get_u16(r[1].payload + 9) == kCeilDutyPermille && get_u32(r[1].payload + 11) == kCeilOnMs);
  // paper gait, one cycle, duty within the cap, period exact on the board clock
  Gait g;
  send(b, gait_packet(g, 4), now);
  send(b, start_packet(1, 5), now);
  r = hal.replies();
  CHECK(r.size() == 2 && r[0].payload[1] == kOk && r[1].payload[1] == kOk);
  uint32_t t0 = now;
  std::vector<uint16_t> left;
  run(b, hal, now, (t0 / 1000) + 12000 + 5, 50, &left);
  CHECK(b.state() == kIdle && b.cycle() == 1 && hal.duty[0] == 0 && hal.duty[1] == 0);
  CHECK(hal.max_duty_seen == 750);
  // the cycle ended exactly 12 s after the start: the left coil turned off at 4 s
  size_t off_at = 0;
  for (size_t i = 1; i < left.size(); ++i) if (left[i - 1] > 0 && left[i] == 0) off_at = i;
  CHECK(off_at + 1 == 4000);
  // LED edges were reported: on/off for each side, numbered without gaps
  int edges = 0;
  for (auto& p : hal.replies()) {
    if (p.type != kLedEdge) continue;
    CHECK(p.len == 8 && get_u16(p.payload + 6) == edges);
    ++edges;
  }
  CHECK(edges == 4);

  // host goes silent mid-run: outputs off within the heartbeat timeout (200 ms) + 1 tick
  send(b, start_packet(3, 6), now);
  run(b, hal, now, now / 1000 + 1000, 50);
  CHECK(hal.duty[0] > 0);
  uint32_t silent_from = now;
  while (hal.duty[0] > 0 && now - silent_from < 1000000) {
    now += 1000;
    b.tick(now);
  }
  CHECK(now - silent_from <= 201000 && (b.faults() & kFaultHeartbeat) && b.state() == kFaulted);
  // a heartbeat stamped after the tick time (byte and tick clocks read separately) is fine
  send(b, pkt(kClearFaults, 60), now);
  send(b, start_packet(1, 61), now);
  send(b, pkt(kHeartbeat, 62), now + 700);
  b.tick(now + 1);
  CHECK(b.state() == kRunning);
  send(b, pkt(kStop, 63), now + 2);
  hal.replies();

  // ESTOP latches until cleared
  send(b, pkt(kClearFaults, 7), now);
  send(b, start_packet(1, 8), now);
  run(b, hal, now, now / 1000 + 500, 50);
  send(b, pkt(kEstop, 9), now);
  CHECK(hal.duty[0] == 0 && hal.duty[1] == 0 && (b.faults() & kFaultEstop));
  send(b, start_packet(1, 10), now);
  r = hal.replies();
  CHECK(r.back().payload[1] == kFaultActive);

  // a gait longer than the on-time limit trips the on-time fault
  send(b, pkt(kClearFaults, 11), now);
  Gait longg = symmetric_gait(1000, 8000, 0, 0, 12000, 750, 1);
  send(b, gait_packet(longg, 12), now);
  send(b, start_packet(1, 13), now);
  run(b, hal, now, now / 1000 + 9000, 50);  // up to 2 s cool-down, then 6 s on-time
  // both sides start together (phase 0); the right one, not cooling, trips first
  CHECK((b.faults() & (kFaultOnTimeLeft | kFaultOnTimeRight)) && b.state() == kFaulted);
  CHECK(hal.duty[0] == 0 && hal.duty[1] == 0);

  // bad values and lengths are refused
  send(b, pkt(kClearFaults, 14), now);
  Gait bad = g;
  bad.side[0].rise_ms = 0;
  hal.replies();
  send(b, gait_packet(bad, 15), now);
  send(b, pkt(kStart, 16, {1}), now);
  send(b, pkt(0x55, 17), now);
  r = hal.replies();
  CHECK(r.size() == 3 && r[0].payload[1] == kBadValue && r[1].payload[1] == kBadLength &&
        r[2].payload[1] == kUnknownType);
  printf("board: handshake, gait, LED edges, heartbeat, estop, on-time, validation\n");
}

static void test_period_drift() {
  // 100 cycles of the paper gait on the host build: the cycle index changes exactly every
  // 12000 ms of board time, i.e. zero accumulated period error
  FakeHal hal;
  Retained ram{};
  BoardCore b(hal, 1, ram);
  uint32_t now = 0;
  b.begin(now);
  send(b, pkt(kClearFaults, 1), now);
  Gait g;
  send(b, gait_packet(g, 2), now);
  send(b, start_packet(100, 3), now);
  uint16_t last = 0;
  uint32_t changes = 0, worst = 0;
  uint8_t seq = 0;
  for (uint32_t ms = 1; ms <= 100u * 12000u + 10; ++ms) {
    now = ms * 1000;
    if (ms % 100 == 0) send(b, pkt(kHeartbeat, seq++), now);
    b.tick(now);
    if (b.cycle() != last) {
      uint32_t err = ms > 12000u * b.cycle() ? ms - 12000u * b.cycle() : 12000u * b.cycle() - ms;
      if (err > worst) worst = err;
      ++changes;
      last = b.cycle();
    }
    if (ms % 1000 == 0) hal.replies();
  }
  CHECK(changes == 100 && worst == 0);
  printf("period: 100 cycles, worst period error %u ms\n", worst);
}

static void test_fuzz(long n_frames) {
  std::mt19937 rng(12345);
  FakeHal hal;
  Retained ram{};
  BoardCore b(hal, 7, ram);
  uint32_t now = 0;
  b.begin(now);
  send(b, pkt(kClearFaults, 1), now);
  Gait g;
  send(b, gait_packet(g, 2), now);  // a valid gait is loaded: only START could actuate
  hal.replies();
  uint8_t good[kMaxWire];
  size_t good_n = encode_packet(start_packet(1, 3), good, sizeof(good));
  long accepted = 0;
  for (long i = 0; i < n_frames; ++i) {
    std::vector<uint8_t> f;
    if (i % 2 == 0) {  // random bytes
      size_t len = rng() % 90;
      for (size_t k = 0; k < len; ++k) f.push_back(uint8_t(rng()));
    } else {  // mutated START frame: flip, insert or drop bytes
      f.assign(good, good + good_n);
      int muts = 1 + rng() % 3;
      for (int m = 0; m < muts; ++m) {
        size_t pos = rng() % f.size();
        switch (rng() % 3) {
          case 0: f[pos] ^= uint8_t(1u << (rng() % 8)); break;
          case 1: f.insert(f.begin() + pos, uint8_t(rng())); break;
          default: if (f.size() > 1) f.erase(f.begin() + pos);
        }
      }
    }
    f.push_back(0);
    for (uint8_t byte : f) b.on_byte(byte, now);
    now += 1000;
    b.tick(now);
    if (b.state() == kRunning) {
      // started: legitimate only if the genuine START frame survived the mutation intact
      bool genuine = std::search(f.begin(), f.end(), good, good + good_n) != f.end();
      if (!genuine) ++accepted;
      send(b, pkt(kStop, 4), now);
    }
    if (hal.tx.size() > 1 << 16) hal.tx.clear();
  }
  // a corrupt frame passes CRC-16 with probability ~2^-16 at most; and it must also decode
  // to a START with a valid count, so allow 3x the CRC rate over the mutated half
  CHECK(accepted <= 3 * (n_frames / 2) / 65536 + 1);
  CHECK(b.rx_errors() > uint32_t(n_frames / 2));
  printf("fuzz: %ld frames, %u rejected and counted, %ld corrupt frames started a gait\n",
         n_frames, b.rx_errors(), accepted);
}


static uint8_t last_ack(FakeHal& hal) {
  auto r = hal.replies();
  return r.empty() || r.back().type != kAck ? 0xFF : r.back().payload[1];
}

static void test_limits_only_tighten() {
  FakeHal hal;
  Retained ram{};
  BoardCore b(hal, 1, ram);
  uint32_t now = 0;
  b.begin(now);
  send(b, pkt(kClearFaults, 1), now);
  hal.replies();
  // the loosest request (1000 permille, 60 s on, 0 ms cool-down) and each ceiling
  // crossed alone are refused; the ceilings themselves and tighter values are accepted
  Limits loose{1000, 60000, 0, 200, 500};
  send(b, limits_packet(loose, 2), now);
  CHECK(last_ack(hal) == kBadValue);
  Limits l;
  Limits over[] = {l, l, l, l, l, l};
  over[0].duty_cap_permille = kCeilDutyPermille + 1;
  over[1].max_on_ms = kCeilOnMs + 1;
  over[2].min_cool_ms = kFloorCoolMs - 1;
  over[3].min_cool_ms = 4294968u;  // once overflowed `min_cool_ms * 1000u` to ~0.7 ms
  over[4].heat_permille = kCeilHeatPermille + 1;
  over[5].heartbeat_ms = kMaxHeartbeatMs + 1;
  uint8_t seq = 3;
  for (const Limits& o : over) {
    send(b, limits_packet(o, seq++), now);
    CHECK(last_ack(hal) == kBadValue);
  }
  Limits ceil{kCeilDutyPermille, kCeilOnMs, kFloorCoolMs, kMaxHeartbeatMs, kCeilHeatPermille};
  send(b, limits_packet(ceil, seq++), now);
  CHECK(last_ack(hal) == kOk && b.limits().duty_cap_permille == kCeilDutyPermille);
  // a 3000 ms on / 1 ms off gait: the cool-down floor keeps each coil off for >= 1 s
  Gait g = symmetric_gait(100, 3000, 0, 0, 3001, 1000, 1);
  send(b, gait_packet(g, seq++), now);
  send(b, start_packet(20, seq++), now);
  hal.replies();
  uint32_t on_ms = 0, max_on = 0, off_ms = 0, min_off = 0xFFFFFFFF, max_duty = 0;
  bool was_on = false;
  for (int ms = 0; ms < 60000; ++ms) {
    now += 1000;
    if (ms % 100 == 0) send(b, pkt(kHeartbeat, 0), now);
    b.tick(now);
    bool on = hal.duty[0] > 0;
    if (hal.duty[0] > max_duty) max_duty = hal.duty[0];
    if (on) { ++on_ms; if (!was_on && off_ms && off_ms < min_off) min_off = off_ms; off_ms = 0; }
    else { if (was_on && on_ms > max_on) max_on = on_ms; on_ms = 0; ++off_ms; }
    was_on = on;
    if (ms % 1000 == 0) hal.replies();
  }
  CHECK(max_duty <= kCeilDutyPermille && max_on <= kCeilOnMs && min_off >= kFloorCoolMs);
  printf("limits: only tightened; 100%% asked ran at %u permille, off >= %u ms between pulses\n",
         max_duty, min_off);
}

// A random host: any command with random fields (valid and not) at random times, heartbeats
// most of the time. Whatever it does, no coil exceeds the ceilings or its heat budget.
static void test_no_host_can_overheat_a_coil(int runs) {
  std::mt19937 rng32(777);
  auto rng = [&rng32]() { return uint32_t(rng32()); };
  long worst_heat = 0, worst_on = 0;
  uint32_t worst_duty = 0;
  for (int run = 0; run < runs; ++run) {
    FakeHal hal;
    Retained ram{};
  BoardCore b(hal, 1, ram);
    uint32_t now = rng();  // any start time, wrap included
    b.begin(now);
    std::vector<uint16_t> log[2];
    uint8_t seq = 1;
    for (int ms = 0; ms < 90000; ++ms) {
      now += 1000;
      if (rng() % 2500 == 0) {
        Packet p;
        switch (rng() % 8) {
          case 0: {  // mostly valid gaits, many of them hot
            Gait g;
            g.period_ms = 500 + rng() % 20000;
            for (auto& s : g.side) {
              s.start_ms = rng() % (g.period_ms / 4 + 1);
              s.fall_ms = rng() % 2 ? 0 : rng() % 1000;
              uint32_t room = g.period_ms - s.start_ms - s.fall_ms;
              s.on_ms = 1 + rng() % (room + (rng() % 8 == 0 ? 500 : 0));
              s.rise_ms = 1 + rng() % s.on_ms;
              s.duty_permille = uint16_t(rng() % 3 ? 1000 - rng() % 200 : rng() % 1100);
            }
            p = gait_packet(g, seq++);
            break;
          }
          case 1: {  // limits at or near the ceilings, some beyond
            Limits l{uint16_t(kCeilDutyPermille + 60 - rng() % 200), 100 + rng() % 9000,
                     kFloorCoolMs - 100 + rng() % 2000, uint16_t(rng() % 300),
                     uint16_t(kCeilHeatPermille + 60 - rng() % 300)};
            p = limits_packet(l, seq++, uint8_t(rng() % 2));
            break;
          }
          case 2: p = start_packet(uint16_t(rng() % 20), seq++); break;
          case 3: p = pkt(kClearFaults, seq++); break;
          case 6: p = pkt(kClearFaults, seq++); break;
          case 7: p = start_packet(uint16_t(1 + rng() % 20), seq++); break;
          case 4: p = pkt(kStop, seq++); break;
          default: p = pkt(kEstop, seq++); break;
        }
        if (seq == 0) seq = 1;
        send(b, p, now);
      }
      if (ms % 50 == 0 && (run % 4 || rng() % 8)) send(b, pkt(kHeartbeat, 0), now);
      b.tick(now);
      for (int s = 0; s < 2; ++s) log[s].push_back(hal.duty[s]);
      if (ms % 1000 == 0) hal.tx.clear();
    }
    for (int s = 0; s < 2; ++s) {
      long window = 0, on = 0;
      for (size_t i = 0; i < log[s].size(); ++i) {
        window += log[s][i];
        if (i >= kHeatWindowMs) window -= log[s][i - kHeatWindowMs];
        worst_heat = std::max(worst_heat, window);
        on = log[s][i] ? on + 1 : 0;
        worst_on = std::max(worst_on, on);
        worst_duty = std::max<uint32_t>(worst_duty, log[s][i]);
      }
    }
  }
  // the board's window is bucketed (250 ms): a true 20 s window may hold one bucket more
  const long budget = long(kCeilHeatPermille) * kHeatWindowMs +
                      long(kCeilDutyPermille) * (kHeatBucketMs + 1);
  CHECK(worst_duty <= kCeilDutyPermille && worst_on <= long(kCeilOnMs) + 1 &&
        worst_heat <= budget);
  printf("random hosts: %d x 90 s; worst duty %u, on-time %ld ms, 20 s heat %.1f%% of the "
         "ceiling's budget\n", runs, worst_duty, worst_on,
         100.0 * worst_heat / (double(kCeilHeatPermille) * kHeatWindowMs));
}

static void test_heat_budget_trips() {
  // a gait within every other limit but hotter than the budget: a 60% mean duty
  FakeHal hal;
  Retained ram{};
  BoardCore b(hal, 1, ram);
  uint32_t now = 0;
  b.begin(now);
  send(b, pkt(kClearFaults, 1), now);
  Limits l;  // default heat budget 50%
  l.duty_cap_permille = 900;
  l.min_cool_ms = 1000;
  send(b, limits_packet(l, 2), now);
  Gait g = symmetric_gait(100, 2400, 0, 0, 3400, 850, 1);  // 2.4 s of 85% every 3.4 s
  send(b, gait_packet(g, 3), now);
  send(b, start_packet(100, 4), now);
  hal.replies();
  uint32_t ms = 0;
  for (; ms < 60000 && b.state() == kRunning; ++ms) {
    now += 1000;
    if (ms % 100 == 0) send(b, pkt(kHeartbeat, 0), now);
    b.tick(now);
    if (ms % 1000 == 0) hal.replies();
  }
  CHECK(b.state() == kFaulted && (b.faults() & kFaultHeatLeft) && hal.duty[0] == 0);
  CHECK(ms > 10000);  // not at once: the budget is a mean over 20 s
  send(b, start_packet(1, 5), now);
  CHECK(last_ack(hal) == kFaultActive);  // latched until cleared
  printf("heat: a 60%% mean-duty gait tripped the 50%% budget after %u ms\n", ms);
}

static void test_watchdog() {
  // The MCU's watchdog, modelled: every tick feeds it; if it is not fed for 250 ms the chip
  // resets (outputs released, held low by the bridge's pull-downs) and boots again.
  FakeHal hal;
  Retained ram{};
  auto b = std::make_unique<BoardCore>(hal, 1, ram);
  uint32_t now = 0;
  b->begin(now);
  send(*b, pkt(kClearFaults, 1), now);
  send(*b, gait_packet(Gait(), 2), now);
  send(*b, start_packet(5, 3), now);
  for (int ms = 0; ms < 3000; ++ms) {
    now += 1000;
    if (ms % 50 == 0) send(*b, pkt(kHeartbeat, 0), now);
    b->tick(now);
  }
  CHECK(hal.duty[0] > 0 && hal.feeds >= 3000);
  // the loop stalls (a hang, a HardFault spinning): no tick, no feed
  long fed = hal.feeds;
  uint32_t stall = now, reset_at = 0;
  for (int ms = 0; ms < 1000 && !reset_at; ++ms) {
    now += 1000;
    if (hal.feeds == fed && now - stall > 250000) reset_at = now;
  }
  CHECK(reset_at != 0 && reset_at - stall <= 251000);
  hal.duty[0] = hal.duty[1] = 0;  // the reset: pins released, pulled low
  b = std::make_unique<BoardCore>(hal, 1, ram);  // the same RAM: a warm reset
  b->begin(now, kResetWatchdog);
  CHECK(hal.duty[0] == 0 && hal.duty[1] == 0);
  CHECK((b->faults() & kFaultWatchdog) && (b->faults() & kFaultReset));
  send(*b, start_packet(1, 4), now);
  CHECK(last_ack(hal) == kFaultActive);  // nothing runs until the host has seen the reset
  printf("watchdog: a stalled loop is reset after %u ms, outputs off, reset reported\n",
         (reset_at - stall) / 1000);
}

static void test_week_long_run() {
  // 7 days of board time (a sped-up clock: 10 ms ticks): the cycle count never goes back
  // and the gait ends at its requested cycle count (the 32-bit µs clock wraps 140 times)
  FakeHal hal;
  Retained ram{};
  BoardCore b(hal, 1, ram);
  uint32_t now = 0xFFFF0000u;  // start just before a wrap
  b.begin(now);
  send(b, pkt(kClearFaults, 1), now);
  Gait g = symmetric_gait(2000, 4000, 0, 2000, 61000, 750, 1);
  send(b, gait_packet(g, 2), now);
  const uint16_t cycles = 9915;  // 9915 x 61 s = 7.0 days
  send(b, start_packet(cycles, 3), now);
  hal.replies();
  Packet hb = pkt(kHeartbeat, 0);
  uint8_t wire[kMaxWire];
  size_t n = encode_packet(hb, wire, sizeof(wire));
  uint16_t last = 0;
  bool monotone = true;
  uint64_t ticks = 0;
  while (b.state() == kRunning && ticks < 80000000ull) {
    now += 10000;
    ++ticks;
    if (ticks % 10 == 0) for (size_t i = 0; i < n; ++i) b.on_byte(wire[i], now);
    b.tick(now);
    if (b.cycle() < last) monotone = false;
    last = b.cycle();
    if (ticks % 4096 == 0) hal.tx.clear();
  }
  const double days = double(ticks) * 0.01 / 86400.0;
  CHECK(monotone && b.state() == kIdle && b.cycle() == cycles && b.faults() == 0);
  CHECK(days > 6.99 && days < 7.01);
  printf("week: %.3f days, %u cycles, ended idle, cycle count monotone\n", days, b.cycle());
}

static void test_retries_are_answered_not_redone() {
  FakeHal hal;
  Retained ram{};
  BoardCore b(hal, 1, ram);
  uint32_t now = 0;
  b.begin(now);
  send(b, pkt(kClearFaults, 1), now);
  send(b, gait_packet(Gait(), 2), now);
  send(b, start_packet(3, 10), now);
  CHECK(last_ack(hal) == kOk);
  for (int ms = 0; ms < 1500; ++ms) {
    now += 1000;
    if (ms % 50 == 0) send(b, pkt(kHeartbeat, 0), now);
    b.tick(now);
  }
  hal.replies();
  uint16_t duty_before = hal.duty[0];
  send(b, start_packet(3, 10), now);  // the host did not see the ACK and sends it again
  CHECK(last_ack(hal) == kOk);        // answered as before, not BUSY
  now += 1000;
  b.tick(now);
  CHECK(hal.duty[0] >= duty_before);  // still ramping: the gait was not restarted
  send(b, start_packet(3, 11), now);  // a new START while running
  CHECK(last_ack(hal) == kBusy);
  send(b, pkt(kHello, 12), now);      // a new session forgets the last command
  send(b, pkt(kStop, 11), now);
  CHECK(last_ack(hal) == kOk && hal.duty[0] == 0);
  printf("retries: a repeated (type, seq) is answered with its ACK and not redone\n");
}

// A host that reuses sequence numbers (any host may; the project's driver does not): a
// command is a retry only when its type, seq and payload are those of the last command, and
// STOP and ESTOP are always done.
static void test_reused_sequence_numbers() {
  FakeHal hal;
  Retained ram{};
  BoardCore b(hal, 1, ram);
  uint32_t now = 0;
  b.begin(now);
  send(b, pkt(kClearFaults, 1), now);
  send(b, gait_packet(Gait(), 2), now);
  auto run_ms = [&](int ms) {
    for (int i = 0; i < ms; ++i) {
      now += 1000;
      if (i % 50 == 0) send(b, pkt(kHeartbeat, 0), now);
      b.tick(now);
    }
    hal.replies();
  };
  run_ms(2100);  // the cold boot's cool-down
  // the sequence: STOP (seq 30), START (seq 0), STOP (seq 30)
  send(b, pkt(kStop, 30), now);
  send(b, start_packet(1, 0), now);
  run_ms(500);
  CHECK(b.state() == kRunning && hal.duty[0] > 0);
  send(b, pkt(kStop, 30), now);
  CHECK(last_ack(hal) == kOk && b.state() == kIdle && hal.duty[0] == 0 && hal.duty[1] == 0);
  // the same with ESTOP
  send(b, pkt(kEstop, 31), now);
  send(b, pkt(kClearFaults, 0), now);
  send(b, start_packet(1, 0), now);
  run_ms(500);
  CHECK(b.state() == kRunning);
  send(b, pkt(kEstop, 31), now);
  CHECK(last_ack(hal) == kOk && b.state() == kFaulted && (b.faults() & kFaultEstop) &&
        hal.duty[0] == 0);
  // a STOP retried (the same seq twice, the ACK lost) is done twice: harmless, and answered
  send(b, pkt(kClearFaults, 32), now);
  send(b, pkt(kStop, 33), now);
  send(b, pkt(kStop, 33), now);
  auto r = hal.replies();
  CHECK(r.size() == 3 && r[1].payload[1] == kOk && r[2].payload[1] == kOk && r[2].seq == 33);
  // SET_LIMITS with a reused seq but other values: applied
  Limits a;
  a.duty_cap_permille = 700;
  Limits c = a;
  c.duty_cap_permille = 400;
  send(b, limits_packet(a, 40), now);
  CHECK(last_ack(hal) == kOk && b.limits().duty_cap_permille == 700);
  send(b, limits_packet(c, 40), now);
  CHECK(last_ack(hal) == kOk && b.limits().duty_cap_permille == 400);
  // ... and a refused SET_LIMITS reused with valid values is not answered with the refusal
  Limits bad = a;
  bad.duty_cap_permille = kCeilDutyPermille + 1;
  send(b, limits_packet(bad, 41), now);
  CHECK(last_ack(hal) == kBadValue);
  send(b, limits_packet(a, 41), now);
  CHECK(last_ack(hal) == kOk && b.limits().duty_cap_permille == 700);
  // SET_GAIT with a reused seq and another gait: the new gait is loaded
  Gait g2 = symmetric_gait(500, 1000, 0, 500, 3000, 600, -1);
  send(b, gait_packet(Gait(), 42), now);
  send(b, gait_packet(g2, 42), now);
  CHECK(last_ack(hal) == kOk);
  send(b, start_packet(1, 43), now);
  run_ms(300);
  CHECK(b.state() == kRunning && hal.duty[1] > 0 && hal.duty[0] == 0);  // g2 leads right
  // a genuine retry (same type, seq, payload) is still answered and not redone, even with
  // heartbeats (seq 0) in between; after another command the same START is a new one
  send(b, start_packet(1, 43), now);
  CHECK(last_ack(hal) == kOk);
  send(b, pkt(kStop, 0), now);
  CHECK(b.state() == kIdle);
  send(b, start_packet(1, 43), now);
  CHECK(last_ack(hal) == kOk && b.state() == kRunning);
  send(b, pkt(kStop, 44), now);
  printf("sequence numbers: STOP/ESTOP always done; a reused seq with another payload is a "
         "new command\n");
}

// A stray "AT\r\n" (a modem manager probing the port) before a frame: without a leading
// delimiter it joins the frame and both are lost; host frames start with 0x00, so it ends as
// a frame of its own (counted) and the command behind it is done.
static void test_a_leading_delimiter_isolates_stray_bytes() {
  FakeHal hal;
  Retained ram{};
  BoardCore b(hal, 1, ram);
  b.begin(0);
  uint8_t wire[kMaxWire];
  size_t n = encode_packet(pkt(kStatus, 9), wire, sizeof(wire));
  for (char c : std::string("AT\r\n")) b.on_byte(uint8_t(c), 0);
  for (size_t i = 0; i < n; ++i) b.on_byte(wire[i], 0);
  CHECK(hal.replies().empty() && b.rx_errors() == 1);
  for (char c : std::string("AT\r\n")) b.on_byte(uint8_t(c), 0);
  b.on_byte(0, 0);
  for (size_t i = 0; i < n; ++i) b.on_byte(wire[i], 0);
  auto r = hal.replies();
  CHECK(r.size() == 1 && r[0].type == kStatusReply && r[0].seq == 9 && b.rx_errors() == 2);
  printf("leading delimiter: a stray \"AT\\r\\n\" costs the next frame nothing\n");
}

// A link without room (the host stopped reading): telemetry and LED edges are dropped and
// counted, still numbered (the host sees the gap); a reply is never dropped.
static void test_no_room_drops_telemetry_never_a_reply() {
  struct FullHal : FakeHal {
    size_t writable() const override { return 0; }
  } hal;
  Retained ram{};
  BoardCore b(hal, 1, ram);
  uint32_t now = 0;
  b.begin(now);
  send(b, pkt(kClearFaults, 1), now);
  send(b, gait_packet(Gait(), 2), now);
  send(b, start_packet(1, 3), now);
  for (int ms = 0; ms < 3000; ++ms) {
    now += 1000;
    if (ms % 50 == 0) send(b, pkt(kHeartbeat, 0), now);
    b.tick(now);
  }
  send(b, pkt(kStatus, 4), now);
  auto r = hal.replies();
  int acks = 0, other = 0;
  for (const Packet& p : r) {
    if (p.type == kAck && p.seq != 0) ++acks;
    else if (p.type != kStatusReply) ++other;
  }
  CHECK(acks == 3 && other == 0 && r.back().type == kStatusReply);
  // 150 telemetry frames (20 ms) + 2 LED edges + 60 heartbeat ACKs, all dropped, counted
  CHECK(get_u16(r.back().payload + 15) == b.tx_dropped() && b.tx_dropped() >= 150 + 2 + 60);
  CHECK(get_u16(r.back().payload + 11) >= 150);  // numbered all the same
  printf("no room: %u frames of seq 0 dropped and counted, every reply sent\n",
         b.tx_dropped());
}

static Packet clear_mask_packet(uint16_t mask, uint8_t seq) {
  std::vector<uint8_t> pl(2);
  put_u16(&pl[0], mask);
  return pkt(kClearFaults, seq, pl);
}

// A hostile host resets the board between maximal pulses (7.9 s at 900 permille, every limit
// at its ceiling), acknowledges every fault and starts again at once, for 3 minutes, with
// every warm reset cause in turn. The heat history survives each reset: the 20 s mean duty
// of each coil stays within the ceiling's heat budget (it reached 796 permille when begin()
// zeroed it), and each reset during a pulse is a fault of its own.
static void test_resets_between_maximal_pulses() {
  FakeHal hal;
  Retained ram{};
  auto b = std::make_unique<BoardCore>(hal, 1, ram);
  uint32_t now = 0;
  b->begin(now);
  std::vector<uint16_t> log[2];
  auto tick_ms = [&](int ms, bool hb) {
    for (int i = 0; i < ms; ++i) {
      now += 1000;
      if (hb && i % 50 == 0) send(*b, pkt(kHeartbeat, 0), now);
      b->tick(now);
      for (int s = 0; s < 2; ++s) log[s].push_back(hal.duty[s]);
      if (i % 1000 == 0) hal.tx.clear();
    }
  };
  const Limits ceil{kCeilDutyPermille, kCeilOnMs, kFloorCoolMs, kMaxHeartbeatMs,
                    kCeilHeatPermille};
  const Gait pulse = symmetric_gait(100, 7900, 0, 0, 7900, 900, 1);
  const ResetCause causes[] = {kResetBrownOut, kResetWatchdog, kResetSoftware, kResetExternal};
  uint8_t seq = 1;
  int resets = 0, in_run = 0, restored = 0;
  while (log[0].size() < 180000) {
    send(*b, clear_mask_packet(0xFFFF, seq++), now);
    send(*b, limits_packet(ceil, seq++), now);
    send(*b, gait_packet(pulse, seq++), now);
    send(*b, start_packet(1, seq++), now);
    if (seq > 250) seq = 1;
    tick_ms(7850, true);  // the pulse, and a reset just before it ends
    hal.duty[0] = hal.duty[1] = 0;  // the reset: pins released, pulled low
    now = uint32_t(resets) * 7777u;  // micros() starts again near 0
    b = std::make_unique<BoardCore>(hal, 1, ram);
    b->begin(now, causes[resets++ % 4]);
    restored += b->restored();
    in_run += (b->faults() & kFaultResetInRun) != 0;
    tick_ms(5, false);  // the boot
  }
  long worst = 0;
  for (int s = 0; s < 2; ++s) {
    long window = 0;
    for (size_t i = 0; i < log[s].size(); ++i) {
      window += log[s][i];
      if (i >= kHeatWindowMs) window -= log[s][i - kHeatWindowMs];
      worst = std::max(worst, window);
    }
  }
  const long budget = long(kCeilHeatPermille) * kHeatWindowMs +
                      long(kCeilDutyPermille) * (kHeatBucketMs + 1);
  CHECK(worst <= budget && restored == resets && in_run > 0);
  printf("resets between maximal pulses: %d warm resets in 180 s, worst 20 s mean %.0f "
         "permille (budget %u)\n", resets, double(worst) / kHeatWindowMs, kCeilHeatPermille);
}

// Every reset cause by name; a warm reset keeps the heat only when the retained RAM checks;
// a cold boot (or RAM that fails its check) starts with both coils owing a cool-down; a reset
// during a run is a fault only a CLEAR_FAULTS naming it clears.
static void test_reset_causes_and_retained_heat() {
  const char* names[] = {"power-on", "brown-out", "watchdog", "software", "external",
                         "unknown"};
  FakeHal hal;
  Retained ram;
  memset(&ram, 0xA5, sizeof(ram));  // power-on RAM: anything
  for (uint8_t c = 0; c <= kResetUnknown; ++c) {
    BoardCore b(hal, 1, ram);
    b.begin(1000, ResetCause(c));
    CHECK(strcmp(reset_cause_name(c), names[c]) == 0);
    send(b, pkt(kStatus, 3), 1000);
    auto r = hal.replies();
    CHECK(r.size() == 1 && r[0].len == 23 && r[0].payload[17] == c);
    CHECK((r[0].payload[18] & 1) == (c == kResetPowerOn ? 0 : 1));  // valid after the first
    CHECK(bool(get_u16(r[0].payload + 1) & kFaultWatchdog) == (c == kResetWatchdog));
  }
  // a cold boot: the coils stay off for the default cool-down, then follow the gait
  {
    BoardCore b(hal, 1, ram);
    uint32_t now = 0;
    b.begin(now, kResetPowerOn);
    send(b, pkt(kClearFaults, 1), now);
    send(b, gait_packet(Gait(), 2), now);
    send(b, start_packet(1, 3), now);
    uint32_t first_on = 0;
    for (uint32_t ms = 1; ms < 3000 && !first_on; ++ms) {
      now += 1000;
      if (ms % 50 == 0) send(b, pkt(kHeartbeat, 0), now);
      b.tick(now);
      if (hal.duty[0] > 0) first_on = ms;
    }
    CHECK(first_on >= Limits().min_cool_ms && first_on <= Limits().min_cool_ms + 1);
    for (int ms = 0; ms < 1000; ++ms) {
      now += 1000;
      if (ms % 50 == 0) send(b, pkt(kHeartbeat, 0), now);
      b.tick(now);
    }
    hal.replies();
    // a reset now (during the run), warm: the heat is kept, the run's reset is a fault
    const uint16_t heat = b.heat_permille(0);
    BoardCore w(hal, 1, ram);
    w.begin(5, kResetSoftware);
    CHECK(w.restored() && w.heat_permille(0) == heat && heat > 0);
    CHECK(w.faults() == (kFaultReset | kFaultResetInRun));
    send(w, pkt(kClearFaults, 4), 5);
    CHECK(w.faults() == kFaultResetInRun && w.state() != kRunning);
    send(w, start_packet(1, 5), 5);
    CHECK(last_ack(hal) == kFaultActive);
    send(w, clear_mask_packet(kFaultResetInRun, 6), 5);
    CHECK(w.faults() == 0);
    // one bit of the retained heat flipped: not trusted, a cold start with the cool-down
    ram.heat[1][7] ^= 1u << 3;
    BoardCore c(hal, 1, ram);
    c.begin(10, kResetExternal);
    CHECK(!c.restored() && c.heat_permille(0) == 0 && (c.faults() & kFaultResetInRun) == 0);
  }
  printf("reset causes: each reported by name; warm resets keep the heat, cold boots and bad "
         "RAM owe a cool-down; a reset in a run needs its own acknowledgement\n");
}

// Limits with a safe floor: anything looser than the defaults needs the kAllowHotter flag
// (refused with kNotConfirmed otherwise, and nothing changes); an accepted hotter set is
// reported in STATUS (a flag, a count since boot); tighter limits need no flag.
static void test_hotter_limits_need_confirmation() {
  FakeHal hal;
  Retained ram{};
  BoardCore b(hal, 1, ram);
  b.begin(0);
  const Limits def;
  Limits hot[5] = {def, def, def, def, def};
  hot[0].duty_cap_permille = def.duty_cap_permille + 1;
  hot[1].max_on_ms = def.max_on_ms + 1;
  hot[2].min_cool_ms = def.min_cool_ms - 1;
  hot[3].heartbeat_ms = uint16_t(def.heartbeat_ms + 1);
  hot[4].heat_permille = uint16_t(def.heat_permille + 1);
  uint8_t seq = 1;
  for (const Limits& h : hot) {
    send(b, limits_packet(h, seq++, 0), 0);
    CHECK(last_ack(hal) == kNotConfirmed && !limits_hotter(b.limits()));
  }
  Limits tight = def;
  tight.duty_cap_permille = 500;
  tight.min_cool_ms = 3000;
  send(b, limits_packet(tight, seq++, 0), 0);
  CHECK(last_ack(hal) == kOk && b.limits().duty_cap_permille == 500 && b.hotter_count() == 0);
  send(b, limits_packet(def, seq++, 0x80), 0);  // an unknown flag: refused
  CHECK(last_ack(hal) == kBadValue);
  for (const Limits& h : hot) {
    send(b, limits_packet(h, seq++, kAllowHotter), 0);
    CHECK(last_ack(hal) == kOk && limits_hotter(b.limits()));
  }
  send(b, pkt(kStatus, seq++), 0);
  auto r = hal.replies();
  CHECK(r.size() == 1 && (r[0].payload[18] & 2) && get_u16(r[0].payload + 19) == 5);
  printf("limits: looser than the defaults only with allow-hotter (refused 5 of 5 without), "
         "reported in STATUS\n");
}

// Per-cycle gait updates: a next-cycle gait sent while a gait runs takes over exactly at the
// cycle boundary (its own period from then on); one that is too hot for the heat budget, too
// long for the on-time limit or invalid is refused with its reason and changes nothing.
static void test_next_cycle_gait() {
  FakeHal hal;
  Retained ram{};
  BoardCore b(hal, 1, ram);
  uint32_t now = 0;
  b.begin(now);
  for (int ms = 0; ms < 2100; ++ms) b.tick(now += 1000);  // the cold boot's cool-down
  Limits l;
  l.min_cool_ms = kFloorCoolMs;
  send(b, pkt(kClearFaults, 1), now);
  send(b, limits_packet(l, 2), now);
  const Gait a = symmetric_gait(50, 100, 0, 50, 1200, 400, 1);  // cool by 1200 ms
  Gait nb = symmetric_gait(200, 500, 100, 300, 1800, 600, -1);
  send(b, gait_packet(a, 3), now);
  send(b, start_packet(3, 4), now);
  hal.replies();
  const uint32_t t0 = now;
  Gait hot = nb;
  hot.side[0] = SideGait{0, 100, 1700, 0, 600};  // a mean of ~550 permille: over 500
  Gait longg = symmetric_gait(100, 6500, 0, 0, 20000, 300, 1);  // on 6.5 s > 6 s
  Gait bad = nb;
  bad.side[1].rise_ms = 0;
  std::vector<uint16_t> log[2];
  uint8_t seq = 10;
  int refused_ok = 0;
  for (uint32_t ms = 1; ms <= 5000; ++ms) {
    now += 1000;
    if (ms % 50 == 0) send(b, pkt(kHeartbeat, 0), now);
    if (ms == 400) {
      send(b, next_gait_packet(hot, seq++), now);
      refused_ok += last_ack(hal) == kTooHot;
      send(b, next_gait_packet(longg, seq++), now);
      refused_ok += last_ack(hal) == kTooLong;
      send(b, next_gait_packet(bad, seq++), now);
      refused_ok += last_ack(hal) == kBadValue;
      CHECK(!b.next_pending());
      send(b, next_gait_packet(nb, seq++), now);
      CHECK(last_ack(hal) == kOk && b.next_pending());
    }
    b.tick(now);
    for (int s = 0; s < 2; ++s) log[s].push_back(hal.duty[s]);
    if (ms % 1000 == 0) hal.replies();
  }
  CHECK(refused_ok == 3 && b.gait_swaps() == 1 && b.state() == kIdle && b.faults() == 0);
  // cycle 0 ran `a` (1200 ms), cycles 1 and 2 `nb` (1800 ms each): ended at 4800 ms
  int wrong = 0;
  for (uint32_t i = 0; i < 5000; ++i) {
    const uint32_t ms = i + 1;
    for (int s = 0; s < 2; ++s) {
      uint16_t want = 0;
      if (ms < 1200) want = gait_duty(a, ms, s);
      else if (ms < 4800) want = gait_duty(nb, (ms - 1200) % 1800, s);
      if (log[s][i] != want) ++wrong;
    }
  }
  CHECK(wrong == 0);
  (void)t0;
  // a next-cycle gait left over when a run is stopped does not reach the next run
  send(b, start_packet(5, seq++), now);
  send(b, next_gait_packet(a, seq++), now);
  CHECK(last_ack(hal) == kOk && b.next_pending());
  send(b, pkt(kStop, seq++), now);
  CHECK(!b.next_pending());
  send(b, start_packet(1, seq++), now);
  CHECK(!b.next_pending() && b.gait().period_ms == nb.period_ms);
  send(b, pkt(kStop, seq++), now);
  printf("next-cycle gait: refused too hot, too long and invalid; swapped in at the boundary, "
         "%d ms off its trapezoid\n", wrong);
}

// A host that streams random next-cycle gaits (many hot, long or invalid) into running gaits
// with every limit at its ceiling: no coil exceeds the duty or on-time ceiling or the heat
// budget, and every accepted gait ran from a cycle boundary.
static void test_no_next_gait_stream_breaks_a_ceiling(int runs) {
  std::mt19937 rng32(1717);
  auto rng = [&rng32]() { return uint32_t(rng32()); };
  long worst_heat = 0, worst_on = 0, accepted = 0, refused = 0;
  uint32_t worst_duty = 0;
  for (int run = 0; run < runs; ++run) {
    FakeHal hal;
    Retained ram{};
    BoardCore b(hal, 1, ram);
    uint32_t now = rng();
    b.begin(now);
    const Limits ceil{kCeilDutyPermille, kCeilOnMs, kFloorCoolMs, kMaxHeartbeatMs,
                      kCeilHeatPermille};
    send(b, pkt(kClearFaults, 1), now);
    send(b, limits_packet(ceil, 2), now);
    send(b, gait_packet(symmetric_gait(100, 500, 0, 200, 2000, 700, 1), 3), now);
    send(b, start_packet(kMaxCycles, 4), now);
    std::vector<uint16_t> log[2];
    uint8_t seq = 5;
    for (int ms = 0; ms < 60000; ++ms) {
      now += 1000;
      if (rng() % 300 == 0) {
        Gait g;
        g.period_ms = 200 + rng() % 9000;
        for (auto& s : g.side) {
          s.start_ms = rng() % (g.period_ms / 3 + 1);
          s.fall_ms = rng() % 2 ? 0 : rng() % 500;
          uint32_t room = g.period_ms - s.start_ms - s.fall_ms;
          s.on_ms = 1 + rng() % (room + (rng() % 10 == 0 ? 300 : 0));
          s.rise_ms = 1 + rng() % s.on_ms;
          s.duty_permille = uint16_t(rng() % 3 ? 1000 - rng() % 300 : rng() % 1001);
        }
        send(b, next_gait_packet(g, seq++), now);
        if (seq == 0) seq = 1;
        uint8_t e = last_ack(hal);
        if (e == kOk) ++accepted;
        else ++refused;
      }
      if (ms % 50 == 0) send(b, pkt(kHeartbeat, 0), now);
      b.tick(now);
      for (int s = 0; s < 2; ++s) log[s].push_back(hal.duty[s]);
      if (b.state() == kFaulted) {  // a runtime fault: the host clears it and goes on
        send(b, pkt(kClearFaults, seq++), now);
        send(b, start_packet(kMaxCycles, seq++), now);
        if (seq == 0) seq = 1;
      }
      if (ms % 1000 == 0) hal.replies();
    }
    for (int s = 0; s < 2; ++s) {
      long window = 0, on = 0;
      for (size_t i = 0; i < log[s].size(); ++i) {
        window += log[s][i];
        if (i >= kHeatWindowMs) window -= log[s][i - kHeatWindowMs];
        worst_heat = std::max(worst_heat, window);
        on = log[s][i] ? on + 1 : 0;
        worst_on = std::max(worst_on, on);
        worst_duty = std::max<uint32_t>(worst_duty, log[s][i]);
      }
    }
  }
  const long budget = long(kCeilHeatPermille) * kHeatWindowMs +
                      long(kCeilDutyPermille) * (kHeatBucketMs + 1);
  CHECK(worst_duty <= kCeilDutyPermille && worst_on <= long(kCeilOnMs) + 1 &&
        worst_heat <= budget && accepted > 0 && refused > 0);
  printf("next-gait streams: %d x 60 s, %ld accepted, %ld refused; worst duty %u, on-time %ld "
         "ms, 20 s heat %.1f%% of the ceiling's budget\n", runs, accepted, refused, worst_duty,
         worst_on, 100.0 * worst_heat / (double(kCeilHeatPermille) * kHeatWindowMs));
}

static void test_command_payload_fuzz(long n) {
  // every command with payload lengths around its own and fields at their bounds and beyond
  std::mt19937 rng32(4242);
  auto rng = [&rng32]() { return uint32_t(rng32()); };
  FakeHal hal;
  Retained ram{};
  BoardCore b(hal, 1, ram);
  uint32_t now = 0;
  b.begin(now);
  const uint8_t types[] = {kHello, kSetGait, kStart, kStop, kStatus, kSetLimits, kHeartbeat,
                           kEstop, kClearFaults, kSetNextGait, 0x0B, 0x7F, 0x80, 0xFF};
  const uint32_t edge32[] = {0, 1, 2, 99, 100, 999, 1000, 1001, kFloorCoolMs, kCeilOnMs,
                             kCeilOnMs + 1, 12000, 65535, 65536, 0x7FFFFFFF, 0xFFFFFFFE,
                             0xFFFFFFFF};
  long ok = 0;
  uint8_t seq = 1;
  for (long i = 0; i < n; ++i) {
    uint8_t type = types[rng() % sizeof(types)];
    size_t len = rng() % 4 == 0 ? rng() % (kMaxPayload + 1)
                                : size_t(type == kSetGait || type == kSetNextGait ? 40 : type == kSetLimits ? 15
                                         : type == kStart ? 2 : 0);
    std::vector<uint8_t> pl(len);
    for (size_t k = 0; k + 4 <= len; k += 4) put_u32(&pl[k], edge32[rng() % 17]);
    for (size_t k = 0; k < len; ++k) if (rng() % 8 == 0) pl[k] = uint8_t(rng());
    send(b, pkt(type, seq, pl), now);
    seq = uint8_t(seq + 1 ? seq + 1 : 1);
    int answers = 0;
    for (auto& q : hal.replies()) {
      if (q.type == kLedEdge || q.type == kTelemetry) continue;  // unsolicited
      ++answers;
      if (q.type == kAck && q.payload[1] == kOk) ++ok;
    }
    CHECK(answers == 1);  // every command gets exactly one answer
    now += 1000 * (1 + rng() % 50);
    if (rng() % 3) send(b, pkt(kHeartbeat, 0), now);
    b.tick(now);
    hal.replies();
    CHECK(b.duty(0) <= kCeilDutyPermille && b.duty(1) <= kCeilDutyPermille);
    CHECK(limits_valid(b.limits()));
  }
  printf("payload fuzz: %ld commands (%ld accepted), every one answered once, limits held\n",
         n, ok);
}

int main(int argc, char** argv) {
  if (argc < 2) {
    fprintf(stderr, "usage: %s protocol_vectors.txt [fuzz_frames]\n", argv[0]);
    return 2;
  }
  test_vectors(argv[1]);
  test_waveform();
  test_board();
  test_period_drift();
  test_limits_only_tighten();
  test_hotter_limits_need_confirmation();
  test_heat_budget_trips();
  test_no_host_can_overheat_a_coil(40);
  test_watchdog();
  test_retries_are_answered_not_redone();
  test_reused_sequence_numbers();
  test_a_leading_delimiter_isolates_stray_bytes();
  test_no_room_drops_telemetry_never_a_reply();
  test_resets_between_maximal_pulses();
  test_reset_causes_and_retained_heat();
  test_next_cycle_gait();
  test_no_next_gait_stream_breaks_a_ceiling(20);
  test_command_payload_fuzz(200000);
  test_week_long_run();
  test_fuzz(argc > 2 ? atol(argv[2]) : 1000000);
  printf("%d checks, %d failures\n", g_checks, g_failures);
  printf("%d passed, %d failed\n", g_checks - g_failures, g_failures);
  return g_failures ? 1 : 0;
}

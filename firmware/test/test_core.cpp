// Host unit tests of the portable firmware core: shared protocol vectors, waveform, safety
// supervisor, and a fuzzing loop over random and mutated frames.
// Usage: test_core <protocol_vectors.txt> [fuzz_frames]
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <algorithm>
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
  void set_duty(int side, uint16_t d) override {
    duty[side] = d;
    if (d > max_duty_seen) max_duty_seen = d;
  }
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
  std::vector<uint8_t> pl(23);
  put_u32(&pl[0], g.rise_ms); put_u32(&pl[4], g.on_ms); put_u32(&pl[8], g.fall_ms);
  put_u32(&pl[12], g.phase_ms); put_u32(&pl[16], g.period_ms);
  put_u16(&pl[20], g.duty_permille); pl[22] = uint8_t(g.direction);
  return pkt(kSetGait, seq, pl);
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
    double a = g.duty_permille;
    auto spec = [&](double s) -> double {
      if (s < 0) return 0;
      if (s < g.rise_ms) return a * s / g.rise_ms;
      if (s < g.on_ms) return a;
      return 0;
    };
    double l = spec(t), r = spec(double(t) - g.phase_ms);
    CHECK(fabs(gait_duty(g, t, 0) - l) <= 0.5);
    CHECK(fabs(gait_duty(g, t, 1) - r) <= 0.5);
  }
  Gait f = g;
  f.fall_ms = 1000;
  CHECK(gait_valid(f));
  CHECK(trapezoid_duty(f, 4500) == 375 && trapezoid_duty(f, 5000) == 0);
  Gait rev = g;
  rev.direction = -1;
  CHECK(gait_duty(rev, 1000, 1) == gait_duty(g, 1000, 0) && gait_duty(rev, 3000, 0) == gait_duty(g, 3000, 1));
  Gait bad = g;
  bad.rise_ms = 5000;
  CHECK(!gait_valid(bad));
  bad = g;
  bad.period_ms = 5000;
  CHECK(!gait_valid(bad));
  printf("waveform: every ms of a cycle matches the trapezoid\n");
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
  BoardCore b(hal, 0xC0FFEE);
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
        get_u32(r[1].payload + 3) == 0xC0FFEE);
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
  // LED edges were reported: on/off for each side
  int edges = 0;
  for (auto& p : hal.replies()) edges += p.type == kLedEdge;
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
  Gait longg;
  longg.rise_ms = 1000; longg.on_ms = 8000; longg.phase_ms = 0; longg.period_ms = 12000;
  send(b, gait_packet(longg, 12), now);
  send(b, start_packet(1, 13), now);
  run(b, hal, now, now / 1000 + 9000, 50);  // up to 2 s cool-down, then 6 s on-time
  // both sides start together (phase 0); the right one, not cooling, trips first
  CHECK((b.faults() & (kFaultOnTimeLeft | kFaultOnTimeRight)) && b.state() == kFaulted);
  CHECK(hal.duty[0] == 0 && hal.duty[1] == 0);

  // bad values and lengths are refused
  send(b, pkt(kClearFaults, 14), now);
  Gait bad = g;
  bad.rise_ms = 0;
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
  BoardCore b(hal, 1);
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
  BoardCore b(hal, 7);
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

int main(int argc, char** argv) {
  if (argc < 2) {
    fprintf(stderr, "usage: %s protocol_vectors.txt [fuzz_frames]\n", argv[0]);
    return 2;
  }
  test_vectors(argv[1]);
  test_waveform();
  test_board();
  test_period_drift();
  test_fuzz(argc > 2 ? atol(argv[2]) : 1000000);
  printf("%d checks, %d failures\n", g_checks, g_failures);
  printf("%d passed, %d failed\n", g_checks - g_failures, g_failures);
  return g_failures ? 1 : 0;
}

// Host tests of the real sketch (firmware/inchworm/inchworm.ino, included below, with the
// portable core) against the pin-level model of the XIAO SAMD21 in xiao_model/: the pins a
// coil's H-bridge input sees, ms by ms, against the duty its side is meant to have.
// Usage: test_xiao
#include <stdio.h>
#include <stdlib.h>

#include <algorithm>
#include <new>
#include <random>
#include <string>
#include <vector>

#include "Arduino.h"
#include "../inchworm/inchworm.ino"

using namespace iw;

static int g_failures = 0, g_checks = 0;
#define CHECK(cond)                                                              \
  do {                                                                           \
    ++g_checks;                                                                  \
    if (!(cond)) {                                                               \
      ++g_failures;                                                              \
      fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond);   \
    }                                                                            \
  } while (0)

namespace {

// -- the host on the USB port -----------------------------------------------------------------
uint8_t g_seq = 1;

void host_send(const Packet& p) {
  uint8_t wire[kMaxWire + 1];
  size_t n = encode_packet(p, wire + 1, sizeof(wire) - 1);
  wire[0] = 0;  // a leading delimiter, as the host driver sends
  model::host.to_board.insert(model::host.to_board.end(), wire, wire + n + 1);
}

Packet pkt(uint8_t type, uint8_t seq, const std::vector<uint8_t>& pl = {}) {
  Packet p;
  p.type = type;
  p.seq = seq;
  p.len = uint8_t(pl.size());
  for (size_t i = 0; i < pl.size(); ++i) p.payload[i] = pl[i];
  return p;
}

Packet gait_packet(const Gait& g, uint8_t seq) {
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

Packet start_packet(uint16_t cycles, uint8_t seq) {
  std::vector<uint8_t> pl(2);
  put_u16(&pl[0], cycles);
  return pkt(kStart, seq, pl);
}

// Everything the host has read so far, decoded (and forgotten).
std::vector<Packet> host_replies() {
  static FrameReader r;
  std::vector<Packet> out;
  Packet p;
  for (uint8_t b : model::host.received) if (r.push(b, p)) out.push_back(p);
  model::host.received.clear();
  return out;
}

// -- the sketch on the model ----------------------------------------------------------------
// A reset: the hardware to its reset state, the sketch's RAM zeroed (its globals built
// again, as the startup code does), .noinit RAM left as it was; then the core's main().
void boot(uint32_t rcause) {
  model::hardware_reset(rcause);
  sketch.~Sketch();
  new (&sketch) Sketch();
  initVariant();
  setup();
}

// The compare value analogWrite leaves for a duty (10-bit resolution mapped to the TCC's 16).
uint32_t compare_for(uint16_t permille) { return ((uint32_t(permille) * 1023u + 500u) / 1000u) << 6; }

struct PinCheck {
  long ms = 0, wrong[2] = {0, 0}, on_ms[2] = {0, 0}, driven_ms[2] = {0, 0};
  std::string first;
  void sample() {
    ++ms;
    for (int s = 0; s < 2; ++s) {
      const uint16_t d = board.duty(s);
      const model::PinLevel lv = model::level(uint32_t(kPwmPin[s]));
      const bool ok = d == 0 ? lv.kind == model::PinLevel::kLow
                             : lv.kind == model::PinLevel::kPwm && lv.compare == compare_for(d);
      const model::PinLevel led = model::level(uint32_t(kLedPin[s]));
      const bool led_ok = led.kind == (d > 0 ? model::PinLevel::kHigh : model::PinLevel::kLow);
      if (d > 0) ++on_ms[s];
      if (lv.kind == model::PinLevel::kPwm && lv.compare > 0) ++driven_ms[s];
      if (!ok || !led_ok) {
        if (!wrong[s]) {
          char buf[200];
          snprintf(buf, sizeof(buf),
                   "side %d at board ms %lu: duty %u permille, pin %s (compare %u, want %u), "
                   "LED %s", s, (unsigned long)(model::now_us() / 1000), d,
                   lv.kind == model::PinLevel::kPwm ? "PWM" : lv.kind == model::PinLevel::kHigh
                                                                 ? "high" : "low",
                   lv.compare, d ? compare_for(d) : 0,
                   led.kind == model::PinLevel::kHigh ? "on" : "off");
          if (first.empty()) first = buf;
        }
        ++wrong[s];
      }
    }
  }
};

// Run the sketch for `ms` of model time: the loop as fast as it goes (each turn costs
// `loop_cost_us`), heartbeats every `hb_ms`, the pins sampled at every ms boundary.
void run_ms(uint32_t ms, uint32_t hb_ms, PinCheck* check, uint32_t loop_cost_us = 20) {
  const uint32_t end = model::now_us() + ms * 1000u;
  uint32_t last_ms = model::now_us() / 1000u, last_hb = last_ms;
  while (int32_t(model::now_us() - end) < 0) {
    loop();
    model::advance_us(loop_cost_us);
    const uint32_t now_ms = model::now_us() / 1000u;
    if (hb_ms && now_ms - last_hb >= hb_ms) {
      host_send(pkt(kHeartbeat, 0));
      last_hb = now_ms;
    }
    if (check && now_ms != last_ms) {
      for (uint32_t k = last_ms; k < now_ms; ++k) check->sample();
    }
    last_ms = now_ms;
    if (model::host.received.size() > 1 << 16) host_replies();
  }
}

uint8_t next_seq() {
  g_seq = uint8_t(g_seq + 1 ? g_seq + 1 : 1);
  return g_seq;
}

// Clear the power-on fault, load the gait and start it; true when every ACK was OK.
bool start_gait(const Gait& g, uint16_t cycles) {
  host_replies();
  host_send(pkt(kHello, next_seq()));
  host_send(pkt(kClearFaults, next_seq()));
  host_send(gait_packet(g, next_seq()));
  host_send(start_packet(cycles, next_seq()));
  run_ms(5, 0, nullptr);
  int oks = 0;
  for (const Packet& p : host_replies()) {
    if (p.type == kAck && p.payload[0] != kHeartbeat && p.payload[1] == kOk) ++oks;
  }
  return oks == 3;
}

}  // namespace

static void test_each_coil_pin_follows_its_own_duty() {
  boot(PM_RCAUSE_POR);
  for (int s = 0; s < 2; ++s) CHECK(model::level(uint32_t(kPwmPin[s])).kind == model::PinLevel::kLow);
  std::vector<Gait> gaits = {Gait(), symmetric_gait(500, 1500, 700, 1000, 4000, 600, -1)};
  // overlapping sides of their own timing and amplitude, one ending while the other is on
  Gait g;
  g.period_ms = 5000;
  g.side[0] = SideGait{0, 300, 2500, 400, 780};
  g.side[1] = SideGait{900, 1200, 1300, 0, 420};
  gaits.push_back(g);
  std::mt19937 rng(17);
  for (int i = 0; i < 4; ++i) {
    Gait r;
    r.period_ms = 3000 + rng() % 5000;
    for (auto& s : r.side) {
      s.start_ms = rng() % (r.period_ms / 3);
      s.fall_ms = rng() % 2 ? 0 : rng() % 600;
      s.on_ms = 200 + rng() % (r.period_ms - s.start_ms - s.fall_ms - 200);
      s.rise_ms = 1 + rng() % s.on_ms;
      s.duty_permille = uint16_t(100 + rng() % 700);
    }
    gaits.push_back(r);
  }
  PinCheck check;
  for (const Gait& gait : gaits) {
    CHECK(start_gait(gait, 2));
    run_ms(2 * gait.period_ms + 3000, 50, &check);  // the cycles, the cool-down and idle
    CHECK(board.state() == kIdle && board.faults() == 0);
  }
  for (int s = 0; s < 2; ++s) {
    if (check.wrong[s]) {
      fprintf(stderr, "  side %d: pin wrong for %ld of %ld ms (on %ld ms by its duty, driven "
              "%ld ms)\n", s, check.wrong[s], check.ms, check.on_ms[s], check.driven_ms[s]);
    }
  }
  if (!check.first.empty()) fprintf(stderr, "  first: %s\n", check.first.c_str());
  CHECK(check.wrong[0] == 0 && check.wrong[1] == 0);
  CHECK(check.on_ms[0] > 10000 && check.on_ms[1] > 10000);
  printf("pins: %ld ms over %zu gaits; each coil's pin as its side's duty (left wrong %ld ms, "
         "right wrong %ld ms)\n", check.ms, gaits.size(), check.wrong[0], check.wrong[1]);
}

// The host's reader stalls for 5 s while it goes on writing (heartbeats, and a ping every
// 500 ms): the sketch never waits on the USB port, the tick keeps its millisecond, the coils
// follow the gait, telemetry that does not fit is dropped and counted, and every ping is
// answered, in order, once the host reads again.
static void test_a_host_that_stops_reading() {
  boot(PM_RCAUSE_POR);
  model::longest_block_us = 0;
  model::bytes_lost = 0;
  CHECK(start_gait(Gait(), 2));
  PinCheck check;
  run_ms(1000, 50, &check);
  model::longest_feed_gap_us = 0;
  model::host.reading = false;
  std::vector<uint8_t> pings;
  for (int i = 0; i < 10; ++i) {
    pings.push_back(next_seq());
    host_send(pkt(kHeartbeat, pings.back()));
    run_ms(500, 50, &check);
  }
  model::host.reading = true;
  run_ms(200, 50, &check);
  const uint8_t status_seq = next_seq();
  host_send(pkt(kStatus, status_seq));
  run_ms(50, 50, &check);
  std::vector<uint8_t> answered;
  uint16_t dropped = 0, last_tel = 0;
  int gaps = 0;
  bool first = true;
  for (const Packet& p : host_replies()) {
    if (p.type == kAck && p.seq != 0) answered.push_back(p.seq);
    if (p.type == kStatusReply && p.seq == status_seq) dropped = get_u16(p.payload + 15);
    if (p.type == kTelemetry) {
      uint16_t c = get_u16(p.payload + 21);
      if (!first && uint16_t(c - last_tel) != 1) ++gaps;
      first = false;
      last_tel = c;
    }
  }
  CHECK(model::longest_block_us == 0 && model::bytes_lost == 0);
  CHECK(model::longest_feed_gap_us <= 1100);
  CHECK(answered == pings);
  CHECK(dropped > 0 && gaps > 0);  // telemetry dropped, and numbered so the host can tell
  CHECK(board.state() == kRunning && board.faults() == 0);
  run_ms(24000, 50, &check);
  CHECK(board.state() == kIdle && board.faults() == 0 && model::wdt_resets == 0);
  CHECK(check.wrong[0] == 0 && check.wrong[1] == 0);
  printf("host stops reading 5 s: longest USB wait %u us, longest tick gap %u us, %zu of %zu "
         "pings answered, %u telemetry frames dropped and counted\n",
         model::longest_block_us, model::longest_feed_gap_us, answered.size(), pings.size(),
         dropped);
}

// 100 kB of random bytes at full speed (all of it waiting at once), heartbeats among them:
// the tick is never starved, the gait runs on, the garbage is counted; and a stray modem
// probe ("AT\r\n") costs the next frame nothing, since host frames start with a 0x00.
static void test_a_flood_of_garbage() {
  boot(PM_RCAUSE_POR);
  CHECK(start_gait(Gait(), 1));
  PinCheck check;
  run_ms(1000, 50, &check);
  model::longest_feed_gap_us = 0;
  const uint32_t errors_before = board.rx_errors();
  std::mt19937 rng(100);
  size_t sent = 0;
  while (sent < 100000) {
    for (int i = 0; i < 2500; ++i, ++sent) model::host.to_board.push_back(uint8_t(rng()));
    host_send(pkt(kHeartbeat, 0));  // the heartbeats go on, in the same stream
  }
  run_ms(3000, 50, &check);
  // all read (but the last heartbeat, sent after the last loop turn)
  CHECK(model::host.to_board.size() < kMaxWire && board.rx_errors() > errors_before);
  CHECK(board.state() == kRunning && board.faults() == 0);
  CHECK(model::longest_feed_gap_us <= 1100);
  const char* at = "AT\r\n";
  model::host.to_board.insert(model::host.to_board.end(), at, at + 4);
  const uint8_t seq = next_seq();
  host_send(pkt(kStatus, seq));
  run_ms(20, 50, &check);
  bool answered = false;
  for (const Packet& p : host_replies()) answered |= p.type == kStatusReply && p.seq == seq;
  CHECK(answered);
  run_ms(12000, 50, &check);
  CHECK(board.state() == kIdle && board.faults() == 0);
  CHECK(check.wrong[0] == 0 && check.wrong[1] == 0);
  printf("100 kB of garbage: %u bad frames counted, longest tick gap %u us, the gait ran on; "
         "a STATUS after \"AT\\r\\n\" answered\n", board.rx_errors() - errors_before,
         model::longest_feed_gap_us);
}

// Each reset cause of PM->RCAUSE reported by name in STATUS; a warm reset during a run keeps
// the heat history (.noinit) and is a fault of its own; a power-on (RAM random) does not.
static void test_reset_causes_by_name() {
  struct Case { uint32_t rcause; const char* name; };
  const Case cases[] = {{PM_RCAUSE_POR, "power-on"}, {PM_RCAUSE_BOD33, "brown-out"},
                        {PM_RCAUSE_BOD12, "brown-out"}, {PM_RCAUSE_WDT, "watchdog"},
                        {PM_RCAUSE_SYST, "software"}, {PM_RCAUSE_EXT, "external"}};
  memset(&retained, 0x5A, sizeof(retained));  // power-on RAM: anything
  for (const Case& c : cases) {
    boot(c.rcause);
    const uint8_t seq = next_seq();
    host_send(pkt(kStatus, seq));
    run_ms(5, 0, nullptr);
    int found = 0;
    for (const Packet& p : host_replies()) {
      if (p.type != kStatusReply || p.seq != seq) continue;
      ++found;
      CHECK(strcmp(reset_cause_name(p.payload[17]), c.name) == 0);
      CHECK(p.payload[18] == (c.rcause == PM_RCAUSE_POR ? 0 : 1));
    }
    CHECK(found == 1);
  }
  // a watchdog reset in mid-run: the heat survives, the run's reset is latched
  boot(PM_RCAUSE_EXT);
  CHECK(start_gait(Gait(), 3));
  run_ms(5000, 50, nullptr);
  const uint16_t heat = board.heat_permille(0);
  boot(PM_RCAUSE_WDT);
  CHECK(board.restored() && board.heat_permille(0) == heat && heat > 0);
  CHECK(board.faults() == (kFaultReset | kFaultWatchdog | kFaultResetInRun));
  for (int s = 0; s < 2; ++s) CHECK(model::level(uint32_t(kPwmPin[s])).kind == model::PinLevel::kLow);
  memset(&retained, 0x33, sizeof(retained));  // a power cut: .noinit RAM is random
  boot(PM_RCAUSE_POR);
  CHECK(!board.restored() && board.heat_permille(0) == 0);
  printf("reset causes: power-on, brown-out, watchdog, software, external reported by name; "
         "the heat survives a warm reset (%u permille kept)\n", heat);
}

int main() {
  test_each_coil_pin_follows_its_own_duty();
  test_a_host_that_stops_reading();
  test_a_flood_of_garbage();
  test_reset_causes_by_name();
  printf("%d checks, %d failures\n", g_checks, g_failures);
  return g_failures ? 1 : 0;
}

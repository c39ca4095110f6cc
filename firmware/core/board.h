// Board logic: command handling, board-timed gait, LEDs, telemetry and the safety supervisor.
// The hardware (PWM pins, LEDs, serial, watchdog) is passed in as a Hal; the clock as now_us
// arguments, so the same code runs on the XIAO, in host unit tests and in the
// firmware-in-the-loop build.
//
// Safety does not depend on the host: outputs are off at boot, whenever the state is not
// running and on every fault; the compile-time ceilings below can only be tightened by
// SET_LIMITS; every fault is latched until CLEAR_FAULTS. Time is kept in 64-bit microseconds
// (the 32-bit argument is extended tick by tick), so a run of days never wraps.
#pragma once
#include <stddef.h>
#include <stdint.h>

#include "protocol.h"
#include "waveform.h"

namespace iw {

// The build: the first 32 bits of the SHA-256 of the firmware's sources (core/*.cpp,
// core/*.h, inchworm/inchworm.ino, in name order), set by the Makefile; 0 when built
// elsewhere (the Arduino IDE). The host computes the same from its checkout and says so
// when they differ (inchworm_lab/board/protocol.py `firmware_source_hash`).
#ifndef IW_BUILD_HASH
#define IW_BUILD_HASH 0
#endif
constexpr uint32_t kBuildHash = IW_BUILD_HASH;

constexpr uint8_t kFwMajor = 0;
constexpr uint8_t kFwMinor = 3;
// telemetry, LED edges, fall time, limits, per-side gait, heat budget, sequence counters,
// watchdog, reset causes (heat kept over warm resets, the reset-in-run fault)
// per-cycle gait updates (SET_NEXT_GAIT)
constexpr uint16_t kCapabilities = 0x03FF;

// -- compile-time ceilings: the host can only tighten these -------------------------------------
constexpr uint16_t kCeilDutyPermille = 900;    // PWM duty of a coil
constexpr uint32_t kCeilOnMs = 8000;           // continuous on-time of a coil
constexpr uint32_t kFloorCoolMs = 1000;        // off-time after a coil turns off
constexpr uint16_t kMinHeartbeatMs = 10, kMaxHeartbeatMs = 240;
// heat budget (an I^2 t-style limit for a PWM-driven heater, whose mean power is the duty):
// the mean duty of each coil over the last kHeatWindowMs, in kHeatBuckets buckets
constexpr uint16_t kCeilHeatPermille = 600;
constexpr uint32_t kHeatWindowMs = 20000;
constexpr uint32_t kHeatBucketMs = 250;
constexpr uint32_t kHeatBuckets = kHeatWindowMs / kHeatBucketMs;
constexpr uint16_t kMaxCycles = 10000;

struct Hal {
  virtual void set_duty(int side, uint16_t permille) = 0;  // 0 = off, 1000 = fully on
  virtual void set_led(int led, bool on) = 0;
  // Queue bytes for the host; never blocks. Replies (seq != 0) are always written: the glue
  // reads no command while it lacks room for the reply (see inchworm.ino).
  virtual void write(const uint8_t* data, size_t len) = 0;
  // Bytes write() can take now beyond the room kept for replies: telemetry, LED edges and
  // the ACKs of seq-0 commands (nobody waits for them) that do not fit are dropped, counted.
  virtual size_t writable() const { return SIZE_MAX; }
  virtual void feed_watchdog() {}  // every tick; a loop that stops ticking is reset
  virtual ~Hal() = default;
};

struct Limits {
  uint16_t duty_cap_permille = 800;
  uint32_t max_on_ms = 6000;
  uint32_t min_cool_ms = 2000;
  uint16_t heartbeat_ms = 200;
  uint16_t heat_permille = 500;  // the largest mean duty over the heat window
};

// True when `l` is no looser than the ceilings.
bool limits_valid(const Limits& l);
// The energy (permille x ms) one cycle of `s` puts into its coil with its duty capped at
// `cap` (the exact area of the capped trapezoid, rounded up).
uint64_t side_energy(const SideGait& s, uint16_t cap);

// True when any of `l` is looser than the defaults (Limits()): SET_LIMITS then needs its
// kAllowHotter flag, and the board reports it (STATUS flags, a count since boot).
bool limits_hotter(const Limits& l);
constexpr uint8_t kAllowHotter = 1;  // SET_LIMITS flags

enum State : uint8_t { kIdle = 0, kRunning = 1, kFaulted = 2 };
enum FaultFlag : uint16_t {
  kFaultHeartbeat = 1, kFaultOnTimeLeft = 2, kFaultOnTimeRight = 4, kFaultEstop = 8,
  kFaultReset = 16, kFaultHeatLeft = 32, kFaultHeatRight = 64, kFaultWatchdog = 128,
  // a warm reset while a gait ran: cleared only by a CLEAR_FAULTS that names it (its
  // payload's mask), never by a plain CLEAR_FAULTS
  kFaultResetInRun = 256,
};

// Why the chip last reset (the SAMD21's PM->RCAUSE, read by the sketch).
enum ResetCause : uint8_t {
  kResetPowerOn = 0, kResetBrownOut = 1, kResetWatchdog = 2, kResetSoftware = 3,
  kResetExternal = 4, kResetUnknown = 5,
};

// The thermal state that must survive a warm reset: the heat window's buckets (kept here
// live) and, saved every tick, the cool-down each coil still owes and whether a gait ran.
// On the XIAO it lives in .noinit RAM (not zeroed by the startup code); begin() trusts it
// only when its magic, header CRC and bucket sums agree, otherwise (a cold boot: RAM is
// random) the heat starts at zero and both coils owe a full cool-down.
struct Retained {
  uint32_t magic;
  uint32_t bucket;            // the index of the current heat bucket
  uint32_t cool_left_ms[2];   // cool-down each coil still owes
  uint32_t running;           // 1 while a gait runs
  uint32_t header_crc;        // CRC-16 of the fields above
  uint64_t heat[2][kHeatBuckets];
  uint64_t heat_sum[2];       // the sum of each side's buckets: a check of them
};
constexpr uint32_t kRetainedMagic = 0x48454154u;  // "HEAT"

const char* reset_cause_name(uint8_t cause);

class BoardCore {
 public:
  BoardCore(Hal& hal, uint32_t board_id, Retained& retained)
      : hal_(hal), board_id_(board_id), r_(retained) {}
  // Boot: every output off, the reset flag (and the watchdog flag after a watchdog reset)
  // raised until the host clears it. After a warm reset (any cause but power-on) with valid
  // retained state, the heat window and the cool-downs go on from where they were, and a
  // reset while a gait ran raises kFaultResetInRun; otherwise both coils owe a cool-down.
  void begin(uint32_t now_us, ResetCause cause = kResetPowerOn);
  bool restored() const { return restored_; }
  ResetCause reset_cause() const { return cause_; }
  void on_byte(uint8_t b, uint32_t now_us);
  // Run the supervisor and the waveform; call at least once per millisecond.
  void tick(uint32_t now_us);

  State state() const { return state_; }
  uint16_t faults() const { return faults_; }
  uint16_t duty(int side) const { return duty_[side]; }
  bool led(int i) const { return led_[i]; }
  uint16_t cycle() const { return cycle_; }
  uint32_t rx_errors() const { return reader_.errors(); }
  uint32_t tx_dropped() const { return tx_dropped_; }
  uint16_t hotter_count() const { return hotter_count_; }
  bool next_pending() const { return next_pending_; }
  uint16_t gait_swaps() const { return gait_swaps_; }
  const Gait& gait() const { return gait_; }
  const Limits& limits() const { return limits_; }
  uint64_t time_us() const { return t_; }
  // The mean duty (permille) of a coil over the heat window so far.
  uint16_t heat_permille(int side) const;

 private:
  uint64_t extend(uint32_t now_us);
  void handle(const Packet& p, uint64_t t);
  void dispatch(const Packet& p, uint64_t t);
  void send(uint8_t type, uint8_t seq, const uint8_t* payload, uint8_t len);
  void ack(uint8_t type, uint8_t seq, uint8_t err);
  void set_output(int side, uint16_t duty, uint64_t t);
  void all_off(uint64_t t);
  void raise(uint16_t flag, uint64_t t);
  void integrate_heat(uint64_t t);
  void telemetry(uint64_t t, uint32_t phase_ms);

  Hal& hal_;
  uint32_t board_id_;
  FrameReader reader_;
  Gait gait_;
  Limits limits_;
  State state_ = kIdle;
  uint16_t faults_ = kFaultReset;
  uint64_t t_ = 0;              // board time, µs, 64-bit
  uint32_t last_raw_ = 0;       // the last 32-bit time seen
  uint64_t start_ = 0, last_host_ = 0, last_tel_ = 0, last_tick_ = 0;
  uint16_t cycles_total_ = 0, cycle_ = 0;
  uint16_t duty_[2] = {0, 0};
  bool led_[2] = {false, false};
  uint64_t on_since_[2] = {0, 0}, off_since_[2] = {0, 0};
  bool ever_on_[2] = {false, false};
  // heat: duty x µs per bucket and their running sum (in r_), the current bucket
  Retained& r_;
  uint64_t heat_bucket_ = 0;
  uint64_t cool_until_[2] = {0, 0};  // a cool-down owed from before a reset
  ResetCause cause_ = kResetPowerOn;
  bool restored_ = false;
  bool retained_valid() const;
  void save_retained(uint64_t t);
  // the last state-changing command (type, seq, payload) and the ACK it got: the same
  // command again with a non-zero seq is a retry, answered and not redone (STOP and ESTOP
  // excepted: they are always done). HEARTBEAT, STATUS and HELLO change nothing and leave it.
  bool is_retry(const Packet& p) const;
  void remember(const Packet& p);
  uint8_t last_type_ = 0, last_seq_ = 0, last_err_ = 0, last_len_ = 0;
  uint8_t last_payload_[kMaxPayload] = {};
  const Packet* current_ = nullptr;  // the command being handled (its ACK is remembered)
  uint16_t tel_count_ = 0, edge_count_ = 0;
  uint32_t tx_dropped_ = 0;  // frames of seq 0 the host link had no room for
  uint16_t hotter_count_ = 0;  // SET_LIMITS accepted hotter than the defaults, since boot
  // the gait for the next cycle (SET_NEXT_GAIT while running), swapped in at the boundary
  Gait next_gait_;
  bool next_pending_ = false;
  uint16_t gait_swaps_ = 0;
  uint64_t cycle_start_ = 0;  // board µs at which the current cycle began
  uint8_t check_next(const Gait& g) const;  // kOk or why it is refused
  bool parse_gait(const Packet& p, Gait& g) const;
};

}  // namespace iw

// Board logic: command handling, board-timed gait, LEDs, telemetry and the safety supervisor.
// The hardware (PWM pins, LEDs, serial) is passed in as a Hal; the clock as now_us arguments,
// so the same code runs on the XIAO, in host unit tests and in the firmware-in-the-loop build.
#pragma once
#include <stddef.h>
#include <stdint.h>

#include "protocol.h"
#include "waveform.h"

namespace iw {

constexpr uint8_t kFwMajor = 0;
constexpr uint8_t kFwMinor = 1;
constexpr uint16_t kCapabilities = 0x000F;  // telemetry, LED edges, fall time, limits

struct Hal {
  virtual void set_duty(int side, uint16_t permille) = 0;  // 0 = off, 1000 = fully on
  virtual void set_led(int led, bool on) = 0;
  virtual void write(const uint8_t* data, size_t len) = 0;
  virtual ~Hal() = default;
};

struct Limits {
  uint16_t duty_cap_permille = 800;
  uint32_t max_on_ms = 6000;
  uint32_t min_cool_ms = 2000;
  uint16_t heartbeat_ms = 200;
};

enum State : uint8_t { kIdle = 0, kRunning = 1, kFaulted = 2 };
enum FaultFlag : uint16_t {
  kFaultHeartbeat = 1, kFaultOnTimeLeft = 2, kFaultOnTimeRight = 4, kFaultEstop = 8,
  kFaultReset = 16,
};

class BoardCore {
 public:
  BoardCore(Hal& hal, uint32_t board_id) : hal_(hal), board_id_(board_id) {}
  // Power-on: every output off, the reset flag raised until the host clears it.
  void begin(uint32_t now_us);
  void on_byte(uint8_t b, uint32_t now_us);
  // Run the supervisor and the waveform; call at least once per millisecond.
  void tick(uint32_t now_us);

  State state() const { return state_; }
  uint16_t faults() const { return faults_; }
  uint16_t duty(int side) const { return duty_[side]; }
  bool led(int i) const { return led_[i]; }
  uint16_t cycle() const { return cycle_; }
  uint32_t rx_errors() const { return reader_.errors(); }

 private:
  void handle(const Packet& p, uint32_t now_us);
  void send(uint8_t type, uint8_t seq, const uint8_t* payload, uint8_t len);
  void ack(uint8_t type, uint8_t seq, uint8_t err);
  void set_output(int side, uint16_t duty, uint32_t now_us);
  void all_off(uint32_t now_us);
  void raise(uint16_t flag, uint32_t now_us);
  void telemetry(uint32_t now_us, uint32_t phase_ms);

  Hal& hal_;
  uint32_t board_id_;
  FrameReader reader_;
  Gait gait_;
  Limits limits_;
  State state_ = kIdle;
  uint16_t faults_ = kFaultReset;
  uint32_t start_us_ = 0, last_host_us_ = 0, last_tel_us_ = 0;
  uint16_t cycles_total_ = 0, cycle_ = 0;
  uint16_t duty_[2] = {0, 0};
  bool led_[2] = {false, false};
  uint32_t on_since_us_[2] = {0, 0}, off_since_us_[2] = {0, 0};
  bool ever_on_[2] = {false, false};
};

}  // namespace iw

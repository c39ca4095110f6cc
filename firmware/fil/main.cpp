// Firmware-in-the-loop: the portable core on a pseudo-terminal, so the host driver talks to
// the real firmware logic over a real serial device. Prints the pty path on stdout, then
// serves until killed or until stdin closes. The clock is CLOCK_MONOTONIC; the PWM and LED
// "pins" are recorded only through telemetry, exactly as the real board reports them.
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "../core/board.h"

namespace {
int g_fd = -1;

uint32_t now_us() {
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return uint32_t(uint64_t(ts.tv_sec) * 1000000u + uint64_t(ts.tv_nsec) / 1000u);
}

//: a gap between loop turns over which the process, not the board, was stalled (the XIAO's
//: loop turn is under a millisecond): a tenth of the default 200 ms heartbeat limit, so a
//: shorter stall keeps the exact 1 kHz catch-up (LED edges and cycle bounds at their own
//: millisecond) and a longer one cannot fake a heartbeat fault
constexpr uint32_t kStallUs = 20000u;

struct PtyHal : iw::Hal {
  void set_duty(int, uint16_t) override {}
  void set_led(int, bool) override {}
  void write(const uint8_t* d, size_t n) override {
    while (n > 0) {
      ssize_t k = ::write(g_fd, d, n);
      if (k < 0) {
        if (errno == EAGAIN || errno == EIO) return;  // no reader yet: drop, like a USB port
        return;
      }
      d += k;
      n -= size_t(k);
    }
  }
};
// every byte waiting on the pty, stamped with one board time
void drain(iw::BoardCore& board, uint32_t t) {
  uint8_t buf[256];
  for (;;) {
    ssize_t n = read(g_fd, buf, sizeof(buf));
    if (n <= 0) return;
    for (ssize_t i = 0; i < n; ++i) board.on_byte(buf[i], t);
    if (n < ssize_t(sizeof(buf))) return;
  }
}
}  // namespace

int main() {
  g_fd = posix_openpt(O_RDWR | O_NOCTTY);
  if (g_fd < 0 || grantpt(g_fd) != 0 || unlockpt(g_fd) != 0) {
    perror("pty");
    return 1;
  }
  termios t;
  tcgetattr(g_fd, &t);
  cfmakeraw(&t);
  tcsetattr(g_fd, TCSANOW, &t);
  fcntl(g_fd, F_SETFL, O_NONBLOCK);
  printf("%s\n", ptsname(g_fd));
  fflush(stdout);
  PtyHal hal;
  static iw::Retained retained;  // zeroed: a cold boot
  iw::BoardCore board(hal, 0x46494C, retained);  // "FIL"
  board.begin(now_us());
  uint32_t last = now_us();
  bool hung_up = false;
  for (;;) {
    // with no client on the pty, the master reports POLLHUP at once: poll only stdin then,
    // so an idle loop still sleeps a millisecond instead of spinning
    pollfd fds[2] = {{0, POLLIN, 0}, {g_fd, POLLIN, 0}};
    poll(fds, hung_up ? 1 : 2, 1);
    hung_up = !hung_up && (fds[1].revents & POLLHUP);
    if (fds[0].revents & (POLLIN | POLLHUP)) {
      char c;
      if (read(0, &c, 1) <= 0) return 0;  // parent gone: exit
    }
    uint32_t now = now_us();
    if (now - last > kStallUs) {
      // This process was not scheduled for longer than the XIAO's loop ever takes (a loaded
      // test machine, not the board): the bytes that waited meanwhile reached a real board
      // as they arrived, so they are read at the time of waking, before the board's clock
      // moves on, and the board is then ticked once across the gap (cycle bounds and the
      // gait are functions of time; the heat budget counts the gap at the duty held, an
      // LED edge inside it is stamped at waking). Without this, the catch-up ticks saw the
      // host's heartbeats late and latched a heartbeat fault the host never caused.
      drain(board, now);
      board.tick(now);
      last = now;
      continue;
    }
    drain(board, last);  // board time of the last tick
    while (now - last >= 1000u) {  // 1 kHz ticks on the monotonic clock, catching up if late
      last += 1000u;
      board.tick(last);
    }
  }
}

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
    uint8_t buf[256];
    ssize_t n = read(g_fd, buf, sizeof(buf));
    for (ssize_t i = 0; i < n; ++i) board.on_byte(buf[i], last);  // board time of the last tick
    uint32_t now = now_us();
    while (now - last >= 1000u) {  // 1 kHz ticks on the monotonic clock, catching up if late
      last += 1000u;
      board.tick(last);
    }
  }
}

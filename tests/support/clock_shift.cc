// LD_PRELOAD shim for the clock-jump test (tests/daemon/test_faults.cc): moves
// CLOCK_REALTIME by an offset in seconds that the test changes while the
// process runs, as an NTP step or `date -s` would, without touching the
// machine's clock (which other jobs share). The offset is a double at the
// start of the file named by $LPRCAL_CLOCK_SHIFT_FILE, mapped shared, so the
// test's store is seen by the next call. CLOCK_MONOTONIC is left alone: it
// never jumps, which is why the daemon times everything on it.

#include <dlfcn.h>
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/time.h>
#include <time.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>

namespace {

using ClockGettime = int (*)(clockid_t, timespec*);

const volatile double* offset_seconds() {
  static const volatile double* const offset = []() -> const volatile double* {
    const char* path = std::getenv("LPRCAL_CLOCK_SHIFT_FILE");
    if (path == nullptr) {
      return nullptr;
    }
    const int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0) {
      return nullptr;
    }
    void* map = mmap(nullptr, sizeof(double), PROT_READ, MAP_SHARED, fd, 0);
    close(fd);
    return map == MAP_FAILED ? nullptr : static_cast<const volatile double*>(map);
  }
  ();
  return offset;
}

void shift(timespec* ts) {
  const volatile double* offset = offset_seconds();
  if (offset == nullptr || ts == nullptr) {
    return;
  }
  const double whole = std::floor(*offset);
  ts->tv_sec += static_cast<time_t>(whole);
  ts->tv_nsec += static_cast<long>((*offset - whole) * 1e9);
  if (ts->tv_nsec >= 1000000000L) {
    ts->tv_nsec -= 1000000000L;
    ts->tv_sec += 1;
  }
}

}  // namespace

extern "C" int clock_gettime(clockid_t clock, timespec* ts) {
  static const auto real = reinterpret_cast<ClockGettime>(dlsym(RTLD_NEXT, "clock_gettime"));
  const int result = real(clock, ts);
  if (result == 0 && (clock == CLOCK_REALTIME || clock == CLOCK_REALTIME_COARSE)) {
    shift(ts);
  }
  return result;
}

#include "log.h"

#include <cstdio>
#include <ctime>
#include <map>
#include <mutex>

#ifdef LPRCAL_HAVE_LIBSYSTEMD
#include <systemd/sd-daemon.h>
#endif

namespace lprcal {
namespace {

struct LimitState {
  double last_s = -1e300;
  unsigned long suppressed = 0;
};

std::mutex& log_mutex() {
  static std::mutex mutex;
  return mutex;
}

double monotonic_s() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<double>(ts.tv_sec) + static_cast<double>(ts.tv_nsec) * 1e-9;
}

void write_line(LogPriority priority, const std::string& message) {
  // Built piecewise: g++ 12 warns falsely (-Wrestrict) on "<" + to_string(...).
  std::string line(1, '<');
  line += std::to_string(static_cast<int>(priority));
  line += ">lprcald: ";
  for (const char c : message) {
    line += (c == '\n' || c == '\r') ? ' ' : c;
  }
  line += '\n';
  std::fwrite(line.data(), 1, line.size(), stderr);
  std::fflush(stderr);
}

}  // namespace

void log_line(LogPriority priority, const std::string& message) {
  const std::lock_guard<std::mutex> lock(log_mutex());
  write_line(priority, message);
}

void log_limited(LogPriority priority, const std::string& key, const std::string& message,
                 double interval_s) {
  static std::map<std::string, LimitState> states;
  const std::lock_guard<std::mutex> lock(log_mutex());
  LimitState& state = states[key];
  const double now = monotonic_s();
  if (now - state.last_s < interval_s) {
    ++state.suppressed;
    return;
  }
  std::string text = message;
  if (state.suppressed > 0) {
    text += " (" + std::to_string(state.suppressed) + " similar messages suppressed)";
  }
  state.last_s = now;
  state.suppressed = 0;
  write_line(priority, text);
}

#ifdef LPRCAL_HAVE_LIBSYSTEMD
void notify_ready() {
  sd_notify(0, "READY=1");
}
void notify_status(const std::string& status) {
  sd_notify(0, ("STATUS=" + status).c_str());
}
void notify_stopping() {
  sd_notify(0, "STOPPING=1");
}
void notify_watchdog() {
  sd_notify(0, "WATCHDOG=1");
}
unsigned long long watchdog_interval_us() {
  uint64_t usec = 0;
  return sd_watchdog_enabled(0, &usec) > 0 ? usec : 0;
}
#else
void notify_ready() {}
void notify_status(const std::string&) {}
void notify_stopping() {}
void notify_watchdog() {}
unsigned long long watchdog_interval_us() {
  return 0;
}
#endif

}  // namespace lprcal

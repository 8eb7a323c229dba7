#pragma once
// Logging to stderr with the journald priority prefixes ("<3>" error ...),
// so journald files each line under its priority; repetitive messages (a bus
// error every cycle) are rate-limited per key, with the count of suppressed
// lines reported when the key speaks again.

#include <string>

namespace lprcal {

enum class LogPriority { kError = 3, kWarning = 4, kNotice = 5, kInfo = 6, kDebug = 7 };

void log_line(LogPriority priority, const std::string& message);
// At most one line per `key` per `interval_s`; the rest are counted.
void log_limited(LogPriority priority, const std::string& key, const std::string& message,
                 double interval_s = 10.0);

// sd_notify wrappers; no-ops when not started by systemd (or built without libsystemd).
void notify_ready();
void notify_status(const std::string& status);
void notify_stopping();
void notify_watchdog();
// The watchdog period the service manager asked for, in microseconds (0: none).
unsigned long long watchdog_interval_us();

}  // namespace lprcal

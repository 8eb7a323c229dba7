// Drive (metres, one row per range) <-> cycles (millimetres, grouped by the
// unit's counter), the two sides of every transport.

#include "lprcal/drive_cycles.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numeric>
#include <string>
#include <vector>

#include "lprcal/error.h"

namespace lprcal {
namespace {

constexpr std::uint32_t kMaxDistanceMm = kNoDistance - 1;  // 16 777 214 mm
constexpr std::size_t kMaxRangesPerCycle = 64;             // CAN CYCLE_END byte 4
constexpr std::int64_t kMaxCycle = std::numeric_limits<std::uint32_t>::max();

// The shortest text that reads back as `value`, quoted as in the drive
// reader's messages ("got '16800.5'").
std::string show(double value) {
  char buffer[64];
  const auto result = std::to_chars(buffer, buffer + sizeof(buffer), value);
  return "'" + std::string(buffer, result.ptr) + "'";
}

RangeRecord range_record(const Drive& drive, const RangeMeasurement& m) {
  RangeRecord r;
  if (m.transponder < 1 || m.transponder > 65534) {
    throw InputError(
        drive.source, m.source_line, "transponder",
        "the bus carries transponder ids 1 to 65534, got " + std::to_string(m.transponder));
  }
  r.transponder = static_cast<std::uint16_t>(m.transponder);

  // The drive reader already refuses negative and non-finite ranges; a drive
  // built in memory may not have gone through it.
  const double mm = std::round(m.range_m * 1000.0);
  if (!std::isfinite(m.range_m) || mm < 0.0 || mm > static_cast<double>(kMaxDistanceMm)) {
    throw InputError(drive.source, m.source_line, "range_m",
                     "the bus carries ranges 0 to 16777.214 m, got " + show(m.range_m));
  }
  r.distance_mm = static_cast<std::uint32_t>(mm);

  if (std::isnan(m.level_db)) {
    r.level_db = kLevelNotReported;
  } else {
    // -128 is the wire's "not reported", so a measured level stops at -127.
    const double db = std::round(m.level_db);
    if (!std::isfinite(m.level_db) || db < -127.0 || db > 127.0) {
      throw InputError(drive.source, m.source_line, "level_db",
                       "the bus carries levels -127 to 127 dB, got " + show(m.level_db));
    }
    r.level_db = static_cast<std::int8_t>(db);
  }

  if (m.error_code < 0 || m.error_code > 255) {
    throw InputError(drive.source, m.source_line, "error_code",
                     "the bus carries error codes 0 to 255, got " + std::to_string(m.error_code));
  }
  r.error = static_cast<std::uint8_t>(m.error_code);
  return r;
}

}  // namespace

std::vector<CycleRecord> cycles_from_drive(const Drive& drive) {
  // Stable sort by cycle keeps the file order of the ranges within a cycle.
  std::vector<std::size_t> order(drive.ranges.size());
  std::iota(order.begin(), order.end(), std::size_t{0});
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return drive.ranges[a].cycle < drive.ranges[b].cycle;
  });

  std::vector<CycleRecord> cycles;
  for (const std::size_t index : order) {
    const RangeMeasurement& m = drive.ranges[index];
    if (m.cycle < 0 || m.cycle > kMaxCycle) {
      throw InputError(
          drive.source, m.source_line, "cycle",
          "the bus carries cycle counters 0 to 4294967295, got " + std::to_string(m.cycle));
    }
    const auto counter = static_cast<std::uint32_t>(m.cycle);
    if (cycles.empty() || cycles.back().cycle != counter) {
      CycleRecord cycle;
      cycle.cycle = counter;
      const double t = std::isnan(m.time_s) ? 0.0 : m.time_s;
      cycle.rx_realtime_s = t;
      cycle.rx_monotonic_s = t;
      cycles.push_back(std::move(cycle));
    }
    CycleRecord& cycle = cycles.back();
    if (cycle.ranges.size() == kMaxRangesPerCycle) {
      throw InputError(drive.source, m.source_line, "cycle",
                       "cycle " + std::to_string(m.cycle) + " has more than " +
                           std::to_string(kMaxRangesPerCycle) +
                           " ranges, the most the bus carries in one cycle");
    }
    cycle.ranges.push_back(range_record(drive, m));
  }
  return cycles;
}

Drive drive_from_cycles(const std::vector<CycleRecord>& cycles, const std::string& source) {
  Drive drive;
  drive.source = source;
  drive.has_time = !cycles.empty();
  drive.has_error_code = !cycles.empty();

  const double t0 = cycles.empty() ? 0.0 : cycles.front().rx_monotonic_s;
  std::int64_t number = 0;
  for (std::size_t i = 0; i < cycles.size(); ++i) {
    const CycleRecord& cycle = cycles[i];
    if (i == 0) {
      number = cycle.cycle;
    } else {
      // Modular difference: a step across the u32 wrap is a small forward
      // step. Anything that is not forward (a restart, a repeat) continues
      // right after the last number so the solver's cycles stay distinct.
      const std::uint32_t step = cycle.cycle - cycles[i - 1].cycle;
      number += (step != 0 && step < 0x80000000U) ? static_cast<std::int64_t>(step) : 1;
    }
    for (const RangeRecord& r : cycle.ranges) {
      RangeMeasurement m;
      m.transponder = r.transponder;
      m.range_m = r.distance_mm == kNoDistance ? 0.0 : static_cast<double>(r.distance_mm) / 1000.0;
      m.cycle = number;
      m.time_s = cycle.rx_monotonic_s - t0;
      if (r.level_db != kLevelNotReported) {
        m.level_db = r.level_db;
        drive.has_level = true;
      }
      m.error_code = r.error;
      // The line the row gets in format_drive_csv's output (header is line 1).
      m.source_line = static_cast<int>(drive.ranges.size()) + 2;
      drive.ranges.push_back(m);
    }
  }
  return drive;
}

}  // namespace lprcal

// Several drives of one site merged into one for a single solve.

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "lprcal/error.h"
#include "lprcal/io.h"

namespace lprcal {

namespace {

// Longer than any window that works along a drive (the range series looks
// 3 s each side, the motion correction 2 s): two drives never meet in one.
constexpr double kGapBetweenDrivesS = 60.0;

std::string name_of(const Drive& drive, std::size_t index) {
  return drive.source.empty() ? "drive " + std::to_string(index + 1) : drive.source;
}

}  // namespace

Drive merge_drives(const std::vector<Drive>& drives, std::vector<std::int64_t>* cycle_shift) {
  Drive merged;
  if (cycle_shift != nullptr) {
    cycle_shift->clear();
  }
  if (drives.empty()) {
    return merged;
  }
  merged.has_cycle = drives.front().has_cycle;
  std::int64_t next_cycle = std::numeric_limits<std::int64_t>::min();
  double next_time = kNotGiven;
  for (std::size_t d = 0; d < drives.size(); ++d) {
    const Drive& drive = drives[d];
    // One continuous path through several drives would join them across the
    // gap: drives solved together are solved per cycle.
    if (!drive.has_cycle && drives.size() > 1) {
      throw InputError(name_of(drive, d), 0, "cycle",
                       "an asynchronous drive (no cycle column) is solved alone, not together "
                       "with other drives");
    }
    merged.source += (d == 0 ? "" : " + ") + name_of(drive, d);
    merged.has_time = merged.has_time || drive.has_time;
    merged.has_level = merged.has_level || drive.has_level;
    merged.has_error_code = merged.has_error_code || drive.has_error_code;
    if (drive.ranges.empty()) {
      if (cycle_shift != nullptr) {
        cycle_shift->push_back(0);
      }
      continue;
    }
    std::int64_t first = std::numeric_limits<std::int64_t>::max();
    std::int64_t last = std::numeric_limits<std::int64_t>::min();
    double first_time = std::numeric_limits<double>::infinity();
    double last_time = -std::numeric_limits<double>::infinity();
    for (const RangeMeasurement& r : drive.ranges) {
      first = std::min(first, r.cycle);
      last = std::max(last, r.cycle);
      if (std::isfinite(r.time_s)) {
        first_time = std::min(first_time, r.time_s);
        last_time = std::max(last_time, r.time_s);
      }
    }
    // The first drive keeps its numbers and times; each later one follows.
    const std::int64_t shift =
        next_cycle == std::numeric_limits<std::int64_t>::min() ? 0 : next_cycle - first;
    const double time_shift =
        std::isnan(next_time) || !std::isfinite(first_time) ? 0.0 : next_time - first_time;
    for (RangeMeasurement r : drive.ranges) {
      r.cycle += shift;
      if (std::isfinite(r.time_s)) {
        r.time_s += time_shift;
      }
      merged.ranges.push_back(r);
    }
    merged.parts.push_back({name_of(drive, d), first + shift, last + shift});
    next_cycle = last + shift + 1;
    if (std::isfinite(last_time)) {
      next_time = last_time + time_shift + kGapBetweenDrivesS;
    }
    if (cycle_shift != nullptr) {
      cycle_shift->push_back(shift);
    }
  }
  if (drives.size() == 1) {
    merged.source = drives.front().source;
    merged.parts.clear();
  }
  return merged;
}

}  // namespace lprcal

#pragma once
// One reference drive: the ranges as the measuring unit delivered them.

#include <cstdint>
#include <limits>
#include <string>
#include <vector>

namespace lprcal {

inline constexpr double kNotGiven = std::numeric_limits<double>::quiet_NaN();

struct RangeMeasurement {
  int transponder = 0;   // transponder id as the unit reports it
  double range_m = 0.0;  // measured slant range, metres, > 0
  // Measurement cycle: one antenna position per cycle. In an asynchronous
  // drive (no cycle column) every range is its own instant and `cycle` is its
  // rank in time order.
  std::int64_t cycle = 0;
  double time_s = kNotGiven;
  double level_db = kNotGiven;
  int error_code = 0;   // non-zero: the unit itself rejected this range
  int source_line = 0;  // line in the drive file, for messages and reports
};

// One of several drives merged into one (merge_drives): its cycles, as
// renumbered, are first_cycle .. last_cycle.
struct DrivePart {
  std::string source;
  std::int64_t first_cycle = 0;
  std::int64_t last_cycle = 0;
};

struct Drive {
  std::string source;  // file name the drive came from ("" if built in memory)
  std::vector<RangeMeasurement> ranges;
  // Empty for a single drive; else one entry per merged drive, in cycle
  // order, so that each can have its own range offset.
  std::vector<DrivePart> parts;
  bool has_time = false;
  // false: asynchronous, every range has its own time_s (sorted by time) and
  // the solver models the trajectory in continuous time (lprcal/trajectory.h).
  bool has_cycle = true;
  bool has_level = false;
  bool has_error_code = false;
};

}  // namespace lprcal

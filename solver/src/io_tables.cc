// Writers of the CSV outputs of docs/formats.md: the transponder table, the
// reconstructed trajectory, drives and the simulator's truth files.
// (read_truth_csv shares the CSV reader in io_drive.cc.)

#include <charconv>
#include <cmath>
#include <string>
#include <string_view>

#include "lprcal/drive.h"
#include "lprcal/io.h"
#include "lprcal/survey.h"

namespace lprcal {
namespace {

// Fixed decimals via std::to_chars: independent of the C locale, so a
// German locale cannot turn the decimal point into a CSV field separator.
// Not-given values (NaN) are written as empty fields.
void append_fixed(std::string* out, double value, int decimals) {
  if (std::isnan(value)) {
    return;
  }
  char buffer[400];  // enough for any double in fixed notation
  const auto result =
      std::to_chars(buffer, buffer + sizeof buffer, value, std::chars_format::fixed, decimals);
  std::string_view text(buffer, static_cast<std::size_t>(result.ptr - buffer));
  // A tiny negative rounds to "-0.0000"; that sign is noise to a reader.
  if (text.starts_with('-') && text.find_first_not_of("-0.") == std::string_view::npos) {
    text.remove_prefix(1);
  }
  out->append(text);
}

template <typename Integer>
void append_integer(std::string* out, Integer value) {
  char buffer[24];
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, value);
  out->append(buffer, result.ptr);
}

constexpr int kCoordinateDecimals = 4;  // 0.1 mm
constexpr int kTimeDecimals = 3;        // 1 ms
constexpr int kDriveRangeDecimals = 4;
constexpr int kDriveTimeDecimals = 4;
constexpr int kDriveLevelDecimals = 1;
constexpr int kTruthDecimals = 6;  // 1 um: truth must not limit an accuracy check

}  // namespace

std::string format_table_csv(const Survey& survey) {
  std::string out =
      "transponder,x_m,y_m,z_m,sigma_x_m,sigma_y_m,error_radius95_m,ranges_used,ranges_rejected,"
      "rms_residual_m,status,x_alt_m,y_alt_m\n";
  for (const TransponderResult& t : survey.transponders) {
    append_integer(&out, t.id);
    for (double value : {t.x_m, t.y_m, t.z_m, t.sigma_x_m, t.sigma_y_m, t.error_radius95_m}) {
      out += ',';
      append_fixed(&out, value, kCoordinateDecimals);
    }
    out += ',';
    append_integer(&out, t.ranges_used);
    out += ',';
    append_integer(&out, t.ranges_rejected);
    out += ',';
    append_fixed(&out, t.rms_residual_m, kCoordinateDecimals);
    out += ',';
    out += to_string(t.status);
    for (double value : {t.x_alt_m, t.y_alt_m}) {
      out += ',';
      append_fixed(&out, value, kCoordinateDecimals);
    }
    out += '\n';
  }
  return out;
}

std::string format_trajectory_csv(const Survey& survey) {
  std::string out = "cycle,time_s,x_m,y_m\n";
  for (const PositionResult& p : survey.trajectory) {
    if (!p.located) {
      continue;
    }
    append_integer(&out, p.cycle);
    out += ',';
    append_fixed(&out, p.time_s, kTimeDecimals);
    out += ',';
    append_fixed(&out, p.x_m, kCoordinateDecimals);
    out += ',';
    append_fixed(&out, p.y_m, kCoordinateDecimals);
    out += '\n';
  }
  return out;
}

std::string format_drive_csv(const Drive& drive) {
  // An asynchronous drive has no cycles: its ranges are ordered by time_s alone.
  std::string out = drive.has_cycle ? "cycle,transponder,range_m" : "transponder,range_m";
  if (drive.has_time) {
    out += ",time_s";
  }
  if (drive.has_level) {
    out += ",level_db";
  }
  if (drive.has_error_code) {
    out += ",error_code";
  }
  out += '\n';
  out.reserve(out.size() + drive.ranges.size() * 40);
  for (const RangeMeasurement& r : drive.ranges) {
    if (drive.has_cycle) {
      append_integer(&out, r.cycle);
      out += ',';
    }
    append_integer(&out, r.transponder);
    out += ',';
    append_fixed(&out, r.range_m, kDriveRangeDecimals);
    if (drive.has_time) {
      out += ',';
      append_fixed(&out, r.time_s, kDriveTimeDecimals);
    }
    if (drive.has_level) {
      out += ',';
      append_fixed(&out, r.level_db, kDriveLevelDecimals);
    }
    if (drive.has_error_code) {
      out += ',';
      append_integer(&out, r.error_code);
    }
    out += '\n';
  }
  return out;
}

std::string format_truth_csv(const std::vector<TruePosition>& truth) {
  std::string out = "transponder,x_m,y_m\n";
  for (const TruePosition& p : truth) {
    append_integer(&out, p.key);
    out += ',';
    append_fixed(&out, p.x_m, kTruthDecimals);
    out += ',';
    append_fixed(&out, p.y_m, kTruthDecimals);
    out += '\n';
  }
  return out;
}

std::string format_truth_trajectory_csv(const std::vector<TruePosition>& trajectory) {
  std::string out = "cycle,time_s,x_m,y_m\n";
  for (const TruePosition& p : trajectory) {
    append_integer(&out, p.key);
    out += ',';
    append_fixed(&out, p.time_s, kTruthDecimals);
    out += ',';
    append_fixed(&out, p.x_m, kTruthDecimals);
    out += ',';
    append_fixed(&out, p.y_m, kTruthDecimals);
    out += '\n';
  }
  return out;
}

}  // namespace lprcal

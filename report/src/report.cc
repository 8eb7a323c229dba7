// The calibration report as one HTML page: CSS in a <style> element, every
// figure inline SVG, no script, nothing fetched (a Content-Security-Policy
// says so to the browser too). Figures are drawn from thinned points
// (thinning.h); every count and statistic comes from all the ranges.

#include "lprcal/report.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <stdexcept>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "lprcal/error.h"
#include "table_formats.h"
#include "text.h"
#include "thinning.h"

namespace lprcal {

using report_internal::escape;
using report_internal::fixed;

namespace {

// Chi-square quantile of 2 degrees of freedom at 95 %: the 95 % ellipse of a
// 2-D Gaussian is x' C^-1 x = this (semi-axes sqrt(5.99 lambda)).
constexpr double kChiSquare2Dof95 = 5.991464547107979;
constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
constexpr double kPi = 3.14159265358979323846;

// What the report knows of one range: the survey's RangeUse, or kUnsolved
// when there is no per-range result for it (no survey, or one stored before
// surveys had per-range results).
enum class Use { kUsed, kUnitError, kOutlier, kNotLocated, kUnsolved };
constexpr int kUses = 5;

Use use_of(RangeUse use) {
  switch (use) {
    case RangeUse::kUsed:
      return Use::kUsed;
    case RangeUse::kUnitError:
      return Use::kUnitError;
    case RangeUse::kOutlier:
    case RangeUse::kMultipath:  // rejected before the solve instead of after it
      return Use::kOutlier;
    case RangeUse::kNotLocated:
      return Use::kNotLocated;
  }
  return Use::kUnsolved;
}

int index_of(Use use) {
  return static_cast<int>(use);
}

const char* status_colour(TransponderStatus status) {
  switch (status) {
    case TransponderStatus::kKnown:
      return "#1f5fae";
    case TransponderStatus::kOk:
      return "#23883a";
    case TransponderStatus::kPoor:
      return "#e07800";
    case TransponderStatus::kUnobservable:
      return "#c62828";
    case TransponderStatus::kAmbiguous:
      return "#8e24aa";
    case TransponderStatus::kConflicting:
      return "#6d4c41";
  }
  return "#000000";
}

// A perceptually ordered ramp (viridis' anchor colours), dark early, light late.
std::string time_colour(double fraction) {
  static constexpr double kRamp[][3] = {
      {68, 1, 84},    {72, 40, 120},  {62, 74, 137},  {49, 104, 142}, {38, 130, 142},
      {31, 158, 137}, {53, 183, 121}, {110, 206, 88}, {181, 222, 43}, {253, 231, 37}};
  constexpr int kLast = static_cast<int>(sizeof kRamp / sizeof kRamp[0]) - 1;
  const double f = std::clamp(std::isfinite(fraction) ? fraction : 0.0, 0.0, 1.0) * kLast;
  const int i = std::min(static_cast<int>(f), kLast - 1);
  const double t = f - i;
  char buffer[8];
  int rgb[3];
  for (int c = 0; c < 3; ++c) {
    rgb[c] = static_cast<int>(std::lround(kRamp[i][c] + t * (kRamp[i + 1][c] - kRamp[i][c])));
  }
  std::snprintf(buffer, sizeof buffer, "#%02x%02x%02x", rgb[0], rgb[1], rgb[2]);
  return buffer;
}

// The largest of 1, 2, 5 times a power of ten that is <= value (value > 0).
double nice_at_most(double value) {
  const double power = std::pow(10.0, std::floor(std::log10(value)));
  for (const double m : {5.0, 2.0, 1.0}) {
    if (m * power <= value * (1.0 + 1e-9)) {
      return m * power;
    }
  }
  return power;
}

struct Ticks {
  std::vector<double> values;
  double step = 1.0;
};

// About `target` round tick values within [lo, hi].
Ticks nice_ticks(double lo, double hi, int target) {
  Ticks ticks;
  const double span = hi - lo;
  if (!(span > 0.0) || !std::isfinite(span)) {
    ticks.values.push_back(lo);
    return ticks;
  }
  ticks.step = nice_at_most(span / std::max(target, 1));
  if (span / ticks.step > 1.5 * target) {
    ticks.step = nice_at_most(ticks.step * 2.5);
  }
  for (double v = std::ceil(lo / ticks.step - 1e-9) * ticks.step; v <= hi + 1e-9 * span;
       v += ticks.step) {
    ticks.values.push_back(std::abs(v) < 1e-9 * ticks.step ? 0.0 : v);
  }
  return ticks;
}

// Decimals a tick label needs to tell ticks `step` apart.
int decimals_for(double step) {
  if (!(step > 0.0) || step >= 1.0) {
    return 0;
  }
  return std::min(6, static_cast<int>(std::ceil(-std::log10(step) - 1e-9)));
}

// Linear map from data to pixels.
struct Scale {
  double d0 = 0.0, d1 = 1.0, p0 = 0.0, p1 = 1.0;
  double operator()(double v) const {
    return d1 == d0 ? 0.5 * (p0 + p1) : p0 + (v - d0) * (p1 - p0) / (d1 - d0);
  }
};

// SVG coordinates: 0.1 px is finer than any screen or printer shows.
std::string px(double v) {
  return fixed(v, 1, "0");
}

struct Frame {
  double left = 0.0, top = 0.0, width = 0.0, height = 0.0;
  Scale x, y;
  double right() const { return left + width; }
  double bottom() const { return top + height; }
};

// Dots as one path of zero-length segments with round caps: a dozen bytes a
// point instead of a <circle> element's forty, and one element to render.
class Dots {
 public:
  void add(double x, double y) {
    d_ += 'M';
    d_ += px(x);
    d_ += ' ';
    d_ += px(y);
    d_ += "h0";
    ++count_;
  }
  std::size_t count() const { return count_; }
  std::string path(const char* colour, double size, const char* cap = "round") const {
    if (count_ == 0) {
      return "";
    }
    return "<path d=\"" + d_ + "\" stroke=\"" + colour + "\" stroke-width=\"" + fixed(size, 1) +
           "\" stroke-linecap=\"" + cap + "\" fill=\"none\"/>";
  }

 private:
  std::string d_;
  std::size_t count_ = 0;
};

void axes(std::string& svg, const Frame& f, const Ticks& xt, const Ticks& yt,
          const std::string& x_title, const std::string& y_title, bool grid) {
  svg += "<g class=\"axes\">";
  svg += "<rect x=\"" + px(f.left) + "\" y=\"" + px(f.top) + "\" width=\"" + px(f.width) +
         "\" height=\"" + px(f.height) + "\" fill=\"none\" stroke=\"#777\" stroke-width=\"1\"/>";
  const int xd = decimals_for(xt.step);
  const int yd = decimals_for(yt.step);
  for (const double v : xt.values) {
    const double x = f.x(v);
    if (grid) {
      svg += "<line x1=\"" + px(x) + "\" y1=\"" + px(f.top) + "\" x2=\"" + px(x) + "\" y2=\"" +
             px(f.bottom()) + "\" class=\"grid\"/>";
    }
    svg += "<line x1=\"" + px(x) + "\" y1=\"" + px(f.bottom()) + "\" x2=\"" + px(x) + "\" y2=\"" +
           px(f.bottom() + 4) + "\" stroke=\"#777\"/>";
    svg += "<text x=\"" + px(x) + "\" y=\"" + px(f.bottom() + 15) + "\" text-anchor=\"middle\">" +
           fixed(v, xd) + "</text>";
  }
  for (const double v : yt.values) {
    const double y = f.y(v);
    if (grid) {
      svg += "<line x1=\"" + px(f.left) + "\" y1=\"" + px(y) + "\" x2=\"" + px(f.right()) +
             "\" y2=\"" + px(y) + "\" class=\"grid\"/>";
    }
    svg += "<line x1=\"" + px(f.left - 4) + "\" y1=\"" + px(y) + "\" x2=\"" + px(f.left) +
           "\" y2=\"" + px(y) + "\" stroke=\"#777\"/>";
    svg += "<text x=\"" + px(f.left - 6) + "\" y=\"" + px(y + 4) + "\" text-anchor=\"end\">" +
           fixed(v, yd) + "</text>";
  }
  svg += "<text x=\"" + px(f.right()) + "\" y=\"" + px(f.bottom() + 28) +
         "\" text-anchor=\"end\" class=\"axis-title\">" + escape(x_title) + "</text>";
  svg += "<text transform=\"translate(" + px(f.left - 44) + " " + px(f.top + f.height / 2) +
         ") rotate(-90)\" text-anchor=\"middle\" class=\"axis-title\">" + escape(y_title) +
         "</text>";
  svg += "</g>";
}

std::string clip_rect(const std::string& id, const Frame& f) {
  return "<clipPath id=\"" + id + "\"><rect x=\"" + px(f.left) + "\" y=\"" + px(f.top) +
         "\" width=\"" + px(f.width) + "\" height=\"" + px(f.height) + "\"/></clipPath>";
}

std::string count_text(std::size_t n) {
  // Thin spaces group the digits: 1 000 000 reads at a glance, and no locale
  // decides between 1,000,000 and 1.000.000.
  std::string digits = std::to_string(n);
  std::string out;
  for (std::size_t i = 0; i < digits.size(); ++i) {
    if (i > 0 && (digits.size() - i) % 3 == 0) {
      out += "\u2009";
    }
    out += digits[i];
  }
  return out;
}

std::string count_text(int n) {
  if (n >= 0) {
    return count_text(static_cast<std::size_t>(n));
  }
  // Appended, not "-" + string: gcc 12 takes the latter for an overlapping memcpy (-Wrestrict).
  std::string out = "-";
  out += count_text(static_cast<std::size_t>(-static_cast<long long>(n)));
  return out;
}

struct Transponder {
  int id = 0;
  const TransponderResult* result = nullptr;  // null without a survey row
  const TransponderSpec* spec = nullptr;      // null if the site file does not list it
  std::vector<std::size_t> ranges;            // indices into Drive::ranges, drive order
  int uses[kUses] = {0, 0, 0, 0, 0};
  bool moved = false;

  bool has_position() const {
    return result != nullptr && std::isfinite(result->x_m) && std::isfinite(result->y_m);
  }
  TransponderStatus status() const {
    return result != nullptr ? result->status : TransponderStatus::kUnobservable;
  }
  bool x_given() const { return spec != nullptr && spec->x_m.has_value(); }
  bool y_given() const { return spec != nullptr && spec->y_m.has_value(); }
};

// Everything the figures share, computed once from the inputs.
struct Prepared {
  const ReportInput& in;
  const ReportOptions& options;
  const Drive& drive;
  const Site& site;
  const Survey* survey;

  // Cycles, sorted; x of each on the time axes (time_s where every cycle has
  // a time, else the cycle number).
  std::vector<std::int64_t> cycles;
  std::vector<double> cycle_x;
  bool time_axis = false;
  std::vector<int> cycle_of_range;  // index into cycles, per drive range
  // Per cycle: the located trajectory position, or null.
  std::vector<const PositionResult*> position;
  // Per drive range: what the survey did with it.
  std::vector<Use> use;
  std::vector<double> residual;
  std::size_t unmatched_results = 0;  // survey ranges the drive does not have
  std::size_t use_count[kUses] = {0, 0, 0, 0, 0};

  std::vector<Transponder> transponders;  // by id: the survey's and the drive's
  std::vector<MovedTransponder> moved;
  std::size_t compared = 0;  // transponders with a position in the survey and the previous table
  double move_tolerance_m = 0.0;

  Prepared(const ReportInput& input, const ReportOptions& report_options)
      : in(input),
        options(report_options),
        drive(*input.drive),
        site(*input.site),
        survey(input.survey) {}

  double x_of_range(std::size_t i) const {
    return cycle_x[static_cast<std::size_t>(cycle_of_range[i])];
  }
  std::string x_title() const { return time_axis ? "time (s)" : "cycle"; }
};

void index_cycles(Prepared& p) {
  const std::vector<RangeMeasurement>& ranges = p.drive.ranges;
  p.cycle_of_range.assign(ranges.size(), 0);
  bool sorted = true;
  for (std::size_t i = 1; i < ranges.size() && sorted; ++i) {
    sorted = ranges[i - 1].cycle <= ranges[i].cycle;
  }
  if (sorted) {
    // The usual drive: cycles in order, so one pass numbers them.
    for (std::size_t i = 0; i < ranges.size(); ++i) {
      if (p.cycles.empty() || p.cycles.back() != ranges[i].cycle) {
        p.cycles.push_back(ranges[i].cycle);
      }
      p.cycle_of_range[i] = static_cast<int>(p.cycles.size()) - 1;
    }
  } else {
    p.cycles.reserve(ranges.size());
    for (const RangeMeasurement& r : ranges) {
      p.cycles.push_back(r.cycle);
    }
    std::sort(p.cycles.begin(), p.cycles.end());
    p.cycles.erase(std::unique(p.cycles.begin(), p.cycles.end()), p.cycles.end());
    for (std::size_t i = 0; i < ranges.size(); ++i) {
      p.cycle_of_range[i] = static_cast<int>(
          std::lower_bound(p.cycles.begin(), p.cycles.end(), ranges[i].cycle) - p.cycles.begin());
    }
  }
  // A cycle's time is its first given time, as the solver takes it.
  std::vector<double> time(p.cycles.size(), kNan);
  for (std::size_t i = 0; i < ranges.size(); ++i) {
    double& t = time[static_cast<std::size_t>(p.cycle_of_range[i])];
    if (std::isnan(t)) {
      t = ranges[i].time_s;
    }
  }
  p.time_axis = p.drive.has_time &&
                std::all_of(time.begin(), time.end(), [](double t) { return std::isfinite(t); });
  p.cycle_x.resize(p.cycles.size());
  for (std::size_t k = 0; k < p.cycles.size(); ++k) {
    p.cycle_x[k] = p.time_axis ? time[k] : static_cast<double>(p.cycles[k]);
  }
  p.position.assign(p.cycles.size(), nullptr);
  if (p.survey != nullptr) {
    for (const PositionResult& position : p.survey->trajectory) {
      if (!position.located || !std::isfinite(position.x_m) || !std::isfinite(position.y_m)) {
        continue;
      }
      const auto it = std::lower_bound(p.cycles.begin(), p.cycles.end(), position.cycle);
      if (it != p.cycles.end() && *it == position.cycle) {
        p.position[static_cast<std::size_t>(it - p.cycles.begin())] = &position;
      }
    }
  }
}

struct CycleTransponderHash {
  std::size_t operator()(const std::pair<std::int64_t, int>& key) const {
    return std::hash<std::uint64_t>()(
        (static_cast<std::uint64_t>(key.first) * 0x9E3779B97F4A7C15ULL) ^
        static_cast<std::uint32_t>(key.second));
  }
};

void match_range_results(Prepared& p) {
  const std::vector<RangeMeasurement>& ranges = p.drive.ranges;
  p.use.assign(ranges.size(), Use::kUnsolved);
  p.residual.assign(ranges.size(), kNan);
  for (std::size_t i = 0; i < ranges.size(); ++i) {
    if (ranges[i].error_code != 0) {
      p.use[i] = Use::kUnitError;  // the drive says so, with or without a survey
    }
  }
  if (p.survey == nullptr) {
    return;
  }
  // The survey names each range by its index in the drive and by cycle and
  // transponder; the index is taken where both agree, the pair otherwise (a
  // drive exported in another order still matches).
  std::unordered_map<std::pair<std::int64_t, int>, std::size_t, CycleTransponderHash> by_key;
  const auto find = [&](const RangeResult& r) -> std::size_t {
    const auto index = static_cast<std::size_t>(r.drive_index);
    if (r.drive_index >= 0 && index < ranges.size() && ranges[index].cycle == r.cycle &&
        ranges[index].transponder == r.transponder) {
      return index;
    }
    if (by_key.empty()) {
      by_key.reserve(ranges.size());
      for (std::size_t i = 0; i < ranges.size(); ++i) {
        by_key.emplace(std::make_pair(ranges[i].cycle, ranges[i].transponder), i);
      }
    }
    const auto it = by_key.find({r.cycle, r.transponder});
    return it == by_key.end() ? ranges.size() : it->second;
  };
  for (const RangeResult& r : p.survey->ranges) {
    const std::size_t i = find(r);
    if (i == ranges.size()) {
      ++p.unmatched_results;
      continue;
    }
    p.use[i] = use_of(r.use);
    p.residual[i] = r.residual_m;
  }
}

void collect_transponders(Prepared& p) {
  std::map<int, Transponder> by_id;
  if (p.survey != nullptr) {
    for (const TransponderResult& t : p.survey->transponders) {
      by_id[t.id].result = &t;
    }
  }
  for (std::size_t i = 0; i < p.drive.ranges.size(); ++i) {
    by_id[p.drive.ranges[i].transponder].ranges.push_back(i);
  }
  for (auto& [id, t] : by_id) {
    t.id = id;
    t.spec = p.site.find(id);
    for (const std::size_t i : t.ranges) {
      ++t.uses[index_of(p.use[i])];
    }
    for (int u = 0; u < kUses; ++u) {
      p.use_count[u] += static_cast<std::size_t>(t.uses[u]);
    }
    p.transponders.push_back(std::move(t));
  }
}

void compare_with_previous(Prepared& p) {
  p.move_tolerance_m = p.in.move_tolerance_m > 0.0 ? p.in.move_tolerance_m : p.site.tolerance_m;
  if (p.in.previous == nullptr || p.survey == nullptr) {
    return;
  }
  Survey previous;
  previous.transponders = *p.in.previous;
  TransponderTable table;
  try {
    // The unit's table in mm is what moved_transponders compares with, so the
    // previous table goes the same way a table to the unit goes.
    table = table_from_survey(previous, /*include_poor=*/true);
  } catch (const std::invalid_argument& e) {
    throw InputError(p.in.previous_source.empty() ? "previous table" : p.in.previous_source, 0,
                     "transponder", e.what());
  }
  p.moved = moved_transponders(*p.survey, table, p.move_tolerance_m);
  for (Transponder& t : p.transponders) {
    if (!t.has_position()) {
      continue;
    }
    const bool in_table = std::any_of(table.begin(), table.end(),
                                      [&](const TableEntry& e) { return e.transponder == t.id; });
    p.compared += in_table ? 1 : 0;
    t.moved = std::any_of(p.moved.begin(), p.moved.end(),
                          [&](const MovedTransponder& m) { return m.id == t.id; });
  }
}

// ---------------------------------------------------------------- verdict

struct Verdict {
  bool pass = false;
  std::string text;
};

Verdict verdict_of(const Prepared& p) {
  Verdict v;
  if (p.survey == nullptr) {
    v.text = "no survey: " +
             (p.in.no_survey_reason.empty() ? std::string("not computed") : p.in.no_survey_reason);
    return v;
  }
  const Summary& s = p.survey->summary;
  if (!s.usable()) {
    v.text = std::string("the solver refused the survey (") + to_string(s.termination) +
             "): " + s.message;
    return v;
  }
  std::vector<int> poor;
  std::vector<int> unobservable;
  std::vector<int> ambiguous;
  std::vector<int> conflicting;
  for (const TransponderResult& t : p.survey->transponders) {
    if (t.status == TransponderStatus::kPoor) {
      poor.push_back(t.id);
    } else if (t.status == TransponderStatus::kUnobservable) {
      unobservable.push_back(t.id);
    } else if (t.status == TransponderStatus::kAmbiguous) {
      ambiguous.push_back(t.id);
    } else if (t.status == TransponderStatus::kConflicting) {
      conflicting.push_back(t.id);
    }
  }
  const auto list = [](const std::vector<int>& ids) {
    std::string out;
    for (std::size_t i = 0; i < ids.size() && i < 12; ++i) {
      out += (i == 0 ? "" : ", ") + std::to_string(ids[i]);
    }
    return ids.size() > 12 ? out + ", \u2026" : out;
  };
  const std::string tolerance = fixed(p.site.tolerance_m, 3) + " m";
  if (p.survey->transponders.empty()) {
    v.text = "the survey has no transponders";
    return v;
  }
  if (poor.empty() && unobservable.empty() && ambiguous.empty() && conflicting.empty()) {
    v.pass = true;
    v.text = "all " + std::to_string(p.survey->transponders.size()) +
             " transponders are within the tolerance of " + tolerance + " (" +
             std::to_string(s.transponders_ok) + " surveyed, " +
             std::to_string(s.transponders_known) + " known)";
    return v;
  }
  v.text =
      std::to_string(poor.size() + unobservable.size() + ambiguous.size() + conflicting.size()) +
      " of " + std::to_string(p.survey->transponders.size()) +
      " transponders fail the tolerance of " + tolerance;
  if (!poor.empty()) {
    v.text += "; poor (95 % radius above it): " + list(poor);
  }
  if (!unobservable.empty()) {
    v.text += "; unobservable (not located by this drive): " + list(unobservable);
  }
  if (!ambiguous.empty()) {
    v.text += "; ambiguous (the drive cannot tell the side of its track): " + list(ambiguous);
  }
  if (!conflicting.empty()) {
    v.text += "; conflicting (ranges from two places: moved during the drive, or ids swapped): " +
              list(conflicting);
  }
  return v;
}

// ---------------------------------------------------------------- site map

struct Ellipse {
  double a_m = 0.0, b_m = 0.0;  // 95 % semi-axes
  double angle_rad = 0.0;       // of the major axis, from +x counter-clockwise
};

bool ellipse_of(const TransponderResult& t, Ellipse* e) {
  if (t.status != TransponderStatus::kOk && t.status != TransponderStatus::kPoor) {
    return false;
  }
  const double a = t.sigma_x_m * t.sigma_x_m;
  const double c = t.sigma_y_m * t.sigma_y_m;
  const double b = std::isfinite(t.cov_xy_m2) ? t.cov_xy_m2 : 0.0;
  if (!std::isfinite(a) || !std::isfinite(c)) {
    return false;
  }
  const double mean = 0.5 * (a + c);
  const double root = std::sqrt(0.25 * (a - c) * (a - c) + b * b);
  e->a_m = std::sqrt(kChiSquare2Dof95 * std::max(mean + root, 0.0));
  e->b_m = std::sqrt(kChiSquare2Dof95 * std::max(mean - root, 0.0));
  e->angle_rad = 0.5 * std::atan2(2.0 * b, a - c);
  return true;
}

void site_map(std::string& out, const Prepared& p) {
  // Everything that has a position: the located drive and the transponders.
  double x_lo = std::numeric_limits<double>::infinity();
  double x_hi = -x_lo;
  double y_lo = x_lo;
  double y_hi = -x_lo;
  const auto extend = [&](double x, double y) {
    x_lo = std::min(x_lo, x);
    x_hi = std::max(x_hi, x);
    y_lo = std::min(y_lo, y);
    y_hi = std::max(y_hi, y);
  };
  std::vector<std::size_t> located;  // cycle indices with a position
  for (std::size_t k = 0; k < p.position.size(); ++k) {
    if (p.position[k] != nullptr) {
      located.push_back(k);
      extend(p.position[k]->x_m, p.position[k]->y_m);
    }
  }
  std::vector<const Transponder*> placed;
  std::vector<int> not_drawn;
  for (const Transponder& t : p.transponders) {
    if (t.has_position()) {
      placed.push_back(&t);
      extend(t.result->x_m, t.result->y_m);
    } else {
      not_drawn.push_back(t.id);
    }
  }

  constexpr double kWidth = 1200.0;
  Frame f;
  f.left = 64.0;
  f.top = 14.0;
  f.width = kWidth - f.left - 16.0;
  if (!(x_hi >= x_lo)) {
    f.height = 120.0;
    out +=
        "<svg id=\"site-map\" class=\"figure\" viewBox=\"0 0 1200 160\" role=\"img\" "
        "aria-label=\"site map\"><text x=\"600\" y=\"80\" text-anchor=\"middle\">Nothing was "
        "located: no drive path or transponder position to draw.</text></svg>";
    out += "<p class=\"caption\">No positions. Transponders without a position: " +
           std::to_string(not_drawn.size()) + ".</p>";
    return;
  }
  // Equal scales on both axes, the frame at least 10 m across, a margin
  // around the data; the height follows the site's shape within limits.
  const double margin = 0.06 * std::max({x_hi - x_lo, y_hi - y_lo, 10.0});
  x_lo -= margin;
  x_hi += margin;
  y_lo -= margin;
  y_hi += margin;
  const double dx = std::max(x_hi - x_lo, 10.0);
  const double dy = std::max(y_hi - y_lo, 10.0);
  double scale = f.width / dx;  // px per m
  f.height = dy * scale;
  constexpr double kMinHeight = 280.0;
  constexpr double kMaxHeight = 760.0;
  if (f.height > kMaxHeight) {
    f.height = kMaxHeight;
    scale = f.height / dy;
  }
  f.height = std::max(f.height, kMinHeight);
  const double cx = 0.5 * (x_lo + x_hi);
  const double cy = 0.5 * (y_lo + y_hi);
  const double half_w = 0.5 * f.width / scale;
  const double half_h = 0.5 * f.height / scale;
  f.x = Scale{cx - half_w, cx + half_w, f.left, f.right()};
  f.y = Scale{cy - half_h, cy + half_h, f.bottom(), f.top};  // north up
  const double total_height = f.bottom() + 40.0;

  std::string svg;
  svg += "<svg id=\"site-map\" class=\"figure\" viewBox=\"0 0 1200 " + px(total_height) +
         "\" role=\"img\" aria-label=\"site map\">";
  svg += "<defs>" + clip_rect("map-clip", f) + "</defs>";
  // One grid step on both axes, so the grid is square like the map.
  const Ticks xt = nice_ticks(f.x.d0, f.x.d1, 10);
  Ticks yt;
  yt.step = xt.step;
  for (double v = std::ceil(f.y.d0 / yt.step) * yt.step; v <= f.y.d1; v += yt.step) {
    yt.values.push_back(std::abs(v) < 1e-9 * yt.step ? 0.0 : v);
  }
  axes(svg, f, xt, yt, "x (m)", "y (m)", true);
  svg += "<g clip-path=\"url(#map-clip)\">";

  // The drive path, cut where cycles were not located for more than a few
  // cycles, coloured by time in 32 steps. Within max_path_points it is a
  // polyline simplified by Douglas-Peucker to well under a pixel; a drive
  // that needs more (hours of laps over the same roads) is drawn as the
  // cells it covered, each coloured by when the drive first got there:
  // a polyline sampled that sparsely would cut corners across the site.
  std::size_t drawn_path_points = 0;
  bool path_as_cells = false;
  double cell_px = 0.0;
  double tolerance_px = 0.0;
  constexpr int kLevels = 32;
  if (!located.empty()) {
    std::vector<double> lx(located.size());
    std::vector<double> ly(located.size());
    std::vector<int> piece(located.size(), 0);
    for (std::size_t j = 0; j < located.size(); ++j) {
      lx[j] = f.x(p.position[located[j]]->x_m);
      ly[j] = f.y(p.position[located[j]]->y_m);
      if (j > 0) {
        piece[j] = piece[j - 1] + (located[j] - located[j - 1] > 3 ? 1 : 0);
      }
    }
    const double t0 = p.cycle_x[located.front()];
    const double t1 = p.cycle_x[located.back()];
    const auto level_of = [&](std::size_t k) {
      const double fraction = t1 > t0 ? (p.cycle_x[k] - t0) / (t1 - t0) : 0.0;
      return std::clamp(static_cast<int>(fraction * kLevels), 0, kLevels - 1);
    };
    std::vector<std::size_t> kept;
    for (const double tolerance : {0.3, 0.6, 1.2}) {
      tolerance_px = tolerance;
      kept = report_internal::douglas_peucker(lx, ly, piece, tolerance);
      if (kept.size() <= p.options.max_path_points) {
        break;
      }
    }
    if (kept.size() <= p.options.max_path_points) {
      std::string d;
      int level = -1;
      const auto flush = [&]() {
        if (!d.empty()) {
          svg += "<path d=\"" + d + "\" stroke=\"" + time_colour((level + 0.5) / kLevels) +
                 "\" class=\"drive\"/>";
          d.clear();
        }
      };
      for (std::size_t n = 0; n < kept.size(); ++n) {
        const std::size_t j = kept[n];
        const bool continues = n > 0 && piece[kept[n - 1]] == piece[j];
        if (!continues) {
          flush();
          level = level_of(located[j]);
          d = "M" + px(lx[j]) + " " + px(ly[j]);
          continue;
        }
        const std::size_t from = kept[n - 1];
        const int segment_level = level_of(located[from]);
        if (segment_level != level) {
          flush();
          level = segment_level;
          d = "M" + px(lx[from]) + " " + px(ly[from]);
        }
        d += " " + px(lx[j]) + " " + px(ly[j]);
      }
      flush();
    } else {
      path_as_cells = true;
      for (cell_px = 2.0;; cell_px *= 1.25) {
        kept = report_internal::first_per_cell(lx, ly, cell_px);
        if (kept.size() <= p.options.max_path_points) {
          break;
        }
      }
      Dots by_level[kLevels];
      for (const std::size_t j : kept) {
        by_level[level_of(located[j])].add(std::floor(lx[j] / cell_px) * cell_px + cell_px / 2,
                                           std::floor(ly[j] / cell_px) * cell_px + cell_px / 2);
      }
      for (int level = 0; level < kLevels; ++level) {
        svg += by_level[level].path(time_colour((level + 0.5) / kLevels).c_str(), cell_px + 0.6,
                                    "square");
      }
    }
    drawn_path_points = kept.size();
  }

  // Ellipses, magnified so that the largest is easy to see: ×1, 2, 5, 10, ...
  double largest_px = 0.0;
  for (const Transponder* t : placed) {
    Ellipse e;
    if (ellipse_of(*t->result, &e)) {
      largest_px = std::max(largest_px, e.a_m * scale);
    }
  }
  double magnification = 1.0;
  constexpr double kLargestEllipsePx = 28.0;
  if (largest_px > 0.0 && largest_px < kLargestEllipsePx) {
    magnification = std::max(1.0, nice_at_most(kLargestEllipsePx / largest_px));
  }
  for (const Transponder* t : placed) {
    Ellipse e;
    if (!ellipse_of(*t->result, &e)) {
      continue;
    }
    const double x = f.x(t->result->x_m);
    const double y = f.y(t->result->y_m);
    // The y axis points down on screen, so a counter-clockwise angle in the
    // survey frame is a negative SVG rotation.
    svg += "<ellipse cx=\"" + px(x) + "\" cy=\"" + px(y) + "\" rx=\"" +
           fixed(std::max(e.a_m * scale * magnification, 0.3), 2) + "\" ry=\"" +
           fixed(std::max(e.b_m * scale * magnification, 0.3), 2) + "\" transform=\"rotate(" +
           fixed(-e.angle_rad * 180.0 / kPi, 2) + " " + px(x) + " " + px(y) +
           ")\" class=\"ellipse\" stroke=\"" + status_colour(t->status()) + "\"/>";
  }
  // Markers: squares for transponders whose position the site file gives,
  // circles for surveyed ones (a thick square outline when one coordinate was given).
  for (const Transponder* t : placed) {
    const double x = f.x(t->result->x_m);
    const double y = f.y(t->result->y_m);
    const char* colour = status_colour(t->status());
    if (t->status() == TransponderStatus::kKnown) {
      svg += "<rect x=\"" + px(x - 5.5) + "\" y=\"" + px(y - 5.5) +
             "\" width=\"11\" height=\"11\" fill=\"" + colour + "\" class=\"marker\"/>";
    } else {
      if (t->x_given() || t->y_given()) {
        svg += "<rect x=\"" + px(x - 7) + "\" y=\"" + px(y - 7) +
               "\" width=\"14\" height=\"14\" fill=\"none\" stroke=\"#1f5fae\" "
               "stroke-width=\"1.5\"/>";
      }
      svg += "<circle cx=\"" + px(x) + "\" cy=\"" + px(y) + "\" r=\"5\" fill=\"" + colour +
             "\" class=\"marker\"/>";
    }
    // An ambiguous transponder's mirror image is as likely, and a conflicting
    // one's second place as real: drawn hollow, joined to it.
    if ((t->status() == TransponderStatus::kAmbiguous ||
         t->status() == TransponderStatus::kConflicting) &&
        std::isfinite(t->result->x_alt_m) && std::isfinite(t->result->y_alt_m)) {
      const double ax = f.x(t->result->x_alt_m);
      const double ay = f.y(t->result->y_alt_m);
      svg += "<line x1=\"" + px(x) + "\" y1=\"" + px(y) + "\" x2=\"" + px(ax) + "\" y2=\"" +
             px(ay) + "\" stroke=\"" + colour + "\" stroke-dasharray=\"4 3\"/>";
      svg += "<circle cx=\"" + px(ax) + "\" cy=\"" + px(ay) + "\" r=\"5\" fill=\"none\" stroke=\"" +
             colour + "\" stroke-width=\"1.5\"/>";
    }
    svg += "<text x=\"" + px(x + 8) + "\" y=\"" + px(y - 7) + "\" class=\"label\">" +
           std::to_string(t->id) + "</text>";
  }
  svg += "</g>";

  // Scale bar, bottom left inside the frame.
  const double bar_m = nice_at_most(0.18 * f.width / scale);
  const double bar_px = bar_m * scale;
  const double bx = f.left + 14.0;
  const double by = f.bottom() - 16.0;
  svg += "<g class=\"scale-bar\"><rect x=\"" + px(bx - 6) + "\" y=\"" + px(by - 20) +
         "\" width=\"" + px(bar_px + 12) + "\" height=\"30\" fill=\"#fff\" fill-opacity=\"0.85\"/>";
  svg += "<path d=\"M" + px(bx) + " " + px(by - 5) + "v5h" + px(bar_px) + "v-5\" fill=\"none\" " +
         "stroke=\"#000\" stroke-width=\"2\"/>";
  svg += "<text x=\"" + px(bx + bar_px / 2) + "\" y=\"" + px(by - 8) +
         "\" text-anchor=\"middle\">" + fixed(bar_m, decimals_for(bar_m)) + " m</text></g>";

  svg += "</svg>";
  out += svg;

  // The key as HTML below the map: it wraps on paper, which text placed
  // inside the SVG cannot.
  std::string ramp;
  for (int i = 0; i <= 10; ++i) {
    ramp += (i == 0 ? "" : ",") + time_colour(i / 10.0);
  }
  const std::string t_first =
      located.empty() ? "" : fixed(p.cycle_x[located.front()], p.time_axis ? 1 : 0);
  const std::string t_last =
      located.empty() ? "" : fixed(p.cycle_x[located.back()], p.time_axis ? 1 : 0);
  out += "<p class=\"key\"><span>drive, " + std::string(p.time_axis ? "time " : "cycle ") +
         t_first + " <i class=\"ramp\" style=\"background:linear-gradient(to right," + ramp +
         ")\"></i> " + t_last + (p.time_axis ? " s" : "") + "</span>";
  out += "<span><i class=\"square\" style=\"background:" +
         std::string(status_colour(TransponderStatus::kKnown)) + "\"></i>known</span>";
  out += "<span><i style=\"background:" + std::string(status_colour(TransponderStatus::kOk)) +
         "\"></i>ok</span>";
  out += "<span><i style=\"background:" + std::string(status_colour(TransponderStatus::kPoor)) +
         "\"></i>poor</span>";
  out +=
      "<span><i style=\"background:" + std::string(status_colour(TransponderStatus::kAmbiguous)) +
      "\"></i>ambiguous (either side of its track)</span>";
  out +=
      "<span><i style=\"background:" + std::string(status_colour(TransponderStatus::kConflicting)) +
      "\"></i>conflicting (ranges from two places)</span>";
  out += "<span><i class=\"given\"></i>x or y given</span>";
  out +=
      "<span id=\"ellipse-scale\"><i class=\"ellipse-key\"></i>95 % error ellipse, "
      "magnified \u00d7" +
      fixed(magnification, 0) + "</span></p>";

  std::string caption =
      path_as_cells
          ? "Drive path as the " + fixed(cell_px / scale, 2) + " m cells it covered (" +
                count_text(drawn_path_points) + " cells from " + count_text(located.size()) +
                " located positions), each coloured by the " +
                std::string(p.time_axis ? "time" : "cycle") + " the drive first reached it."
          : "Drive path coloured by " + std::string(p.time_axis ? "time" : "cycle") + " (" +
                count_text(located.size()) + " located positions, drawn through " +
                count_text(drawn_path_points) + " of them; none of the others lies more than " +
                fixed(tolerance_px, 1) + " px off the line).";
  caption +=
      " Transponders coloured by status, labelled with their ids; squares are given by "
      "the site file. Error ellipses (95 %) are drawn magnified \u00d7" +
      fixed(magnification, 0) + " against the map scale.";
  if (!not_drawn.empty()) {
    caption += " Not on the map, having no position: ";
    for (std::size_t i = 0; i < not_drawn.size(); ++i) {
      caption += (i == 0 ? "" : ", ") + std::to_string(not_drawn[i]);
    }
    caption += ".";
  }
  out += "<p class=\"caption\">" + caption + "</p>";
}

// ---------------------------------------------------------------- range plots

// How many points of each kind one plot may draw, `total` in all. While the
// plot has no more, it draws everything. Otherwise the rejected and flagged
// ranges, few but the point of the figure, keep all of theirs up to a share
// each, and the used ranges, the unsolved ones and the curve share the rest
// in proportion to their numbers.
std::vector<std::size_t> plot_budget(const std::vector<std::size_t>& counts,
                                     const std::vector<double>& capped_share, std::size_t total) {
  std::size_t sum = 0;
  for (const std::size_t c : counts) {
    sum += c;
  }
  if (sum <= total) {
    return counts;
  }
  std::vector<std::size_t> budget(counts.size(), 0);
  std::size_t rest = total;
  std::size_t uncapped = 0;
  for (std::size_t k = 0; k < counts.size(); ++k) {
    if (capped_share[k] > 0.0) {
      budget[k] = std::min(counts[k],
                           static_cast<std::size_t>(capped_share[k] * static_cast<double>(total)));
      rest -= budget[k];
    } else {
      uncapped += counts[k];
    }
  }
  for (std::size_t k = 0; k < counts.size(); ++k) {
    if (capped_share[k] <= 0.0 && uncapped > 0) {
      budget[k] =
          static_cast<std::size_t>(static_cast<double>(rest) * static_cast<double>(counts[k]) /
                                   static_cast<double>(uncapped));
    }
  }
  return budget;
}

// Adds at most `budget` of the points as dots, keeping each column's
// extremes. Returns how many were drawn.
std::size_t draw_points(Dots& dots, const std::vector<double>& xs, const std::vector<double>& ys,
                        const Frame& f, std::size_t budget) {
  const std::vector<std::size_t> kept =
      report_internal::min_max_within(xs, ys, f.left, f.right(), budget);
  for (const std::size_t i : kept) {
    dots.add(xs[i], std::clamp(ys[i], f.top, f.bottom()));
  }
  return kept.size();
}

struct PlotData {
  std::vector<double> x[kUses];  // pixel x per kind
  std::vector<double> y[kUses];  // pixel y
};

void transponder_card(std::string& out, const Prepared& p, const Transponder& t) {
  const std::vector<RangeMeasurement>& ranges = p.drive.ranges;
  // The horizontal extent: this transponder's ranges.
  double x0 = std::numeric_limits<double>::infinity();
  double x1 = -x0;
  for (const std::size_t i : t.ranges) {
    x0 = std::min(x0, p.x_of_range(i));
    x1 = std::max(x1, p.x_of_range(i));
  }
  if (!(x1 > x0)) {
    x0 -= 1.0;
    x1 += 1.0;
  }
  const double pad = 0.01 * (x1 - x0);
  x0 -= pad;
  x1 += pad;

  // The curve: the range the solved positions predict, |T - B| in 3-D with
  // the heights, at the cycles that measured this transponder.
  std::vector<double> curve_x;
  std::vector<double> curve_r;
  std::vector<int> curve_piece;
  if (t.has_position()) {
    const double z = std::isfinite(t.result->z_m) ? t.result->z_m : p.site.height_of(t.id);
    const double dz = z - p.site.antenna_height_m;
    // The estimated range corrections, so the curve is what the solve
    // predicted: measured = scale * |T - B| + offset.
    double scale = 1.0;
    double offset = 0.0;
    const std::string own_scope = "transponder " + std::to_string(t.id);
    for (const RangeCorrection& c : p.in.corrections) {
      if (c.scope != "all transponders" && c.scope != own_scope) {
        continue;
      }
      if (c.name == "range scale") {
        scale = c.value;
      } else if (c.name == "range offset") {
        offset = c.value;
      }
    }
    // In an asynchronous drive every range is its own cycle, and the other
    // transponders' ranges lie between two of this one's.
    const int max_gap =
        p.drive.has_cycle ? 5 : 5 * std::max<int>(1, static_cast<int>(p.transponders.size()));
    int last_cycle = std::numeric_limits<int>::min() / 2;
    int piece = 0;
    for (const std::size_t i : t.ranges) {
      const int k = p.cycle_of_range[i];
      const PositionResult* b = p.position[static_cast<std::size_t>(k)];
      if (b == nullptr) {
        continue;
      }
      // A gap of more than a few cycles (out of sight, not located) breaks
      // the curve rather than bridging it with a straight line.
      if (!curve_x.empty() && k - last_cycle > max_gap) {
        ++piece;
      }
      last_cycle = k;
      const double ddx = t.result->x_m - b->x_m;
      const double ddy = t.result->y_m - b->y_m;
      curve_x.push_back(p.x_of_range(i));
      curve_r.push_back(scale * std::sqrt(ddx * ddx + ddy * ddy + dz * dz) + offset);
      curve_piece.push_back(piece);
    }
  }

  // The vertical extent: the used ranges and the curve, widened for the
  // rejected ones by at most half that span (or 2 m); points beyond sit on the edge.
  double core_lo = std::numeric_limits<double>::infinity();
  double core_hi = -core_lo;
  double all_lo = core_lo;
  double all_hi = -core_lo;
  for (const std::size_t i : t.ranges) {
    const Use use = p.use[i];
    const double r = ranges[i].range_m;
    if (use == Use::kUnitError) {
      continue;
    }
    all_lo = std::min(all_lo, r);
    all_hi = std::max(all_hi, r);
    if (use == Use::kUsed) {
      core_lo = std::min(core_lo, r);
      core_hi = std::max(core_hi, r);
    }
  }
  for (const double r : curve_r) {
    core_lo = std::min(core_lo, r);
    core_hi = std::max(core_hi, r);
  }
  if (!(core_hi >= core_lo)) {
    core_lo = all_lo;
    core_hi = all_hi;
  }
  if (!(core_hi >= core_lo)) {  // only unit errors
    core_lo = 0.0;
    core_hi = 1.0;
  }
  const double extra = std::max(0.5 * (core_hi - core_lo), 2.0);
  double y0 = std::max(all_lo, core_lo - extra);
  double y1 = std::min(all_hi, core_hi + extra);
  y0 = std::min(y0, core_lo);
  y1 = std::max(y1, core_hi);
  if (!(y1 - y0 > 0.05)) {
    y0 -= 0.5;
    y1 += 0.5;
  }
  const double ypad = 0.05 * (y1 - y0);
  y0 -= ypad;
  y1 += ypad;

  Frame f;
  f.left = 62.0;
  f.top = 8.0;
  f.width = 600.0 - f.left - 18.0;
  f.height = 150.0;
  f.x = Scale{x0, x1, f.left, f.right()};
  f.y = Scale{y0, y1, f.bottom(), f.top};

  PlotData data;
  for (const std::size_t i : t.ranges) {
    const int u = index_of(p.use[i]);
    data.x[u].push_back(f.x(p.x_of_range(i)));
    data.y[u].push_back(f.y(ranges[i].range_m));
  }
  // Kinds in the order of Use, then the curve; shares > 0 are capped kinds.
  std::vector<std::size_t> counts;
  for (int u = 0; u < kUses; ++u) {
    counts.push_back(data.x[u].size());
  }
  counts.push_back(curve_x.size());
  const std::vector<double> shares = {0.0, 0.07, 0.2, 0.08, 0.0, 0.0};
  const std::vector<std::size_t> budget = plot_budget(counts, shares, p.options.max_plot_points);
  Dots dots[kUses];
  std::size_t drawn = 0;
  for (int u = 0; u < kUses; ++u) {
    drawn += draw_points(dots[u], data.x[u], data.y[u], f, budget[static_cast<std::size_t>(u)]);
  }

  // The curve, thinned by columns too: its extremes per column, joined in
  // order within each piece.
  std::string curve_d;
  if (!curve_x.empty()) {
    std::vector<double> cx(curve_x.size());
    std::vector<double> cy(curve_x.size());
    for (std::size_t n = 0; n < curve_x.size(); ++n) {
      cx[n] = f.x(curve_x[n]);
      cy[n] = f.y(curve_r[n]);
    }
    const std::vector<std::size_t> kept =
        report_internal::min_max_within(cx, cy, f.left, f.right(), budget.back());
    for (std::size_t n = 0; n < kept.size(); ++n) {
      const std::size_t j = kept[n];
      const bool joined = n > 0 && curve_piece[kept[n - 1]] == curve_piece[j];
      curve_d += joined ? ' ' : 'M';
      curve_d += px(cx[j]) + " " + px(std::clamp(cy[j], f.top, f.bottom()));
    }
  }

  const std::string id = std::to_string(t.id);
  std::string svg = "<svg class=\"range-plot\" id=\"range-plot-" + id +
                    "\" viewBox=\"0 0 600 192\" role=\"img\" aria-label=\"ranges of transponder " +
                    id + "\"><defs>" + clip_rect("clip-range-" + id, f) + "</defs>";
  axes(svg, f, nice_ticks(x0, x1, 6), nice_ticks(y0, y1, 5), p.x_title(), "range (m)", true);
  svg += "<g clip-path=\"url(#clip-range-" + id + ")\">";
  svg += dots[index_of(Use::kNotLocated)].path("#c9c9c9", 2.4);
  svg += dots[index_of(Use::kUnsolved)].path("#8a8a8a", 2.4);
  svg += dots[index_of(Use::kUsed)].path("#3a3a3a", 2.4);
  if (!curve_d.empty()) {
    svg += "<path d=\"" + curve_d + "\" class=\"curve\"/>";
  }
  svg += dots[index_of(Use::kUnitError)].path("#f0a000", 3.4, "square");
  svg += dots[index_of(Use::kOutlier)].path("#d62020", 3.6);
  svg += "</g></svg>";

  // Residuals after the solve, measured minus predicted.
  const double sigma = p.site.range_sigma_m;
  double largest_used = 0.0;
  for (const std::size_t i : t.ranges) {
    if (p.use[i] == Use::kUsed && std::isfinite(p.residual[i])) {
      largest_used = std::max(largest_used, std::abs(p.residual[i]));
    }
  }
  const double limit = std::max(4.0 * sigma, 1.15 * largest_used);
  Frame g = f;
  g.height = 80.0;
  g.y = Scale{-limit, limit, g.bottom(), g.top};
  std::vector<double> rx[2];
  std::vector<double> ry[2];
  for (const std::size_t i : t.ranges) {
    if (!std::isfinite(p.residual[i])) {
      continue;
    }
    const int which = p.use[i] == Use::kUsed ? 0 : p.use[i] == Use::kOutlier ? 1 : -1;
    if (which < 0) {
      continue;
    }
    rx[which].push_back(g.x(p.x_of_range(i)));
    ry[which].push_back(g.y(p.residual[i]));
  }
  Dots used_residuals;
  Dots outlier_residuals;
  const std::vector<std::size_t> residual_budget =
      plot_budget({rx[0].size(), rx[1].size()}, {0.0, 0.25}, p.options.max_plot_points);
  draw_points(used_residuals, rx[0], ry[0], g, residual_budget[0]);
  draw_points(outlier_residuals, rx[1], ry[1], g, residual_budget[1]);
  std::string rsvg = "<svg class=\"residual-plot\" id=\"residual-plot-" + id +
                     "\" viewBox=\"0 0 600 122\" role=\"img\" aria-label=\"residuals of "
                     "transponder " +
                     id + "\"><defs>" + clip_rect("clip-residual-" + id, g) + "</defs>";
  axes(rsvg, g, nice_ticks(x0, x1, 6), nice_ticks(-limit, limit, 4), p.x_title(), "residual (m)",
       false);
  rsvg += "<g clip-path=\"url(#clip-residual-" + id + ")\">";
  for (const double level : {-3.0 * sigma, 3.0 * sigma}) {
    rsvg += "<line x1=\"" + px(g.left) + "\" y1=\"" + px(g.y(level)) + "\" x2=\"" + px(g.right()) +
            "\" y2=\"" + px(g.y(level)) + "\" class=\"sigma-line\"/>";
  }
  rsvg += "<line x1=\"" + px(g.left) + "\" y1=\"" + px(g.y(0.0)) + "\" x2=\"" + px(g.right()) +
          "\" y2=\"" + px(g.y(0.0)) + "\" class=\"zero-line\"/>";
  rsvg += used_residuals.path("#3a3a3a", 2.2);
  rsvg += outlier_residuals.path("#d62020", 3.4);
  rsvg += "</g></svg>";

  const TransponderStatus status = t.status();
  std::string facts;
  if (t.result != nullptr && std::isfinite(t.result->error_radius95_m)) {
    facts += "r95 " + fixed(t.result->error_radius95_m, 3) + " m \u00b7 ";
  }
  facts += count_text(t.uses[index_of(Use::kUsed)]) + " used \u00b7 " +
           count_text(t.uses[index_of(Use::kOutlier)]) + " outliers \u00b7 " +
           count_text(t.uses[index_of(Use::kUnitError)]) + " unit errors";
  if (t.uses[index_of(Use::kNotLocated)] > 0) {
    facts += " \u00b7 " + count_text(t.uses[index_of(Use::kNotLocated)]) + " not located";
  }
  if (t.result != nullptr && std::isfinite(t.result->rms_residual_m)) {
    facts += " \u00b7 rms " + fixed(t.result->rms_residual_m, 4) + " m";
  }
  const std::size_t total = t.ranges.size();
  if (drawn < total) {
    facts += " \u00b7 " + count_text(drawn) + " of " + count_text(total) + " ranges drawn";
  }
  out += "<div class=\"card\" id=\"transponder-" + id + "\"><h3>Transponder " + id +
         " <span class=\"status\" style=\"background:" + status_colour(status) + "\">" +
         (t.result != nullptr ? to_string(status) : "not solved") + "</span>" +
         (t.moved ? " <span class=\"moved\">moved</span>" : "") + "</h3><p class=\"facts\">" +
         facts + "</p>" + svg + rsvg + "</div>";
}

// ---------------------------------------------------------------- histogram

void residual_histogram(std::string& out, const Prepared& p) {
  std::vector<double> used;
  std::vector<double> outliers;
  for (std::size_t i = 0; i < p.use.size(); ++i) {
    if (!std::isfinite(p.residual[i])) {
      continue;
    }
    if (p.use[i] == Use::kUsed) {
      used.push_back(p.residual[i]);
    } else if (p.use[i] == Use::kOutlier) {
      outliers.push_back(p.residual[i]);
    }
  }
  if (used.empty()) {
    const bool stored_without = p.survey != nullptr && p.survey->ranges.empty();
    out += std::string("<p id=\"residual-histogram\">No residuals: ") +
           (p.survey == nullptr ? "there is no survey."
            : stored_without    ? "this survey carries no per-range results (it was stored by "
                                  "an older lprcal)."
                                : "no range was used in a solution.") +
           "</p>";
    return;
  }
  const double sigma = p.site.range_sigma_m;
  double sum_squares = 0.0;
  double largest = 0.0;
  for (const double e : used) {
    sum_squares += e * e;
    largest = std::max(largest, std::abs(e));
  }
  const double rms = std::sqrt(sum_squares / static_cast<double>(used.size()));
  const double limit = std::max(4.0 * sigma, 1.05 * largest);
  constexpr int kBins = 60;
  std::vector<std::size_t> used_bins(kBins, 0);
  std::vector<std::size_t> outlier_bins(kBins, 0);
  std::size_t outliers_beyond = 0;
  const auto bin_of = [&](double e) {
    return std::clamp(static_cast<int>(std::floor((e + limit) / (2.0 * limit) * kBins)), 0,
                      kBins - 1);
  };
  for (const double e : used) {
    ++used_bins[static_cast<std::size_t>(bin_of(e))];
  }
  for (const double e : outliers) {
    if (std::abs(e) > limit) {
      ++outliers_beyond;
    } else {
      ++outlier_bins[static_cast<std::size_t>(bin_of(e))];
    }
  }
  std::size_t tallest = 1;
  for (int b = 0; b < kBins; ++b) {
    tallest = std::max(tallest, used_bins[b] + outlier_bins[b]);
  }
  Frame f;
  f.left = 70.0;
  f.top = 10.0;
  f.width = 1200.0 - f.left - 20.0;
  f.height = 200.0;
  f.x = Scale{-limit, limit, f.left, f.right()};
  f.y = Scale{0.0, static_cast<double>(tallest) * 1.08, f.bottom(), f.top};
  std::string svg =
      "<svg id=\"residual-histogram\" class=\"figure\" viewBox=\"0 0 1200 250\" role=\"img\" "
      "aria-label=\"residual histogram\">";
  axes(svg, f, nice_ticks(-limit, limit, 10), nice_ticks(f.y.d0, f.y.d1, 5),
       "residual, measured \u2212 predicted (m)", "ranges", false);
  const double bin_px = f.width / kBins;
  for (int b = 0; b < kBins; ++b) {
    const double x = f.left + b * bin_px;
    const double h_used = f.y.p0 - f.y(static_cast<double>(used_bins[b]));
    const double h_out = f.y.p0 - f.y(static_cast<double>(outlier_bins[b]));
    if (used_bins[b] > 0) {
      svg += "<rect x=\"" + px(x + 0.5) + "\" y=\"" + px(f.bottom() - h_used) + "\" width=\"" +
             px(bin_px - 1) + "\" height=\"" + px(h_used) + "\" fill=\"#5a6f8a\"/>";
    }
    if (outlier_bins[b] > 0) {
      svg += "<rect x=\"" + px(x + 0.5) + "\" y=\"" + px(f.bottom() - h_used - h_out) +
             "\" width=\"" + px(bin_px - 1) + "\" height=\"" + px(h_out) + "\" fill=\"#d62020\"/>";
    }
  }
  // The normal density of the stated range noise, scaled to the counts: the
  // residuals should look like it.
  std::string d;
  const double bin_m = 2.0 * limit / kBins;
  for (int s = 0; s <= 240; ++s) {
    const double e = -limit + 2.0 * limit * s / 240.0;
    const double density =
        std::exp(-0.5 * e * e / (sigma * sigma)) / (sigma * std::sqrt(2.0 * kPi));
    const double count = density * bin_m * static_cast<double>(used.size());
    d += s == 0 ? 'M' : ' ';
    d += px(f.x(e)) + " " + px(std::max(f.y(count), f.top));
  }
  svg += "<path d=\"" + d + "\" class=\"normal\"/>";
  svg += "</svg>";
  out += svg;
  std::string caption = "Residuals of all " + count_text(used.size()) + " used ranges (blue; rms " +
                        fixed(rms, 4) + " m) and of " + count_text(outliers.size()) +
                        " ranges rejected as outliers (red";
  if (outliers_beyond > 0) {
    caption += ", " + count_text(outliers_beyond) + " of them beyond \u00b1" + fixed(limit, 3) +
               " m, not shown";
  }
  caption +=
      "). Line: the normal distribution of the stated range noise, \u03c3 = " + fixed(sigma, 3) +
      " m.";
  out += "<p class=\"caption\">" + caption + "</p>";
}

// ---------------------------------------------------------------- tables

std::string given_text(const Transponder& t) {
  if (t.x_given() && t.y_given()) {
    return "x, y";
  }
  if (t.x_given()) {
    return "x";
  }
  return t.y_given() ? "y" : "";
}

void results_table(std::string& out, const Prepared& p) {
  out +=
      "<table id=\"transponder-table\" class=\"results\"><thead><tr><th>transponder</th>"
      "<th>status</th><th>given</th><th>x (m)</th><th>y (m)</th><th>z (m)</th>"
      "<th>\u03c3x (m)</th><th>\u03c3y (m)</th><th>r95 (m)</th><th>tolerance</th>"
      "<th>used</th><th>rejected</th><th>rms (m)</th><th>moved</th></tr></thead><tbody>";
  for (const Transponder& t : p.transponders) {
    const TransponderResult* r = t.result;
    const TransponderStatus status = t.status();
    const bool pass = r != nullptr && p.survey != nullptr && p.survey->summary.usable() &&
                      (status == TransponderStatus::kOk || status == TransponderStatus::kKnown);
    std::string check;
    if (pass) {
      check = status == TransponderStatus::kKnown ? "pass (given)" : "pass";
    } else if (status == TransponderStatus::kPoor) {
      check = "FAIL: r95 > " + fixed(p.site.tolerance_m, 3);
    } else if (status == TransponderStatus::kAmbiguous && r != nullptr) {
      check = "FAIL: side of the track undecided, or at " + fixed(r->x_alt_m, 4) + ", " +
              fixed(r->y_alt_m, 4);
    } else if (status == TransponderStatus::kConflicting && r != nullptr) {
      check = "FAIL: ranges from two places, also " + fixed(r->x_alt_m, 4) + ", " +
              fixed(r->y_alt_m, 4) + " (moved, or ids swapped)";
    } else {
      check = "FAIL: no position";
    }
    const auto cell = [](double v, int decimals) { return "<td>" + fixed(v, decimals) + "</td>"; };
    out += "<tr class=\"" + std::string(pass ? "pass" : "fail") + "\"><td>" + std::to_string(t.id) +
           "</td><td><span class=\"dot\" style=\"background:" + status_colour(status) +
           "\"></span>" + (r != nullptr ? to_string(status) : "not solved") + "</td><td>" +
           given_text(t) + "</td>";
    if (r != nullptr) {
      out += cell(r->x_m, 4) + cell(r->y_m, 4) + cell(r->z_m, 3) + cell(r->sigma_x_m, 4) +
             cell(r->sigma_y_m, 4) + cell(r->error_radius95_m, 4);
    } else {
      out += "<td>\u2013</td><td>\u2013</td><td>" + fixed(p.site.height_of(t.id), 3) +
             "</td><td>\u2013</td><td>\u2013</td><td>\u2013</td>";
    }
    out += "<td class=\"check\">" + escape(check) + "</td>";
    if (r != nullptr) {
      out += "<td>" + count_text(r->ranges_used) + "</td><td>" + count_text(r->ranges_rejected) +
             "</td>" + cell(r->rms_residual_m, 4);
    } else {
      out += "<td>\u2013</td><td>" + count_text(t.uses[index_of(Use::kUnitError)]) +
             "</td><td>\u2013</td>";
    }
    out += std::string("<td>") + (t.moved ? "moved" : "") + "</td></tr>";
  }
  out += "</tbody></table>";
  out += "<p class=\"caption\">Tolerance " + fixed(p.site.tolerance_m, 3) +
         " m on the 95 % error radius r95 (site file). Known transponders are given by the site "
         "file and pass as given. Rejected counts the unit's error codes and the residual "
         "test's outliers.</p>";
}

void corrections_section(std::string& out, const Prepared& p) {
  out += "<section id=\"corrections\"><h2>Range offset and scale</h2>";
  if (p.in.corrections.empty()) {
    out +=
        "<p id=\"corrections-status\">Not estimated. This version of lprcal models every "
        "range without an offset or scale error (the range model of docs/solver.md); the "
        "site file's <code>[calibration]</code> keys have no effect yet.</p>";
  } else {
    out +=
        "<table class=\"results\"><thead><tr><th>correction</th><th>applies to</th>"
        "<th>estimate</th><th>\u03c3</th></tr></thead><tbody>";
    for (const RangeCorrection& c : p.in.corrections) {
      out += "<tr><td>" + escape(c.name) + "</td><td>" + escape(c.scope) + "</td><td>" +
             fixed(c.value, 4) + " " + escape(c.unit) + "</td><td>" + fixed(c.sigma, 4) + " " +
             escape(c.unit) + "</td></tr>";
    }
    out += "</tbody></table>";
  }
  out += "</section>";
}

void moved_section(std::string& out, const Prepared& p) {
  out += "<section id=\"moved\"><h2>Moved transponders</h2>";
  if (p.in.previous == nullptr) {
    out += "<p>No previous table to compare with (<code>--previous TABLE.csv</code>).</p>";
  } else if (p.survey == nullptr) {
    out +=
        "<p>No survey to compare with the previous table " + escape(p.in.previous_source) + ".</p>";
  } else {
    out += "<p>Compared with the previous table <code>" + escape(p.in.previous_source) +
           "</code>: " + std::to_string(p.compared) +
           " transponders have a position in both. A transponder counts as moved when it lies "
           "farther from its previous position than " +
           fixed(p.move_tolerance_m, 3) + " m plus its own 95 % radius. <strong>" +
           std::to_string(p.moved.size()) + " moved.</strong></p>";
    if (!p.moved.empty()) {
      out +=
          "<table class=\"results\"><thead><tr><th>transponder</th><th>moved by (m)</th>"
          "<th>allowance (m)</th></tr></thead><tbody>";
      for (const MovedTransponder& m : p.moved) {
        out += "<tr class=\"fail\"><td>" + std::to_string(m.id) + "</td><td>" +
               fixed(m.distance_m, 3) + "</td><td>" + fixed(m.allowance_m, 3) + "</td></tr>";
      }
      out += "</tbody></table>";
    }
  }
  out += "</section>";
}

std::string now_utc() {
  const double now =
      std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  return report_internal::utc_time(now);
}

void provenance_section(std::string& out, const Prepared& p) {
  const ReportProvenance& v = p.in.provenance;
  const auto or_unknown = [](const std::string& text) {
    return text.empty() ? std::string("<em>not recorded</em>") : escape(text);
  };
  out += "<section id=\"provenance\"><h2>Provenance</h2><table class=\"facts-table\"><tbody>";
  const auto row = [&](const char* key, const std::string& html) {
    out += std::string("<tr><th>") + key + "</th><td>" + html + "</td></tr>";
  };
  row("solved by", "lprcal " + or_unknown(v.program_version));
  row("report by", std::string("lprcal ") + LPRCAL_VERSION);
  row("drive", or_unknown(v.drive) + " \u2014 " + count_text(p.drive.ranges.size()) +
                   " ranges in " + count_text(p.cycles.size()) + " cycles");
  row("site file",
      or_unknown(v.site_source) +
          (p.site.name.empty() ? "" : " (site \u201c" + escape(p.site.name) + "\u201d)"));
  if (!v.calibration.empty()) {
    row("calibration", escape(v.calibration));
  }
  row("solver options", "<code>" + or_unknown(v.options) + "</code>");
  if (p.survey != nullptr) {
    row("solver summary", escape(p.survey->summary.one_line()));
  }
  row("solved at", or_unknown(v.solved_at));
  row("report made", escape(v.created_at.empty() ? now_utc() : v.created_at));
  if (p.unmatched_results > 0) {
    row("warning", count_text(p.unmatched_results) +
                       " per-range results of the survey name ranges this drive does not have: "
                       "the drive is not the one that was solved");
  }
  out += "</tbody></table>";
  if (!v.site_text.empty()) {
    out += "<h3>Site file as solved with</h3><pre class=\"site-text\">" + escape(v.site_text) +
           "</pre>";
  }
  out += "</section>";
}

void summary_facts(std::string& out, const Prepared& p) {
  out += "<dl class=\"summary\">";
  const auto fact = [&](const std::string& key, const std::string& value) {
    out += "<div><dt>" + key + "</dt><dd>" + value + "</dd></div>";
  };
  std::size_t statuses[static_cast<int>(TransponderStatus::kConflicting) + 1] = {};
  for (const Transponder& t : p.transponders) {
    ++statuses[static_cast<int>(t.status())];
  }
  fact("transponders",
       count_text(p.transponders.size()) + ": " +
           count_text(statuses[static_cast<int>(TransponderStatus::kOk)]) + " ok, " +
           count_text(statuses[static_cast<int>(TransponderStatus::kPoor)]) + " poor, " +
           count_text(statuses[static_cast<int>(TransponderStatus::kKnown)]) + " known, " +
           count_text(statuses[static_cast<int>(TransponderStatus::kUnobservable)]) +
           " unobservable, " +
           count_text(statuses[static_cast<int>(TransponderStatus::kAmbiguous)]) + " ambiguous" +
           (statuses[static_cast<int>(TransponderStatus::kConflicting)] > 0
                ? ", " + count_text(statuses[static_cast<int>(TransponderStatus::kConflicting)]) +
                      " conflicting"
                : std::string()));
  fact("ranges",
       count_text(p.drive.ranges.size()) + ": " + count_text(p.use_count[index_of(Use::kUsed)]) +
           " used, " + count_text(p.use_count[index_of(Use::kOutlier)]) + " outliers, " +
           count_text(p.use_count[index_of(Use::kUnitError)]) + " unit errors" +
           (p.use_count[index_of(Use::kNotLocated)] > 0
                ? ", " + count_text(p.use_count[index_of(Use::kNotLocated)]) + " not located"
                : std::string()));
  std::size_t located = 0;
  for (const PositionResult* position : p.position) {
    located += position != nullptr ? 1 : 0;
  }
  fact("cycles", count_text(p.cycles.size()) + ", " + count_text(located) + " located");
  fact("tolerance", fixed(p.site.tolerance_m, 3) + " m (95 % radius)");
  fact("range noise", "\u03c3 " + fixed(p.site.range_sigma_m, 3) + " m stated");
  if (p.survey != nullptr) {
    const Summary& s = p.survey->summary;
    fact("residual rms",
         fixed(s.residual_rms_m, 4) + " m, variance factor " + fixed(s.variance_factor, 2));
    fact("unexplained cycles", fixed(100.0 * s.unexplained_cycle_share, 2) + " %");
    fact("solve", fixed(s.total_seconds, 1) + " s, " + std::to_string(s.attempts) +
                      (s.attempts == 1 ? " attempt" : " attempts"));
  }
  out += "</dl>";
}

constexpr const char* kStyle = R"css(
*{box-sizing:border-box}
body{margin:0;background:#fff;color:#1c1c1c;font:14px/1.45 "DejaVu Sans",Verdana,Arial,sans-serif}
main{max-width:1240px;margin:0 auto;padding:18px 20px 40px}
h1{font-size:24px;margin:0 0 2px}
h2{font-size:18px;margin:26px 0 8px;border-bottom:1px solid #ccc;padding-bottom:3px}
h3{font-size:14px;margin:0 0 2px}
.subtitle{color:#555;margin:0 0 12px}
.verdict{display:flex;gap:16px;align-items:center;padding:12px 16px;border-radius:6px;
  border:2px solid;margin:10px 0}
.verdict.pass{background:#e8f5e9;border-color:#23883a}
.verdict.fail{background:#fdecea;border-color:#c62828}
.verdict .word{font-size:30px;font-weight:bold;letter-spacing:1px}
.verdict.pass .word{color:#1b6e2e}.verdict.fail .word{color:#b71c1c}
.summary{display:grid;grid-template-columns:repeat(4,1fr);gap:6px 16px;margin:10px 0}
.summary dt{font-size:12px;color:#666}.summary dd{margin:0}
svg{display:block;width:100%;height:auto;font-size:11px;font-family:inherit}
svg text{fill:#222}
.figure{max-width:1200px}
.grid{stroke:#e6e6e6;stroke-width:1}
.axis-title{fill:#555}
.drive{fill:none;stroke-width:2.2;stroke-linejoin:round;stroke-linecap:round}
.ellipse{fill:none;stroke-width:1.4}
.marker{stroke:#fff;stroke-width:1}
.label{font-weight:bold;paint-order:stroke;stroke:#fff;stroke-width:3px}
.curve{fill:none;stroke:#1f77d0;stroke-width:1.6;stroke-linejoin:round}
.zero-line{stroke:#1f77d0;stroke-width:1}
.sigma-line{stroke:#999;stroke-width:1;stroke-dasharray:4 3}
.normal{fill:none;stroke:#e07800;stroke-width:2}
.caption{color:#444;font-size:13px;margin:4px 0 0}
.cards{display:grid;grid-template-columns:1fr 1fr;gap:14px}
.card{border:1px solid #ddd;border-radius:4px;padding:8px 10px}
.facts{font-size:12px;color:#444;margin:0 0 4px}
.status,.moved{color:#fff;border-radius:3px;padding:0 6px;font-size:12px;font-weight:normal}
.moved{background:#6a1b9a}
.dot{display:inline-block;width:10px;height:10px;border-radius:50%;margin-right:5px}
table{border-collapse:collapse;font-size:13px}
.results th,.results td{border:1px solid #d5d5d5;padding:3px 7px;text-align:right}
.results th{background:#f2f2f2}
.results td:nth-child(2),.results td:nth-child(3),.results td.check{text-align:left}
.results tr.fail td.check{color:#b71c1c;font-weight:bold}
.facts-table th{text-align:left;vertical-align:top;padding:2px 14px 2px 0;color:#555;font-weight:normal}
.facts-table td{padding:2px 0}
.site-text{background:#f7f7f7;border:1px solid #ddd;padding:8px;font-size:12px;white-space:pre-wrap}
.key{font-size:13px;color:#444}
.key span{display:inline-block;margin-right:14px}
.key i{display:inline-block;width:10px;height:10px;border-radius:50%;margin-right:4px;vertical-align:-1px}
.key i.square{border-radius:0}
.key i.ramp{width:140px;border-radius:0;margin:0 4px}
.key i.given{border-radius:0;border:1.5px solid #1f5fae;width:13px;height:13px;vertical-align:-2px}
.key i.ellipse-key{border:1.4px solid #23883a;width:18px;height:10px}
@media print{
  @page{size:A4;margin:12mm}
  body{font-size:9.5pt}
  main{max-width:none;padding:0}
  .summary{grid-template-columns:repeat(3,1fr)}
  /* One plot a row: two would print their labels at 5 pt. */
  .cards{grid-template-columns:1fr;gap:6px}
  /* The map and the histogram are 1200 units wide: larger text keeps it near 9 pt on paper. */
  #site-map,#residual-histogram{font-size:16px}
  .results{font-size:7.5pt;width:100%}
  .results th,.results td{padding:1px 3px}
  .card,figure,svg,tr,.verdict{break-inside:avoid}
  h2,h3{break-after:avoid}
  .verdict,.status,.moved,.dot,.results th{print-color-adjust:exact;-webkit-print-color-adjust:exact}
}
)css";

}  // namespace

std::string report_utc_time(double unix_seconds) {
  return report_internal::utc_time(unix_seconds);
}

bool report_passes(const Survey* survey) {
  if (survey == nullptr || !survey->summary.usable() || survey->transponders.empty()) {
    return false;
  }
  return std::all_of(
      survey->transponders.begin(), survey->transponders.end(), [](const TransponderResult& t) {
        return t.status == TransponderStatus::kOk || t.status == TransponderStatus::kKnown;
      });
}

std::string render_report_html(const ReportInput& input, const ReportOptions& options) {
  if (input.drive == nullptr || input.site == nullptr) {
    throw std::invalid_argument("render_report_html: the drive and the site are required");
  }
  Prepared p(input, options);
  index_cycles(p);
  match_range_results(p);
  collect_transponders(p);
  compare_with_previous(p);
  const Verdict verdict = verdict_of(p);

  const std::string site_name = p.site.name.empty() ? std::string("unnamed site") : p.site.name;
  std::string out;
  out.reserve(1 << 20);
  out +=
      "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
      "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; "
      "style-src 'unsafe-inline'\">"
      "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
      "<meta name=\"generator\" content=\"lprcal " LPRCAL_VERSION "\">";
  out += "<title>Calibration report \u2014 " + escape(site_name) + "</title><style>";
  out += kStyle;
  out += "</style></head><body><main>\n";
  out += "<h1>Calibration report \u2014 " + escape(site_name) + "</h1>";
  out +=
      "<p class=\"subtitle\">Drive " + escape(input.provenance.drive) + " \u00b7 site file " +
      escape(input.provenance.site_source.empty() ? p.site.source : input.provenance.site_source) +
      " \u00b7 report made " +
      escape(input.provenance.created_at.empty() ? now_utc() : input.provenance.created_at) +
      "</p>";
  const bool pass = verdict.pass;
  out += "<div id=\"verdict\" class=\"verdict " + std::string(pass ? "pass" : "fail") +
         "\"><span class=\"word\">" + (pass ? "PASS" : "FAIL") + "</span><span>" +
         escape(verdict.text) + "</span></div>";
  if (!p.moved.empty()) {
    out += "<p><strong>" + std::to_string(p.moved.size()) +
           " transponders moved</strong> since the previous table (see Moved transponders).</p>";
  }
  summary_facts(out, p);
  out += "\n<section id=\"map\"><h2>Site map</h2>";
  site_map(out, p);
  out += "</section>\n<section id=\"table\"><h2>Transponder table</h2>";
  results_table(out, p);
  out += "</section>\n";
  corrections_section(out, p);
  moved_section(out, p);
  out += "\n<section id=\"residuals\"><h2>Residuals</h2>";
  residual_histogram(out, p);
  out += "</section>\n<section id=\"ranges\"><h2>Ranges per transponder</h2>";
  out +=
      "<p class=\"key\"><span><i style=\"background:#3a3a3a\"></i>used</span>"
      "<span><i style=\"background:#d62020\"></i>rejected as outlier</span>"
      "<span><i style=\"background:#f0a000;border-radius:0\"></i>flagged by the unit "
      "(a range of 0 m sits on the bottom edge)</span>"
      "<span><i style=\"background:#c9c9c9\"></i>not located</span>"
      "<span><i style=\"background:#1f77d0;height:3px;border-radius:0;vertical-align:3px\">"
      "</i>range predicted by the solved positions, |T \u2212 B| with the heights "
      "(times the range scale, plus the offset, where estimated)</span></p>"
      "<p class=\"caption\">Below each plot the residuals, measured \u2212 predicted, with "
      "\u00b13\u03c3 of the stated noise dashed; points beyond the frame sit on its edge. "
      "Long drives are thinned for drawing, keeping each pixel column's extremes.</p>";
  if (p.use_count[index_of(Use::kUnsolved)] > 0) {
    out += "<p class=\"caption\">Ranges in mid grey have no per-range result: " +
           std::string(p.survey == nullptr
                           ? "there is no survey."
                           : "the survey does not say what became of them (stored by an older "
                             "lprcal, or for another drive).") +
           "</p>";
  }
  out += "<div class=\"cards\">";
  for (const Transponder& t : p.transponders) {
    transponder_card(out, p, t);
    out += "\n";
  }
  out += "</div></section>\n";
  provenance_section(out, p);
  out += "</main></body></html>\n";
  return out;
}

}  // namespace lprcal

#include "synthetic.h"

#include <cmath>
#include <map>
#include <random>

namespace lprcal::testing {
namespace {

constexpr double kWidth = 300.0;
constexpr double kHeight = 200.0;
constexpr double kPerimeter = 2.0 * (kWidth + kHeight);

// The point `s` metres along the loop, counter-clockwise from the origin.
void on_loop(double s, double* x, double* y) {
  s = std::fmod(s, kPerimeter);
  if (s < kWidth) {
    *x = s;
    *y = 0.0;
  } else if (s < kWidth + kHeight) {
    *x = kWidth;
    *y = s - kWidth;
  } else if (s < 2.0 * kWidth + kHeight) {
    *x = kWidth - (s - kWidth - kHeight);
    *y = kHeight;
  } else {
    *x = 0.0;
    *y = kHeight - (s - 2.0 * kWidth - kHeight);
  }
}

}  // namespace

SyntheticSurvey make_synthetic_survey(std::int64_t cycles, std::uint64_t seed) {
  SyntheticSurvey result;
  Site& site = result.site;
  site.source = "synthetic-site.toml";
  site.name = "synthetic loop";
  site.antenna_height_m = 3.0;
  site.transponder_height_m = 5.0;
  site.tolerance_m = 0.15;
  site.range_sigma_m = 0.03;

  constexpr int kTransponders = 30;
  std::vector<double> tx(kTransponders);
  std::vector<double> ty(kTransponders);
  for (int i = 0; i < kTransponders; ++i) {
    double x = 0.0;
    double y = 0.0;
    on_loop((i + 0.5) * kPerimeter / kTransponders, &x, &y);
    // Alternately outside and inside the road, 12 m off it.
    const double off = (i % 2 == 0 ? 12.0 : -12.0);
    if (y == 0.0) {
      y -= off;
    } else if (x == kWidth) {
      x += off;
    } else if (y == kHeight) {
      y += off;
    } else {
      x -= off;
    }
    tx[static_cast<std::size_t>(i)] = x;
    ty[static_cast<std::size_t>(i)] = y;
  }
  site.transponders.push_back({1, tx[0], ty[0], std::nullopt, 0});
  site.transponders.push_back({11, tx[10], std::nullopt, std::nullopt, 0});
  site.transponders.push_back({21, std::nullopt, ty[20], std::nullopt, 0});

  Drive& drive = result.drive;
  drive.source = "synthetic-drive.csv";
  drive.has_time = true;
  drive.has_error_code = true;
  Survey& survey = result.survey;
  std::mt19937_64 random(seed);
  std::normal_distribution<double> noise(0.0, site.range_sigma_m);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  const double dz = site.transponder_height_m - site.antenna_height_m;
  constexpr double kMaxRange = 90.0;
  drive.ranges.reserve(static_cast<std::size_t>(cycles) * 6);
  survey.ranges.reserve(static_cast<std::size_t>(cycles) * 6);
  survey.trajectory.reserve(static_cast<std::size_t>(cycles));
  std::vector<int> used(kTransponders, 0);
  std::vector<int> rejected(kTransponders, 0);
  std::vector<double> squares(kTransponders, 0.0);
  for (std::int64_t k = 0; k < cycles; ++k) {
    const double time = 0.25 * static_cast<double>(k);
    double bx = 0.0;
    double by = 0.0;
    on_loop(2.0 * time, &bx, &by);
    survey.trajectory.push_back({k + 1, time, bx, by, true});
    for (int i = 0; i < kTransponders; ++i) {
      const std::size_t t = static_cast<std::size_t>(i);
      const double horizontal = std::hypot(tx[t] - bx, ty[t] - by);
      if (horizontal > kMaxRange) {
        continue;
      }
      const double truth = std::sqrt(horizontal * horizontal + dz * dz);
      RangeMeasurement r;
      r.transponder = i + 1;
      r.cycle = k + 1;
      r.time_s = time;
      RangeResult result_range;
      result_range.drive_index = static_cast<int>(drive.ranges.size());
      result_range.cycle = r.cycle;
      result_range.transponder = r.transponder;
      const double draw = uniform(random);
      if (draw < 0.003) {
        r.range_m = 0.0;
        r.error_code = 3;
        result_range.use = RangeUse::kUnitError;
        ++rejected[t];
      } else if (draw < 0.043) {
        r.range_m = truth + 0.3 + 2.7 * uniform(random);
        result_range.use = RangeUse::kOutlier;
        result_range.residual_m = r.range_m - truth;
        ++rejected[t];
      } else {
        r.range_m = truth + noise(random);
        result_range.use = RangeUse::kUsed;
        result_range.residual_m = r.range_m - truth;
        ++used[t];
        squares[t] += result_range.residual_m * result_range.residual_m;
      }
      drive.ranges.push_back(r);
      survey.ranges.push_back(result_range);
    }
  }

  Summary& s = survey.summary;
  s.termination = TerminationType::kConvergence;
  s.message = "synthetic: no solve";
  s.objective = "range";
  s.linear_solver = "dense";
  s.ranges_total = static_cast<int>(drive.ranges.size());
  s.cycles_total = static_cast<int>(cycles);
  s.cycles_located = static_cast<int>(cycles);
  double all_squares = 0.0;
  for (int i = 0; i < kTransponders; ++i) {
    const std::size_t t = static_cast<std::size_t>(i);
    TransponderResult row;
    row.id = i + 1;
    row.x_m = tx[t];
    row.y_m = ty[t];
    row.z_m = site.transponder_height_m;
    row.ranges_used = used[t];
    row.ranges_rejected = rejected[t];
    row.rms_residual_m = used[t] > 0 ? std::sqrt(squares[t] / used[t]) : kNotGiven;
    if (row.id == 1) {
      row.sigma_x_m = row.sigma_y_m = row.cov_xy_m2 = row.error_radius95_m = 0.0;
      row.status = TransponderStatus::kKnown;
      ++s.transponders_known;
    } else {
      // An ellipse leaning with the road: longer across than along.
      row.sigma_x_m = 0.004 + 0.0001 * i;
      row.sigma_y_m = 0.006;
      row.cov_xy_m2 = 0.4 * row.sigma_x_m * row.sigma_y_m;
      row.error_radius95_m = 0.016;
      row.status = TransponderStatus::kOk;
      ++s.transponders_ok;
    }
    s.ranges_used += used[t];
    s.ranges_rejected += rejected[t];
    all_squares += squares[t];
    survey.transponders.push_back(row);
  }
  s.residual_rms_m = s.ranges_used > 0 ? std::sqrt(all_squares / s.ranges_used) : 0.0;
  return result;
}

}  // namespace lprcal::testing

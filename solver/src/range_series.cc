#include "range_series.h"

#include <Eigen/Dense>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <unordered_map>

#include "block_system.h"

namespace lprcal::internal {

namespace {

// 1 / (|m|_1 |m^-1|_1) from an inverse already at hand.
double reciprocal_condition(const Eigen::Matrix3d& m, const Eigen::Matrix3d& inverse) {
  const double norm = m.cwiseAbs().colwise().sum().maxCoeff();
  const double inverse_norm = inverse.cwiseAbs().colwise().sum().maxCoeff();
  return norm > 0.0 && std::isfinite(inverse_norm) ? 1.0 / (norm * inverse_norm) : 0.0;
}

}  // namespace

// The exact reciprocal 1-norm condition number of a 3 x 3, by its cofactor
// inverse. Eigen's LDLT::rcond() estimates the same by repeated solves; for a
// 3 x 3 the estimate cost more than the fit (a quarter of the full port's
// range-series filter, which fits every range in every reweighting pass).
double reciprocal_condition(const Eigen::Matrix3d& m) {
  const double determinant = m.determinant();
  if (determinant == 0.0 || !std::isfinite(determinant)) {
    return 0.0;
  }
  return reciprocal_condition(m, m.inverse());
}

namespace {

struct Point {
  double time = 0.0;
  double range = 0.0;
  int drive_index = 0;
};

// A local polynomial around one point, fitted to its neighbours alone (not
// the point itself), so a reflected range cannot pull its own curve up.
struct LocalFit {
  bool ok = false;
  double value = 0.0;  // at the point's time
  double slope = 0.0;
  double curvature = 0.0;  // second-order coefficient
  int support = 0;         // neighbours with weight
  double delta(double dt) const { return slope * dt + curvature * dt * dt; }
};

// Up to kSide neighbours each side within kMaxWindow seconds: the range of a
// moving antenna is smooth over a second or two, a local quadratic follows it
// (curvature near the closest approach included).
constexpr int kSide = 5;
constexpr double kMaxWindow = 3.0;

// side 0: both sides; -1 (+1): the neighbours before (after) the point only,
// a straight line continued to it.
LocalFit fit_around(const std::vector<Point>& points, const std::vector<double>& weight,
                    std::size_t i, int side = 0) {
  LocalFit fit;
  const double t0 = points[i].time;
  std::size_t lo = i;
  std::size_t hi = i;
  int left = 0;
  int right = 0;
  while (side <= 0 && lo > 0 && left < kSide && t0 - points[lo - 1].time <= kMaxWindow) {
    --lo;
    left += weight[lo] > 0.0 ? 1 : 0;
  }
  while (side >= 0 && hi + 1 < points.size() && right < kSide &&
         points[hi + 1].time - t0 <= kMaxWindow) {
    ++hi;
    right += weight[hi] > 0.0 ? 1 : 0;
  }
  double span = 0.0;
  for (std::size_t j = lo; j <= hi; ++j) {
    span = std::max(span, std::abs(points[j].time - t0));
  }
  if (left + right < 3 || span <= 0.0) {
    return fit;
  }
  // Quadratic with neighbours on both sides; linear where the series starts or ends.
  const int degree = (left >= 2 && right >= 2 && left + right >= 5) ? 2 : 1;
  const double h = 1.1 * span;
  // The normal equations by the moments of u, each accumulated once: this
  // loop runs ten times per range and reweighting pass (the port: 4.9
  // million fits), and the outer product of the basis filled all nine
  // entries of the 3 x 3 every time.
  double m0 = 0.0;
  double m1 = 0.0;
  double m2 = 0.0;
  double m3 = 0.0;
  double m4 = 0.0;
  Eigen::Vector3d rhs = Eigen::Vector3d::Zero();
  for (std::size_t j = lo; j <= hi; ++j) {
    if (j == i || weight[j] <= 0.0) {
      continue;
    }
    const double u = (points[j].time - t0) / h;
    // By products, not std::pow: the two pow calls were most of this loop's cost.
    const double a = std::abs(u);
    const double b = 1.0 - a * a * a;
    const double tricube = b * b * b;
    const double w = tricube * weight[j];
    const double wu = w * u;
    const double wuu = wu * u;
    m0 += w;
    m1 += wu;
    m2 += wuu;
    m3 += wuu * u;
    m4 += wuu * u * u;
    rhs += Eigen::Vector3d(w, wu, wuu) * points[j].range;
    ++fit.support;
  }
  Eigen::Matrix3d normal;
  if (degree == 2) {
    normal << m0, m1, m2, m1, m2, m3, m2, m3, m4;
  } else {
    normal << m0, m1, 0.0, m1, m2, 0.0, 0.0, 0.0, 1.0;
    rhs(2) = 0.0;
  }
  // The cofactor inverse serves the condition test and the solve: positive
  // definite and conditioned as the test asks, the 3 x 3 needs no
  // factorisation (Eigen's LDLT beside it was a third of the fit).
  const double determinant = normal.determinant();
  if (!(determinant > 0.0) || !std::isfinite(determinant)) {
    return fit;
  }
  const Eigen::Matrix3d inverse = normal.inverse();
  if (!(reciprocal_condition(normal, inverse) >= 1e-10)) {
    return fit;
  }
  const Eigen::Vector3d c = inverse * rhs;
  if (!c.allFinite()) {
    return fit;
  }
  fit.ok = true;
  fit.value = c(0);
  fit.slope = c(1) / h;
  fit.curvature = c(2) / (h * h);
  return fit;
}

// The drive file's 0.1 ms: a drive solved as recorded and the same drive
// read back from its CSV are filtered alike.
double at_file_resolution(double time_s) {
  return std::round(time_s * 1e4) / 1e4;
}

double median(std::vector<double> values) {
  if (values.empty()) {
    return 0.0;
  }
  const auto middle = values.begin() + static_cast<std::ptrdiff_t>(values.size() / 2);
  std::nth_element(values.begin(), middle, values.end());
  return *middle;
}

}  // namespace

RangeSeries filter_range_series(const Drive& drive, const RangeSeriesOptions& options) {
  const std::size_t n = drive.ranges.size();
  RangeSeries result;
  result.aligned_range_m.resize(n);
  result.multipath.assign(n, 0);
  for (std::size_t i = 0; i < n; ++i) {
    result.aligned_range_m[i] = drive.ranges[i].range_m;
  }

  // The cycle's instant, as build_problem takes it: its first time in drive
  // order. Looked up once per range here, not in an ordered map per range in
  // the loop below (two lookups per range of a 200 000-cycle drive).
  // A cycle's ranges follow one another as a rule, so each run of them is
  // looked up once (a lookup per range was 40 ms of the port's filter).
  std::unordered_map<std::int64_t, double> first_time;
  first_time.reserve(n / 4 + 16);
  {
    std::unordered_map<std::int64_t, double>::iterator run = first_time.end();
    for (const RangeMeasurement& r : drive.ranges) {
      if (run == first_time.end() || run->first != r.cycle) {
        run = first_time.emplace(r.cycle, r.time_s).first;
      }
      if (std::isnan(run->second)) {
        run->second = r.time_s;
      }
    }
  }
  std::vector<double> cycle_time(n);
  {
    std::unordered_map<std::int64_t, double>::const_iterator run = first_time.end();
    for (std::size_t i = 0; i < n; ++i) {
      if (run == first_time.end() || run->first != drive.ranges[i].cycle) {
        run = first_time.find(drive.ranges[i].cycle);
      }
      cycle_time[i] = run->second;
    }
  }

  // Each transponder's series, found by hash (a std::map lookup per range
  // was another 40 ms of the port's filter).
  std::unordered_map<int, std::size_t> series_of_id;
  std::vector<std::vector<Point>> series;
  for (std::size_t i = 0; i < n; ++i) {
    const RangeMeasurement& r = drive.ranges[i];
    if (r.error_code != 0) {
      continue;
    }
    const double time = drive.has_time && std::isfinite(r.time_s) ? at_file_resolution(r.time_s)
                                                                  : static_cast<double>(r.cycle);
    const auto [it, inserted] = series_of_id.emplace(r.transponder, series.size());
    if (inserted) {
      series.emplace_back();
    }
    series[it->second].push_back({time, r.range_m, static_cast<int>(i)});
    if (drive.has_time && std::isfinite(r.time_s) && std::abs(r.time_s - cycle_time[i]) > 1e-6) {
      result.polled_within_cycle = true;
    }
  }
  // The longest series first, each taken by the next free thread: two
  // fixed shares of the ranges left one thread a third of the filter alone
  // on the port. A series writes only its own ranges' entries, so the
  // result does not depend on who filters it.
  std::vector<std::size_t> longest_first(series.size());
  std::iota(longest_first.begin(), longest_first.end(), std::size_t{0});
  std::stable_sort(
      longest_first.begin(), longest_first.end(),
      [&series](std::size_t a, std::size_t b) { return series[a].size() > series[b].size(); });

  const double sigma = options.range_sigma_m;
  // Each series is filtered on its own, on whichever thread takes it (below).
  const int threads = thread_count(options.threads);
  std::vector<int> multipath_count(static_cast<std::size_t>(threads), 0);
  std::vector<int> aligned_count(multipath_count.size(), 0);
  auto filter_one = [&](std::vector<Point>& points, int worker) {
    std::stable_sort(points.begin(), points.end(),
                     [](const Point& a, const Point& b) { return a.time < b.time; });
    const std::size_t m = points.size();
    std::vector<double> weight(m, 1.0);
    std::vector<LocalFit> fits(m);
    std::vector<double> residual(m, 0.0);
    double scale = sigma;
    // Iterative reweighting, one-sided: ranges above the curve lose weight (a
    // reflection), ranges below keep it unless absurdly far (a gross error),
    // so the curve settles on the direct path even inside a long burst.
    constexpr int kIterations = 4;
    for (int iteration = 0; iteration < kIterations; ++iteration) {
      std::vector<double> magnitudes;
      for (std::size_t i = 0; i < m; ++i) {
        fits[i] = fit_around(points, weight, i);
        if (fits[i].ok) {
          residual[i] = points[i].range - fits[i].value;
          magnitudes.push_back(std::abs(residual[i]));
        }
      }
      scale = std::max(sigma, 1.4826 * median(magnitudes));
      for (std::size_t i = 0; i < m; ++i) {
        if (!fits[i].ok) {
          continue;
        }
        const double e = residual[i] / scale;
        if (e > 0.0) {
          weight[i] = e > 3.0 ? 0.0 : 1.0 / (1.0 + (e / 1.5) * (e / 1.5));
        } else {
          weight[i] = e < -10.0 ? 0.0 : 1.0;
        }
      }
    }
    const double limit = std::max(options.multipath_sigmas * scale, options.multipath_min_m);
    for (std::size_t i = 0; i < m; ++i) {
      const Point& p = points[i];
      const LocalFit& fit = fits[i];
      // Where the drive turns back (a crane's trolley at the wall) the range
      // has a kink that no local quadratic follows; a range is flagged only if
      // it is also above the lines continued from either side.
      bool above = fit.ok && fit.support >= 4 && residual[i] > limit;
      for (int side : {-1, 1}) {
        if (!above) {
          break;
        }
        const LocalFit one_side = fit_around(points, weight, i, side);
        above = !one_side.ok || p.range - one_side.value > limit;
      }
      if (above) {
        result.multipath[static_cast<std::size_t>(p.drive_index)] = 1;
        ++multipath_count[static_cast<std::size_t>(worker)];
      }
      if (!result.polled_within_cycle || !fit.ok) {
        continue;
      }
      const double dt =
          at_file_resolution(cycle_time[static_cast<std::size_t>(p.drive_index)]) - p.time;
      if (std::abs(dt) > 1e-6) {
        result.aligned_range_m[static_cast<std::size_t>(p.drive_index)] = p.range + fit.delta(dt);
        ++aligned_count[static_cast<std::size_t>(worker)];
      }
    }
  };
  WorkerPool pool(static_cast<int>(multipath_count.size()));
  std::atomic<std::size_t> next{0};
  pool.run(pool.size(), [&](int worker, int /*begin*/, int /*end*/) {
    for (std::size_t j = next++; j < longest_first.size(); j = next++) {
      filter_one(series[longest_first[j]], worker);
    }
  });
  for (std::size_t w = 0; w < multipath_count.size(); ++w) {
    result.multipath_count += multipath_count[w];
    result.aligned_count += aligned_count[w];
  }
  return result;
}

}  // namespace lprcal::internal

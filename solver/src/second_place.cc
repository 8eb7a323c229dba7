#include "second_place.h"

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <cstdio>

#include "ambiguity.h"
#include "block_system.h"
#include "lprcal/error.h"
#include "uncertainty.h"

namespace lprcal::internal {

namespace {

double slant_range(const Vec2& point, const Anchor& a) {
  return std::sqrt((point - a.point).squaredNorm() + a.dz * a.dz);
}

// Fewer rejected ranges than this are the odd gross error and a burst's tail.
constexpr int kMinRanges = 12;
// A second place is a point most of the rejected ranges agree on: the rest
// are the first place's own reflections and gross errors.
constexpr double kMinAgreeingShare = 0.5;
// Reflections only lengthen: of the ranges from a second place, seen from a
// drive around both, a good share are shorter than the first place allows.
// A long burst has none beyond the residual test's limit.
constexpr double kMinShorterShare = 0.2;
// A reflection is seen from where its reflector sends it: over the solver
// filter's tests the widest sector of one that switched once was 83 degrees
// (the kinked straight path's transponder 7), a burst's 77; a wall
// transponder moved away from the hall's drive was seen over 163.
constexpr double kMinOneSidedSpan = 2.0 * M_PI / 3.0;
// Ranges out of order in time, against those of the place seen less: a
// burst inside the drive has all of them out of order; the hall's moved
// wall transponder 2 of 516.
constexpr double kMaxOutOfPlaceShare = 0.05;

// Only a located row can turn out to be at two places: a known one stops the
// solve instead (check_known_at_one_place), an ambiguous one's second place
// is its mirror image.
bool may_be_conflicting(TransponderStatus status) {
  return status == TransponderStatus::kOk || status == TransponderStatus::kPoor;
}

// Angle (radians) of the smallest sector about `centre` that holds every anchor.
double angular_span(const std::vector<Anchor>& anchors, const Vec2& centre) {
  std::vector<double> angles;
  for (const Anchor& a : anchors) {
    const Vec2 d = a.point - centre;
    angles.push_back(std::atan2(d.y(), d.x()));
  }
  if (angles.size() < 2) {
    return 0.0;
  }
  std::sort(angles.begin(), angles.end());
  double widest_gap = angles.front() + 2.0 * M_PI - angles.back();
  for (std::size_t i = 1; i < angles.size(); ++i) {
    widest_gap = std::max(widest_gap, angles[i] - angles[i - 1]);
  }
  return 2.0 * M_PI - widest_gap;
}

// The fewest ranges out of place if the transponder stood at one place up to
// some instant and at the other after it (either order), over the ranges
// that fit exactly one of the two, in time order; and how many fit each.
struct ChangeOfPlace {
  int out_of_place = 0;
  int only_first = 0;
  int only_second = 0;
};
ChangeOfPlace change_of_place(const std::vector<Anchor>& ranges, const Vec2& first,
                              const Vec2& second, double limit_m) {
  std::vector<int> labels;  // +1 only the first place, -1 only the second
  for (const Anchor& a : ranges) {
    const bool at_first = std::abs(slant_range(first, a) - a.range_m) <= limit_m;
    const bool at_second = std::abs(slant_range(second, a) - a.range_m) <= limit_m;
    if (at_first != at_second) {
      labels.push_back(at_first ? 1 : -1);
    }
  }
  ChangeOfPlace change;
  for (const int label : labels) {
    (label > 0 ? change.only_first : change.only_second) += 1;
  }
  // Split before index k: first-then-second counts the second's before k and
  // the first's from k; second-then-first the other way round.
  int second_before = 0;
  int first_before = 0;
  change.out_of_place = std::min(change.only_first, change.only_second);
  for (std::size_t k = 0; k <= labels.size(); ++k) {
    const int first_after = change.only_first - first_before;
    const int second_after = change.only_second - second_before;
    change.out_of_place =
        std::min({change.out_of_place, second_before + first_after, first_before + second_after});
    if (k < labels.size()) {
      (labels[k] > 0 ? first_before : second_before) += 1;
    }
  }
  return change;
}

}  // namespace

SecondPlace find_second_place(const TransponderRanges& ranges, const Vec2& first, double sigma_m,
                              double limit_m, double tolerance_m) {
  SecondPlace place;
  std::vector<Anchor> rejected_anchors;
  for (std::size_t i = 0; i < ranges.anchors.size(); ++i) {
    if (ranges.rejected[i] != 0) {
      rejected_anchors.push_back(ranges.anchors[i]);
    }
  }
  if (static_cast<int>(rejected_anchors.size()) < kMinRanges) {
    return place;
  }
  const RobustLoss loss{Loss::kCauchy, sigma_m};
  const LocatedPoint located = locate_point(rejected_anchors, loss);
  if (!located.ok || !located.best.point.allFinite()) {
    return place;
  }
  const Vec2 second = located.best.point;
  place.point = second;
  Mat2 information = Mat2::Zero();
  std::vector<Anchor> agreeing;
  for (const Anchor& a : rejected_anchors) {
    const double at_second = slant_range(second, a);
    if (std::abs(at_second - a.range_m) > limit_m) {
      continue;
    }
    agreeing.push_back(a);
    place.shorter += a.range_m < slant_range(first, a) - limit_m ? 1 : 0;
    const Vec2 u = (second - a.point) / std::max(at_second, 1e-9);
    information += u * u.transpose();
  }
  place.ranges = static_cast<int>(agreeing.size());
  if (place.ranges < kMinRanges ||
      place.ranges < kMinAgreeingShare * static_cast<double>(rejected_anchors.size()) ||
      std::abs(information.determinant()) < 1e-12) {
    return place;
  }
  // As well located as an ok transponder, and on one side of its ranges: a
  // second place that is one of two mirror images is no place.
  place.radius95_m = error_radius(sigma_m * sigma_m * information.inverse(), 0.95);
  const double mirror_chi_square =
      2.0 * (located.mirror_cost - located.best.cost) / (sigma_m * sigma_m);
  if (place.radius95_m > tolerance_m || mirror_chi_square <= kMirrorChiSquare ||
      (second - first).norm() <= limit_m) {
    return place;
  }
  if (place.shorter >= kMinShorterShare * static_cast<double>(place.ranges)) {
    place.found = true;
    return place;
  }
  // All longer: a move away from the whole drive, or an image source behind
  // a wall. Only a move switches once and for all.
  place.span_rad = angular_span(agreeing, second);
  const ChangeOfPlace change = change_of_place(ranges.anchors, first, second, limit_m);
  place.out_of_place = change.out_of_place;
  const int fewer = std::min(change.only_first, change.only_second);
  place.found = place.span_rad >= kMinOneSidedSpan && fewer >= kMinRanges &&
                change.out_of_place <= kMaxOutOfPlaceShare * static_cast<double>(fewer);
  return place;
}

std::vector<TransponderRanges> ranges_by_transponder(const Problem& problem, const State& state,
                                                     const std::vector<char>& allowed) {
  std::vector<std::vector<int>> observations(static_cast<std::size_t>(problem.num_transponders()));
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (state.position_active[k] == 0) {
      continue;
    }
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      if (problem.multipath[o] == 0) {
        observations[static_cast<std::size_t>(problem.obs[o].transponder)].push_back(o);
      }
    }
  }
  std::vector<TransponderRanges> ranges(observations.size());
  for (std::size_t t = 0; t < observations.size(); ++t) {
    ranges[t].anchors = anchors_from_positions(problem, state, observations[t]);
    for (const int o : observations[t]) {
      ranges[t].rejected.push_back(allowed[o] == 0 ? 1 : 0);
    }
  }
  return ranges;
}

std::vector<SecondPlace> find_second_places(const std::vector<TransponderRanges>& ranges,
                                            const std::vector<Vec2>& solved, const Site& site,
                                            double limit_m, const Survey& survey, int threads) {
  std::vector<SecondPlace> places(ranges.size());
  const int count = static_cast<int>(std::min(ranges.size(), survey.transponders.size()));
  // Each transponder alone, from its own ranges: split over the threads.
  WorkerPool pool(thread_count(threads, count));
  pool.run(count, [&](int /*worker*/, int first, int last) {
    for (int t = first; t < last; ++t) {
      if (may_be_conflicting(survey.transponders[t].status)) {
        places[t] =
            find_second_place(ranges[t], solved[t], site.range_sigma_m, limit_m, site.tolerance_m);
      }
    }
  });
  return places;
}

void check_known_at_one_place(const std::vector<TransponderRanges>& ranges,
                              const std::vector<Vec2>& known_place,
                              const std::vector<char>& fully_known, const std::vector<int>& ids,
                              const Site& site, double limit_m) {
  for (std::size_t t = 0; t < ranges.size(); ++t) {
    if (fully_known[t] == 0) {
      continue;
    }
    const SecondPlace place =
        find_second_place(ranges[t], known_place[t], site.range_sigma_m, limit_m, site.tolerance_m);
    if (!place.found) {
      continue;
    }
    const TransponderSpec* spec = site.find(ids[t]);
    char detail[320];
    std::snprintf(detail, sizeof detail,
                  "transponder %d: %d of its ranges agree on a second place (%.3f, %.3f), %.3f m "
                  "from its known one: it was moved during the drive, or its id swapped with "
                  "another's",
                  ids[t], place.ranges, place.point.x(), place.point.y(),
                  (place.point - known_place[t]).norm());
    throw InputError(site.source.empty() ? "site" : site.source,
                     spec != nullptr ? spec->source_line : 0, "transponder.x_m", detail);
  }
}

int mark_conflicting(const std::vector<SecondPlace>& places, Survey* survey) {
  int marked = 0;
  for (std::size_t t = 0; t < places.size() && t < survey->transponders.size(); ++t) {
    TransponderResult& row = survey->transponders[t];
    if (!places[t].found || !may_be_conflicting(row.status)) {
      continue;
    }
    row.status = TransponderStatus::kConflicting;
    row.x_alt_m = places[t].point.x();
    row.y_alt_m = places[t].point.y();
    ++marked;
  }
  if (marked > 0) {
    recount_statuses(survey);
  }
  return marked;
}

}  // namespace lprcal::internal

// Tests of the drive simulator: determinism, the layout of each site kind and the statistics
// of the error sources, all checked against the truth the simulator returns.

#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <map>
#include <ostream>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "lprcal/io.h"
#include "lprcal/simulate.h"

namespace lprcal {
namespace {

// Ranges within this of the truth are plain noise: well beyond 6 sigma of the default 3 cm
// and below the smallest multipath bias of 0.3 m.
constexpr double kCleanLimit = 0.25;

bool same_bits(double a, double b) {
  return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b);
}

void expect_identical(const Simulation& a, const Simulation& b) {
  EXPECT_EQ(a.site.name, b.site.name);
  ASSERT_EQ(a.site.transponders.size(), b.site.transponders.size());
  for (std::size_t i = 0; i < a.site.transponders.size(); ++i) {
    const auto& ta = a.site.transponders[i];
    const auto& tb = b.site.transponders[i];
    EXPECT_EQ(ta.id, tb.id);
    EXPECT_EQ(ta.x_m, tb.x_m);
    EXPECT_EQ(ta.y_m, tb.y_m);
    EXPECT_EQ(ta.height_m, tb.height_m);
  }
  ASSERT_EQ(a.truth.size(), b.truth.size());
  for (std::size_t i = 0; i < a.truth.size(); ++i) {
    EXPECT_EQ(a.truth[i].key, b.truth[i].key);
    EXPECT_TRUE(same_bits(a.truth[i].x_m, b.truth[i].x_m));
    EXPECT_TRUE(same_bits(a.truth[i].y_m, b.truth[i].y_m));
  }
  ASSERT_EQ(a.truth_trajectory.size(), b.truth_trajectory.size());
  for (std::size_t i = 0; i < a.truth_trajectory.size(); ++i) {
    EXPECT_EQ(a.truth_trajectory[i].key, b.truth_trajectory[i].key);
    EXPECT_TRUE(same_bits(a.truth_trajectory[i].time_s, b.truth_trajectory[i].time_s));
    EXPECT_TRUE(same_bits(a.truth_trajectory[i].x_m, b.truth_trajectory[i].x_m));
    EXPECT_TRUE(same_bits(a.truth_trajectory[i].y_m, b.truth_trajectory[i].y_m));
  }
  ASSERT_EQ(a.drive.ranges.size(), b.drive.ranges.size());
  for (std::size_t i = 0; i < a.drive.ranges.size(); ++i) {
    const auto& ra = a.drive.ranges[i];
    const auto& rb = b.drive.ranges[i];
    ASSERT_EQ(ra.cycle, rb.cycle) << "range " << i;
    ASSERT_EQ(ra.transponder, rb.transponder) << "range " << i;
    ASSERT_TRUE(same_bits(ra.range_m, rb.range_m)) << "range " << i;
    ASSERT_TRUE(same_bits(ra.time_s, rb.time_s)) << "range " << i;
    ASSERT_TRUE(same_bits(ra.level_db, rb.level_db)) << "range " << i;
    ASSERT_EQ(ra.error_code, rb.error_code) << "range " << i;
  }
}

// True slant distance of each emitted range, from the truth and the site heights.
std::vector<double> true_distances(const Simulation& sim) {
  std::map<long long, const TruePosition*> transponders;
  for (const auto& t : sim.truth) {
    transponders[t.key] = &t;
  }
  std::map<long long, const TruePosition*> antenna;
  for (const auto& b : sim.truth_trajectory) {
    antenna[b.key] = &b;
  }
  std::vector<double> out;
  out.reserve(sim.drive.ranges.size());
  for (const auto& r : sim.drive.ranges) {
    const TruePosition* t = transponders.at(r.transponder);
    const TruePosition* b = antenna.at(r.cycle);
    const double dx = t->x_m - b->x_m;
    const double dy = t->y_m - b->y_m;
    const double dh = sim.site.antenna_height_m - sim.site.height_of(r.transponder);
    out.push_back(std::sqrt(dx * dx + dy * dy + dh * dh));
  }
  return out;
}

double distance(const TruePosition& a, const TruePosition& b) {
  return std::hypot(a.x_m - b.x_m, a.y_m - b.y_m);
}

Simulation run(SiteKind kind, std::uint64_t seed = 1) {
  SimulationOptions options;
  options.kind = kind;
  options.seed = seed;
  return simulate(options);
}

TEST(SimulateDeterminism, SameOptionsGiveIdenticalOutput) {
  for (SiteKind kind : {SiteKind::kHall, SiteKind::kLoop, SiteKind::kSeed, SiteKind::kStraight}) {
    SCOPED_TRACE(to_string(kind));
    expect_identical(run(kind, 42), run(kind, 42));
  }
}

TEST(SimulateDeterminism, DifferentSeedsDiffer) {
  const Simulation a = run(SiteKind::kSeed, 1);
  const Simulation b = run(SiteKind::kSeed, 2);
  ASSERT_EQ(a.truth.size(), b.truth.size());
  int same_positions = 0;
  for (std::size_t i = 0; i < a.truth.size(); ++i) {
    if (a.truth[i].x_m == b.truth[i].x_m && a.truth[i].y_m == b.truth[i].y_m) {
      ++same_positions;
    }
  }
  EXPECT_EQ(same_positions, 0);
  EXPECT_NE(a.site.name, b.site.name);
  const std::size_t n = std::min(a.drive.ranges.size(), b.drive.ranges.size());
  int same_ranges = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (a.drive.ranges[i].range_m == b.drive.ranges[i].range_m) {
      ++same_ranges;
    }
  }
  EXPECT_LT(same_ranges, static_cast<int>(n / 100));
}

TEST(SimulateDeterminism, DifferentKindsWithTheSameSeedDiffer) {
  const Simulation hall = run(SiteKind::kHall, 5);
  const Simulation loop = run(SiteKind::kLoop, 5);
  EXPECT_NE(hall.truth.front().x_m, loop.truth.front().x_m);
}

// Noise options must not move the site: the geometry of a seed stays comparable.
TEST(SimulateDeterminism, NoiseOptionsKeepTheGeometry) {
  SimulationOptions options;
  options.kind = SiteKind::kLoop;
  options.seed = 9;
  const Simulation base = simulate(options);
  options.range_sigma_m = 0.1;
  options.multipath_fraction = 0.2;
  options.gross_outlier_probability = 0.01;
  const Simulation noisier = simulate(options);
  ASSERT_EQ(base.truth.size(), noisier.truth.size());
  for (std::size_t i = 0; i < base.truth.size(); ++i) {
    EXPECT_EQ(base.truth[i].x_m, noisier.truth[i].x_m);
    EXPECT_EQ(base.truth[i].y_m, noisier.truth[i].y_m);
  }
  ASSERT_EQ(base.truth_trajectory.size(), noisier.truth_trajectory.size());
  EXPECT_EQ(base.truth_trajectory.back().x_m, noisier.truth_trajectory.back().x_m);
  EXPECT_EQ(base.drive.ranges.size(), noisier.drive.ranges.size());
}

// The simulator rounds to the resolution of the formats, so what it writes reads back the same.
TEST(SimulateRoundTrip, DriveSiteAndTruthSurviveTheFiles) {
  const Simulation s = run(SiteKind::kSeed, 11);
  const Drive drive = parse_drive_csv(format_drive_csv(s.drive), "drive.csv");
  EXPECT_EQ(drive.has_time, s.drive.has_time);
  EXPECT_EQ(drive.has_level, s.drive.has_level);
  EXPECT_EQ(drive.has_error_code, s.drive.has_error_code);
  ASSERT_EQ(drive.ranges.size(), s.drive.ranges.size());
  for (std::size_t i = 0; i < drive.ranges.size(); ++i) {
    const RangeMeasurement& read = drive.ranges[i];
    const RangeMeasurement& made = s.drive.ranges[i];
    ASSERT_EQ(read.cycle, made.cycle) << "range " << i;
    ASSERT_EQ(read.transponder, made.transponder) << "range " << i;
    ASSERT_EQ(read.range_m, made.range_m) << "range " << i;
    ASSERT_EQ(read.time_s, made.time_s) << "range " << i;
    ASSERT_EQ(read.level_db, made.level_db) << "range " << i;
    ASSERT_EQ(read.error_code, made.error_code) << "range " << i;
  }

  const Site site = parse_site_toml(format_site_toml(s.site), "site.toml");
  EXPECT_EQ(site.name, s.site.name);
  EXPECT_EQ(site.antenna_height_m, s.site.antenna_height_m);
  EXPECT_EQ(site.transponder_height_m, s.site.transponder_height_m);
  EXPECT_EQ(site.range_sigma_m, s.site.range_sigma_m);
  ASSERT_EQ(site.transponders.size(), s.site.transponders.size());
  for (std::size_t i = 0; i < site.transponders.size(); ++i) {
    EXPECT_EQ(site.transponders[i].id, s.site.transponders[i].id);
    EXPECT_EQ(site.transponders[i].x_m, s.site.transponders[i].x_m);
    EXPECT_EQ(site.transponders[i].y_m, s.site.transponders[i].y_m);
    EXPECT_EQ(site.transponders[i].height_m, s.site.transponders[i].height_m);
  }

  const std::string path = ::testing::TempDir() + "simulate_truth_round_trip.csv";
  write_file_atomic(path, format_truth_csv(s.truth));
  const std::vector<TruePosition> truth = read_truth_csv(path);
  std::remove(path.c_str());
  ASSERT_EQ(truth.size(), s.truth.size());
  for (std::size_t i = 0; i < truth.size(); ++i) {
    EXPECT_EQ(truth[i].key, s.truth[i].key);
    EXPECT_EQ(truth[i].x_m, s.truth[i].x_m);
    EXPECT_EQ(truth[i].y_m, s.truth[i].y_m);
  }
}

struct KindExpectation {
  SiteKind kind;
  int transponders;
  int min_cycles;
  int max_cycles;
  int min_ranges_per_transponder;
  double antenna_height_m;
  double transponder_height_m;
};

void PrintTo(const KindExpectation& expectation, std::ostream* os) {
  *os << to_string(expectation.kind);
}

const KindExpectation kExpectations[] = {
    {SiteKind::kHall, 22, 3500, 4500, 30, 17.5, 11.0},
    {SiteKind::kLoop, 30, 5000, 6000, 30, 3.0, 5.0},
    {SiteKind::kSeed, 20, 540, 540, 15, 2.5, 4.0},
    {SiteKind::kStraight, 16, 2500, 3500, 30, 15.0, 12.0},
};

class SimulateKind : public ::testing::TestWithParam<KindExpectation> {
 protected:
  // One simulation per kind for all tests of the suite.
  static const Simulation& sim() {
    static std::map<SiteKind, Simulation> cache;
    const SiteKind kind = GetParam().kind;
    auto it = cache.find(kind);
    if (it == cache.end()) {
      it = cache.emplace(kind, run(kind, 3)).first;
    }
    return it->second;
  }
};

TEST_P(SimulateKind, SiteDescription) {
  const KindExpectation& expect = GetParam();
  const Site& site = sim().site;
  EXPECT_EQ(site.name, std::string("simulated ") + to_string(expect.kind) + ", seed 3");
  EXPECT_EQ(site.source, "");
  EXPECT_EQ(site.antenna_height_m, expect.antenna_height_m);
  EXPECT_EQ(site.transponder_height_m, expect.transponder_height_m);
  EXPECT_EQ(site.tolerance_m, 0.15);
  EXPECT_EQ(site.range_sigma_m, SimulationOptions{}.range_sigma_m);
  // Listed transponders carry a known coordinate or their own height, nothing else.
  int own_heights = 0;
  for (std::size_t i = 0; i < site.transponders.size(); ++i) {
    const TransponderSpec& t = site.transponders[i];
    EXPECT_TRUE(t.x_m || t.y_m || t.height_m) << "id " << t.id;
    if (t.height_m) {
      EXPECT_NE(*t.height_m, site.transponder_height_m) << "id " << t.id;
      EXPECT_NEAR(*t.height_m, site.transponder_height_m, 1.5) << "id " << t.id;
      ++own_heights;
    }
    if (i > 0) {
      EXPECT_LT(site.transponders[i - 1].id, t.id);
    }
  }
  EXPECT_GE(own_heights, 2);
}

TEST_P(SimulateKind, TransponderIdsArePermutedNotSpatial) {
  const auto& truth = sim().truth;
  ASSERT_EQ(static_cast<int>(truth.size()), GetParam().transponders);
  for (std::size_t i = 0; i < truth.size(); ++i) {
    EXPECT_EQ(truth[i].key, static_cast<long long>(i + 1));
    EXPECT_TRUE(std::isnan(truth[i].time_s));
  }
  // Laid out in order, id neighbours would be spatial neighbours; shuffled, they are as far
  // apart as any two transponders.
  double neighbours = 0.0;
  for (std::size_t i = 1; i < truth.size(); ++i) {
    neighbours += distance(truth[i - 1], truth[i]);
  }
  neighbours /= static_cast<double>(truth.size() - 1);
  double any = 0.0;
  int pairs = 0;
  for (std::size_t i = 0; i < truth.size(); ++i) {
    for (std::size_t j = i + 1; j < truth.size(); ++j) {
      any += distance(truth[i], truth[j]);
      ++pairs;
    }
  }
  any /= pairs;
  EXPECT_GT(neighbours, 0.5 * any);
}

TEST_P(SimulateKind, CyclesAreConsecutiveAndRegular) {
  const auto& trajectory = sim().truth_trajectory;
  const int cycles = static_cast<int>(trajectory.size());
  EXPECT_GE(cycles, GetParam().min_cycles);
  EXPECT_LE(cycles, GetParam().max_cycles);
  // time = cycle / rate with at most 1 ms jitter (plus 0.1 ms rounding).
  const double period = trajectory.back().time_s / static_cast<double>(trajectory.back().key);
  for (int k = 0; k < cycles; ++k) {
    EXPECT_EQ(trajectory[static_cast<std::size_t>(k)].key, k + 1);
    EXPECT_NEAR(trajectory[static_cast<std::size_t>(k)].time_s, (k + 1) * period, 0.0025)
        << "cycle " << k + 1;
  }
  // The antenna moves smoothly: no jump larger than a few periods' worth of travel.
  double longest_step = 0.0;
  for (int k = 1; k < cycles; ++k) {
    longest_step = std::max(longest_step, distance(trajectory[static_cast<std::size_t>(k - 1)],
                                                   trajectory[static_cast<std::size_t>(k)]));
  }
  EXPECT_LT(longest_step, 2.0);
}

TEST_P(SimulateKind, RangesAreWellFormedAndSorted) {
  const Simulation& s = sim();
  const Drive& drive = s.drive;
  EXPECT_EQ(drive.source, "");
  EXPECT_TRUE(drive.has_time);
  EXPECT_TRUE(drive.has_level);
  EXPECT_TRUE(drive.has_error_code);
  ASSERT_FALSE(drive.ranges.empty());
  const std::set<int> codes = {0, 1, 2, 4, 5};
  for (std::size_t i = 0; i < drive.ranges.size(); ++i) {
    const RangeMeasurement& r = drive.ranges[i];
    ASSERT_GE(r.cycle, 1);
    ASSERT_LE(r.cycle, static_cast<std::int64_t>(s.truth_trajectory.size()));
    ASSERT_GE(r.transponder, 1);
    ASSERT_LE(r.transponder, static_cast<int>(s.truth.size()));
    EXPECT_GE(r.range_m, 0.1);
    // Exactly representable in the 0.1 mm of the drive format.
    EXPECT_EQ(std::round(r.range_m * 1e4) / 1e4, r.range_m);
    EXPECT_EQ(r.time_s, s.truth_trajectory[static_cast<std::size_t>(r.cycle - 1)].time_s);
    EXPECT_TRUE(std::isfinite(r.level_db));
    EXPECT_LT(r.level_db, 0.0);
    EXPECT_TRUE(codes.count(r.error_code)) << r.error_code;
    EXPECT_EQ(r.source_line, 0);
    if (i > 0) {
      const RangeMeasurement& p = drive.ranges[i - 1];
      ASSERT_TRUE(p.cycle < r.cycle || (p.cycle == r.cycle && p.transponder < r.transponder))
          << "range " << i << " out of order";
    }
  }
}

TEST_P(SimulateKind, AnsweringTranspondersPerCycle) {
  const Simulation& s = sim();
  const SimulationOptions options;
  std::map<std::int64_t, int> per_cycle;
  for (const auto& r : s.drive.ranges) {
    ++per_cycle[r.cycle];
  }
  for (const auto& [cycle, count] : per_cycle) {
    EXPECT_LE(count, options.max_visible) << "cycle " << cycle;
  }
  const double mean =
      static_cast<double>(s.drive.ranges.size()) / static_cast<double>(s.truth_trajectory.size());
  EXPECT_GE(mean, 5.0);
  EXPECT_LE(mean, 8.0);
}

TEST_P(SimulateKind, RangesOnlyWithinMaxRange) {
  const std::vector<double> d = true_distances(sim());
  EXPECT_LE(*std::max_element(d.begin(), d.end()), SimulationOptions{}.max_range_m);
  // The range limit is actually used, not just trivially met.
  EXPECT_GT(*std::max_element(d.begin(), d.end()), 0.8 * SimulationOptions{}.max_range_m);
}

TEST_P(SimulateKind, NoiseAndMultipathStatistics) {
  const Simulation& s = sim();
  const SimulationOptions options;
  const std::vector<double> d = true_distances(s);
  double sum = 0.0;
  double sum_squares = 0.0;
  int clean = 0;
  int multipath = 0;
  int flagged = 0;
  for (std::size_t i = 0; i < d.size(); ++i) {
    const RangeMeasurement& r = s.drive.ranges[i];
    if (r.error_code != 0) {
      ++flagged;
      continue;
    }
    const double error = r.range_m - d[i];
    if (std::abs(error) < kCleanLimit) {
      sum += error;
      sum_squares += error * error;
      ++clean;
    } else if (error > kCleanLimit && error < options.multipath_max_m + kCleanLimit) {
      ++multipath;
    }
  }
  ASSERT_GT(clean, 1000);
  const double mean = sum / clean;
  const double sigma = std::sqrt(sum_squares / clean - mean * mean);
  EXPECT_NEAR(sigma, options.range_sigma_m, 0.2 * options.range_sigma_m);
  EXPECT_LT(std::abs(mean), 0.15 * options.range_sigma_m);
  const double total = static_cast<double>(d.size());
  EXPECT_GE(multipath / total, 0.04);
  EXPECT_LE(multipath / total, 0.06);
  EXPECT_LT(flagged / total, 0.01);
}

TEST_P(SimulateKind, EveryTransponderIsSeenOften) {
  std::map<int, int> per_transponder;
  for (const auto& r : sim().drive.ranges) {
    ++per_transponder[r.transponder];
  }
  ASSERT_EQ(static_cast<int>(per_transponder.size()), GetParam().transponders);
  for (const auto& [id, count] : per_transponder) {
    EXPECT_GE(count, GetParam().min_ranges_per_transponder) << "transponder " << id;
  }
}

struct KnownTriple {
  const TransponderSpec* full = nullptr;
  std::vector<const TransponderSpec*> x_only;
  std::vector<const TransponderSpec*> y_only;
};

KnownTriple known_coordinates(const Site& site) {
  KnownTriple known;
  for (const auto& t : site.transponders) {
    if (t.x_m && t.y_m) {
      EXPECT_EQ(known.full, nullptr) << "second fully known transponder " << t.id;
      known.full = &t;
    } else if (t.x_m) {
      known.x_only.push_back(&t);
    } else if (t.y_m) {
      known.y_only.push_back(&t);
    }
  }
  return known;
}

// Far apart (at least 40 % of the site's diameter) and not on one line.
void expect_well_spread(const std::vector<TruePosition>& truth, const TruePosition& a,
                        const TruePosition& b, const TruePosition& c) {
  double diameter = 0.0;
  for (const auto& p : truth) {
    for (const auto& q : truth) {
      diameter = std::max(diameter, distance(p, q));
    }
  }
  const double ab = distance(a, b);
  const double ac = distance(a, c);
  const double bc = distance(b, c);
  EXPECT_GE(std::min({ab, ac, bc}), 0.4 * diameter);
  const double twice_area =
      std::abs((b.x_m - a.x_m) * (c.y_m - a.y_m) - (b.y_m - a.y_m) * (c.x_m - a.x_m));
  const double longest = std::max({ab, ac, bc});
  EXPECT_GE(twice_area / (longest * longest), 0.05) << "known transponders nearly collinear";
}

// A fully, B by x, C by y: fixes rotation and mirror image, as the solver requires.
TEST_P(SimulateKind, KnownCoordinatesFixTheFrame) {
  const Simulation& s = sim();
  const KnownTriple known = known_coordinates(s.site);
  ASSERT_NE(known.full, nullptr);
  ASSERT_EQ(known.x_only.size(), 1u);
  ASSERT_EQ(known.y_only.size(), 1u);
  const TruePosition& a = s.truth[static_cast<std::size_t>(known.full->id - 1)];
  const TruePosition& b = s.truth[static_cast<std::size_t>(known.x_only[0]->id - 1)];
  const TruePosition& c = s.truth[static_cast<std::size_t>(known.y_only[0]->id - 1)];
  EXPECT_EQ(*known.full->x_m, a.x_m);
  EXPECT_EQ(*known.full->y_m, a.y_m);
  EXPECT_EQ(*known.x_only[0]->x_m, b.x_m);
  EXPECT_EQ(*known.y_only[0]->y_m, c.y_m);
  expect_well_spread(s.truth, a, b, c);
  // Known x at nearly the same x as A (or y at the same y) would leave a mirror image open.
  EXPECT_GT(std::abs(b.x_m - a.x_m), 10.0);
  EXPECT_GT(std::abs(c.y_m - a.y_m), 10.0);
  // ... and the other offset is the lever that fixes the rotation.
  EXPECT_GT(std::abs(b.y_m - a.y_m), 10.0);
  EXPECT_GT(std::abs(c.x_m - a.x_m), 10.0);
}

TEST_P(SimulateKind, PlacedInsideTheSiteSquare) {
  const Simulation& s = sim();
  for (const auto& t : s.truth) {
    EXPECT_GE(t.x_m, 0.0);
    EXPECT_LE(t.x_m, 1000.0);
    EXPECT_GE(t.y_m, 0.0);
    EXPECT_LE(t.y_m, 1000.0);
  }
  for (const auto& b : s.truth_trajectory) {
    ASSERT_GE(b.x_m, 0.0);
    ASSERT_LE(b.x_m, 1000.0);
    ASSERT_GE(b.y_m, 0.0);
    ASSERT_LE(b.y_m, 1000.0);
  }
}

INSTANTIATE_TEST_SUITE_P(Simulate, SimulateKind, ::testing::ValuesIn(kExpectations),
                         [](const ::testing::TestParamInfo<KindExpectation>& kind_info) {
                           return std::string(to_string(kind_info.param.kind));
                         });

// Orientation of the principal axis of a point set, in radians modulo pi.
double principal_axis(const std::vector<TruePosition>& points) {
  double mx = 0.0;
  double my = 0.0;
  for (const auto& p : points) {
    mx += p.x_m;
    my += p.y_m;
  }
  mx /= static_cast<double>(points.size());
  my /= static_cast<double>(points.size());
  double sxx = 0.0;
  double syy = 0.0;
  double sxy = 0.0;
  for (const auto& p : points) {
    sxx += (p.x_m - mx) * (p.x_m - mx);
    syy += (p.y_m - my) * (p.y_m - my);
    sxy += (p.x_m - mx) * (p.y_m - my);
  }
  return 0.5 * std::atan2(2.0 * sxy, sxx - syy);
}

TEST(SimulateFrame, OrientationIsRandomPerSeed) {
  std::vector<double> angles;
  for (std::uint64_t seed : {1, 2, 3, 4}) {
    angles.push_back(principal_axis(run(SiteKind::kHall, seed).truth));
  }
  std::sort(angles.begin(), angles.end());
  EXPECT_GT(angles.back() - angles.front(), 0.2);
  // The long bay never ends up exactly on an axis in all of them.
  int axis_aligned = 0;
  for (double angle : angles) {
    if (std::abs(std::remainder(angle, 3.14159265358979 / 2)) < 1e-3) {
      ++axis_aligned;
    }
  }
  EXPECT_LT(axis_aligned, 2);
}

TEST(SimulateFrame, StraightTrackIsALine) {
  const Simulation s = run(SiteKind::kStraight, 4);
  const auto& path = s.truth_trajectory;
  const TruePosition& start = path.front();
  // The far end: the point farthest from the start.
  const TruePosition* far = &start;
  for (const auto& p : path) {
    if (distance(p, start) > distance(*far, start)) {
      far = &p;
    }
  }
  EXPECT_NEAR(distance(*far, start), 300.0, 1.0);
  const double length = distance(*far, start);
  for (const auto& p : path) {
    const double offset = ((far->x_m - start.x_m) * (p.y_m - start.y_m) -
                           (far->y_m - start.y_m) * (p.x_m - start.x_m)) /
                          length;
    ASSERT_LT(std::abs(offset), 1e-3) << "cycle " << p.key;
  }
  EXPECT_LT(distance(path.back(), start), 1.0) << "drives back to the start";
}

// What the large sites' tests check of a drive: how often each transponder is
// ranged, and the largest distance between two transponders ranged in one cycle.
struct Locality {
  std::map<int, int> ranges_of;
  double widest_cycle_m = 0.0;
};

Locality locality_of(const Simulation& s) {
  std::map<long long, TruePosition> transponder;
  for (const TruePosition& t : s.truth) {
    transponder[t.key] = t;
  }
  Locality locality;
  std::size_t first = 0;
  for (std::size_t i = 1; i <= s.drive.ranges.size(); ++i) {
    if (i < s.drive.ranges.size() && s.drive.ranges[i].cycle == s.drive.ranges[first].cycle) {
      continue;
    }
    for (std::size_t a = first; a < i; ++a) {
      ++locality.ranges_of[s.drive.ranges[a].transponder];
      for (std::size_t b = a + 1; b < i; ++b) {
        locality.widest_cycle_m = std::max(locality.widest_cycle_m,
                                           distance(transponder.at(s.drive.ranges[a].transponder),
                                                    transponder.at(s.drive.ranges[b].transponder)));
      }
    }
    first = i;
  }
  return locality;
}

// A large site's drive: no cycle ranges two transponders farther apart than
// twice the range limit, and every transponder is ranged at least `min_ranges` times.
void expect_local_and_every_transponder_ranged(const Simulation& s, int min_ranges) {
  const Locality locality = locality_of(s);
  EXPECT_LE(locality.widest_cycle_m, 2.0 * SimulationOptions{}.max_range_m);
  EXPECT_EQ(locality.ranges_of.size(), s.truth.size()) << "every transponder is ranged";
  for (const auto& [id, count] : locality.ranges_of) {
    EXPECT_GE(count, min_ranges) << "transponder " << id;
  }
}

// The speed benchmark's large site: its size, and that it is a port, not one big yard: a cycle
// ranges only transponders near the antenna, so distant transponders never share a cycle.
TEST(SimulatePort, SizeAndLocality) {
  const Simulation s = run(SiteKind::kPort, 2);
  EXPECT_GE(s.truth.size(), 570u);
  EXPECT_LE(s.truth.size(), 630u);
  EXPECT_EQ(s.truth_trajectory.size(), 200000u);
  expect_local_and_every_transponder_ranged(s, 30);
}

// The benchmark's largest site (issue 4's 10^6 x 2000): about 2000 transponders over a 2000 m x
// 800 m road grid, every one of them ranged, a cycle only ranging transponders near the antenna.
// Its own drive is 10^6 cycles; the route driven in 60 000 keeps the test cheap.
TEST(SimulateTerminal, SizeLocalityAndEveryTransponderSeen) {
  SiteKind parsed = SiteKind::kLoop;
  ASSERT_TRUE(parse_site_kind("terminal", &parsed));
  EXPECT_EQ(parsed, SiteKind::kTerminal);
  EXPECT_STREQ(to_string(SiteKind::kTerminal), "terminal");

  SimulationOptions options;
  options.kind = SiteKind::kTerminal;
  options.cycles = 60000;
  const Simulation s = simulate(options);
  EXPECT_GE(s.truth.size(), 1900u);
  EXPECT_LE(s.truth.size(), 2100u);
  EXPECT_EQ(s.truth_trajectory.size(), 60000u);
  EXPECT_EQ(s.site.name, "simulated terminal, seed 1");
  // The farthest pair spans the grid's diagonal (2154 m) give or take the roadside offsets.
  double diameter = 0.0;
  for (std::size_t a = 0; a < s.truth.size(); a += 7) {
    for (const TruePosition& b : s.truth) {
      diameter = std::max(diameter, distance(s.truth[a], b));
    }
  }
  EXPECT_GT(diameter, 2100.0);
  EXPECT_LT(diameter, 2200.0);
  expect_local_and_every_transponder_ranged(s, 10);
}

TEST(SimulateOptions, ChosenVisibilityIsHonoured) {
  SimulationOptions options;
  options.kind = SiteKind::kHall;
  options.min_visible = 3;
  options.max_visible = 3;
  options.dropout_probability = 0.0;
  options.max_range_m = 60.0;
  const Simulation s = simulate(options);
  std::map<std::int64_t, int> per_cycle;
  for (const auto& r : s.drive.ranges) {
    ++per_cycle[r.cycle];
  }
  EXPECT_EQ(per_cycle.size(), s.truth_trajectory.size());
  for (const auto& [cycle, count] : per_cycle) {
    EXPECT_EQ(count, 3) << "cycle " << cycle;
  }
  const std::vector<double> d = true_distances(s);
  EXPECT_LE(*std::max_element(d.begin(), d.end()), 60.0);
}

TEST(SimulateOptions, ErrorRatesFollowTheOptions) {
  SimulationOptions options;
  options.kind = SiteKind::kLoop;
  options.multipath_fraction = 0.0;
  options.gross_outlier_probability = 0.03;
  options.unit_error_probability = 0.02;
  options.range_sigma_m = 0.01;
  const Simulation s = simulate(options);
  const std::vector<double> d = true_distances(s);
  int flagged = 0;
  int wrong = 0;
  for (std::size_t i = 0; i < d.size(); ++i) {
    const RangeMeasurement& r = s.drive.ranges[i];
    if (r.error_code != 0) {
      ++flagged;
    } else if (std::abs(r.range_m - d[i]) > 0.1) {
      ++wrong;
    }
  }
  const double total = static_cast<double>(d.size());
  EXPECT_NEAR(flagged / total, 0.02, 0.004);
  // Gross outliers, and no multipath when it is switched off.
  EXPECT_NEAR(wrong / total, 0.03, 0.005);
}

TEST(SimulateOptions, MultipathFractionFollowsTheOption) {
  SimulationOptions options;
  options.kind = SiteKind::kStraight;
  options.multipath_fraction = 0.15;
  options.multipath_min_m = 1.0;
  options.multipath_max_m = 2.0;
  const Simulation s = simulate(options);
  const std::vector<double> d = true_distances(s);
  int biased = 0;
  for (std::size_t i = 0; i < d.size(); ++i) {
    const double error = s.drive.ranges[i].range_m - d[i];
    if (s.drive.ranges[i].error_code == 0 && error > 0.9 && error < 2.1) {
      ++biased;
    }
  }
  EXPECT_NEAR(biased / static_cast<double>(d.size()), 0.15, 0.01);
}

// The paper's example: one transponder fully known, two more by y only; same site otherwise.
TEST(SimulateOptions, PaperKnownCoordinates) {
  for (SiteKind kind : {SiteKind::kHall, SiteKind::kLoop, SiteKind::kSeed, SiteKind::kStraight}) {
    SCOPED_TRACE(to_string(kind));
    SimulationOptions options;
    options.kind = kind;
    options.seed = 8;
    const Simulation ours = simulate(options);
    options.paper_known_coordinates = true;
    const Simulation paper = simulate(options);
    ASSERT_EQ(paper.truth.size(), ours.truth.size());
    for (std::size_t i = 0; i < paper.truth.size(); ++i) {
      EXPECT_EQ(paper.truth[i].x_m, ours.truth[i].x_m);
      EXPECT_EQ(paper.truth[i].y_m, ours.truth[i].y_m);
    }
    const KnownTriple known = known_coordinates(paper.site);
    ASSERT_NE(known.full, nullptr);
    EXPECT_TRUE(known.x_only.empty());
    ASSERT_EQ(known.y_only.size(), 2u);
    const TruePosition& a = paper.truth[static_cast<std::size_t>(known.full->id - 1)];
    const TruePosition& b = paper.truth[static_cast<std::size_t>(known.y_only[0]->id - 1)];
    const TruePosition& c = paper.truth[static_cast<std::size_t>(known.y_only[1]->id - 1)];
    EXPECT_EQ(*known.full->x_m, a.x_m);
    EXPECT_EQ(*known.full->y_m, a.y_m);
    EXPECT_EQ(*known.y_only[0]->y_m, b.y_m);
    EXPECT_EQ(*known.y_only[1]->y_m, c.y_m);
    expect_well_spread(paper.truth, a, b, c);
  }
}

TEST(SimulateOptions, RejectsInvalidOptions) {
  auto rejects = [](auto change) {
    SimulationOptions options;
    change(options);
    EXPECT_THROW(simulate(options), std::invalid_argument);
  };
  rejects([](SimulationOptions& o) { o.min_visible = 0; });
  rejects([](SimulationOptions& o) { o.max_visible = o.min_visible - 1; });
  rejects([](SimulationOptions& o) { o.range_sigma_m = -0.01; });
  rejects([](SimulationOptions& o) { o.range_sigma_m = 0.0; });
  rejects([](SimulationOptions& o) { o.max_range_m = 0.0; });
  rejects([](SimulationOptions& o) { o.dropout_probability = 1.5; });
  rejects([](SimulationOptions& o) { o.multipath_fraction = -0.1; });
  rejects([](SimulationOptions& o) { o.multipath_max_m = o.multipath_min_m - 0.1; });
  rejects([](SimulationOptions& o) { o.unit_error_probability = std::nan(""); });
  rejects([](SimulationOptions& o) { o.cycles = 1; });
  rejects([](SimulationOptions& o) { o.cycles = -5; });
}

// `cycles` drives the same site's route in that many cycles (the benchmark's smaller port-like
// cases): the transponders and known coordinates stay, the drive is as long as asked for.
TEST(SimulateOptions, CyclesDriveTheSameRouteInThatManyCycles) {
  SimulationOptions options;
  options.kind = SiteKind::kLoop;
  const Simulation own = simulate(options);
  options.cycles = 1200;
  const Simulation fewer = simulate(options);
  std::set<std::int64_t> cycles;
  for (const RangeMeasurement& r : fewer.drive.ranges) {
    cycles.insert(r.cycle);
  }
  EXPECT_EQ(*cycles.rbegin(), 1200);
  EXPECT_GT(cycles.size(), 1100u);
  EXPECT_LT(fewer.drive.ranges.size(), own.drive.ranges.size() / 3);
  ASSERT_EQ(fewer.truth.size(), own.truth.size());
  for (std::size_t i = 0; i < own.truth.size(); ++i) {
    EXPECT_EQ(fewer.truth[i].x_m, own.truth[i].x_m);
    EXPECT_EQ(fewer.truth[i].y_m, own.truth[i].y_m);
  }
  ASSERT_EQ(fewer.site.transponders.size(), own.site.transponders.size());
  for (std::size_t i = 0; i < own.site.transponders.size(); ++i) {
    EXPECT_EQ(fewer.site.transponders[i].x_m, own.site.transponders[i].x_m);
    EXPECT_EQ(fewer.site.transponders[i].y_m, own.site.transponders[i].y_m);
  }
  // The antenna covers the whole route: the last cycle is where the own drive's last one is.
  ASSERT_FALSE(fewer.truth_trajectory.empty());
  const TruePosition& end_fewer = fewer.truth_trajectory.back();
  const TruePosition& end_own = own.truth_trajectory.back();
  EXPECT_LT(std::hypot(end_fewer.x_m - end_own.x_m, end_fewer.y_m - end_own.y_m), 1.0);
}

}  // namespace
}  // namespace lprcal

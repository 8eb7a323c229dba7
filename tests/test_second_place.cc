// A transponder whose ranges come from two places (solver/src/second_place.h):
// moved during the drive, its id swapped with another's halfway through, or
// two transponders answering with one id. A second place is found where the
// rejected ranges agree on one from both sides, never in a reflection burst,
// gross errors or a straight track's mirror pair; end to end, such a
// transponder is `conflicting` with both places, never `ok` where its ranges
// disagree.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <random>
#include <set>
#include <vector>

#include "lprcal/error.h"
#include "lprcal/simulate.h"
#include "lprcal/solve.h"
#include "multilateration.h"
#include "problem.h"
#include "second_place.h"

namespace lprcal {
namespace {

using internal::Anchor;
using internal::Vec2;

constexpr double kSigma = 0.03;
constexpr double kLimit = 4.0 * kSigma;  // the residual test's, at the default reject_sigmas
constexpr double kTolerance = 0.15;
constexpr double kDz = 1.5;

double slant(const Vec2& a, const Vec2& b) {
  return std::sqrt((a - b).squaredNorm() + kDz * kDz);
}

// Antenna positions on a loop of radius 40 m about the origin, `count` of
// them over the arc from `from` to `to` radians.
std::vector<Vec2> arc(int count, double from, double to, double radius = 40.0) {
  std::vector<Vec2> points;
  for (int i = 0; i < count; ++i) {
    const double a = from + (to - from) * i / std::max(1, count - 1);
    points.emplace_back(radius * std::cos(a), radius * std::sin(a));
  }
  return points;
}

std::vector<Anchor> ranges_to(const std::vector<Vec2>& positions, const Vec2& place,
                              std::uint32_t seed) {
  std::mt19937 random(seed);
  std::normal_distribution<double> noise(0.0, kSigma);
  std::vector<Anchor> anchors;
  for (const Vec2& p : positions) {
    anchors.push_back(Anchor{p, slant(place, p) + noise(random), kDz});
  }
  return anchors;
}

// Every range rejected: the second place is looked for among all of them.
internal::TransponderRanges all_rejected(const std::vector<Anchor>& anchors) {
  return internal::TransponderRanges{anchors, std::vector<char>(anchors.size(), 1)};
}

// The residual test's verdict against `first`, in the anchors' (time) order.
internal::TransponderRanges tested_against(const std::vector<Anchor>& anchors, const Vec2& first) {
  internal::TransponderRanges ranges{anchors, {}};
  for (const Anchor& a : anchors) {
    ranges.rejected.push_back(std::abs(a.range_m - slant(first, a.point)) > kLimit ? 1 : 0);
  }
  return ranges;
}

TEST(FindSecondPlace, RangesFromAnotherPlaceSeenAroundItAreFound) {
  const Vec2 first(5.0, 3.0);
  const Vec2 second(6.0, 3.0);  // moved by 1 m
  // Seen from all around; the residual test rejects what the move changed beyond its limit.
  const internal::TransponderRanges ranges =
      tested_against(ranges_to(arc(200, 0.0, 2.0 * M_PI), second, 1), first);
  ASSERT_GE(std::count(ranges.rejected.begin(), ranges.rejected.end(), 1), 100);
  const internal::SecondPlace place =
      internal::find_second_place(ranges, first, kSigma, kLimit, kTolerance);
  EXPECT_TRUE(place.found);
  EXPECT_LT((place.point - second).norm(), 0.03);
  EXPECT_GT(place.shorter, place.ranges / 3) << "seen from all sides, about half are shorter";
  EXPECT_LE(place.radius95_m, kTolerance);
}

TEST(FindSecondPlace, AReflectionBurstAgreesOnAPointButIsNeverShorter) {
  // 60 sightings along a quarter of the loop, each lengthened by a bias that
  // drifts from 1.0 to 1.3 m along the burst, as the simulator's bursts do:
  // they fit a point near the first one well, but only ever lengthen.
  const Vec2 first(5.0, 3.0);
  std::vector<Anchor> burst = ranges_to(arc(60, 0.0, 0.5 * M_PI), first, 2);
  for (std::size_t i = 0; i < burst.size(); ++i) {
    burst[i].range_m += 1.0 + 0.3 * static_cast<double>(i) / static_cast<double>(burst.size());
  }
  const internal::SecondPlace place =
      internal::find_second_place(all_rejected(burst), first, kSigma, kLimit, kTolerance);
  EXPECT_FALSE(place.found);
  EXPECT_EQ(place.shorter, 0);
}

// A transponder on a wall (y = 0), the crane on the hall's side of it
// (y > 0), sweeping 144 degrees of it there and back, in time order.
std::vector<Vec2> hall_side(int count) {
  const std::vector<Vec2> there = arc(count / 2, 0.1 * M_PI, 0.9 * M_PI);
  std::vector<Vec2> drive = there;
  drive.insert(drive.end(), there.rbegin(), there.rend());
  return drive;
}

// Moved 2 m into the wall between the two sweeps: every range the move
// changed is longer, as a reflection's would be.
TEST(FindSecondPlace, AWallTransponderMovedAwayFromTheDriveIsFoundByItsSingleSwitch) {
  const Vec2 first(0.0, 0.0);
  const Vec2 second(0.0, -2.0);
  const std::vector<Vec2> drive = hall_side(400);
  std::vector<Anchor> anchors = ranges_to({drive.begin(), drive.begin() + 200}, first, 6);
  const std::vector<Anchor> after = ranges_to({drive.begin() + 200, drive.end()}, second, 7);
  anchors.insert(anchors.end(), after.begin(), after.end());
  const internal::SecondPlace place = internal::find_second_place(
      tested_against(anchors, first), first, kSigma, kLimit, kTolerance);
  EXPECT_TRUE(place.found);
  EXPECT_EQ(place.shorter, 0);
  EXPECT_LT((place.point - second).norm(), 0.05);
  EXPECT_GE(place.span_rad, 2.0 * M_PI / 3.0);
  EXPECT_LE(place.out_of_place, 5);
}

TEST(FindSecondPlace, AnImageSourceThatComesAndGoesWithTheDirectPathIsNoMove) {
  // The same wall's reflection: every third range from the image behind it,
  // all through the drive.
  const Vec2 first(0.0, 0.0);
  const Vec2 image(0.0, -2.0);
  std::vector<Anchor> anchors;
  int i = 0;
  for (const Vec2& p : hall_side(400)) {
    anchors.push_back(ranges_to({p}, i % 3 == 2 ? image : first, 100 + i).front());
    ++i;
  }
  const internal::SecondPlace place = internal::find_second_place(
      tested_against(anchors, first), first, kSigma, kLimit, kTolerance);
  EXPECT_FALSE(place.found);
  EXPECT_GT(place.out_of_place, place.ranges / 2) << "interleaved: no single switch";
}

TEST(FindSecondPlace, AReflectionAtTheEndOfTheDriveSeenFromANarrowSectorIsNoMove) {
  // The last 40 ranges lengthened as from a place 2 m behind the wall: a
  // single switch, but seen over the last 58 degrees of the sweep back, as
  // a reflector sends it.
  const Vec2 first(0.0, 0.0);
  const std::vector<Vec2> drive = hall_side(200);
  std::vector<Anchor> anchors = ranges_to({drive.begin(), drive.begin() + 160}, first, 8);
  const std::vector<Anchor> burst =
      ranges_to({drive.begin() + 160, drive.end()}, Vec2(0.0, -2.0), 9);
  anchors.insert(anchors.end(), burst.begin(), burst.end());
  const internal::SecondPlace place = internal::find_second_place(
      tested_against(anchors, first), first, kSigma, kLimit, kTolerance);
  EXPECT_FALSE(place.found);
  EXPECT_LT(place.span_rad, M_PI / 2.0);
}

TEST(FindSecondPlace, GrossErrorsAgreeOnNoPlace) {
  const Vec2 first(5.0, 3.0);
  std::mt19937 random(3);
  std::uniform_real_distribution<double> wild(5.0, 90.0);
  std::vector<Anchor> gross;
  for (const Vec2& p : arc(40, 0.0, 2.0 * M_PI)) {
    gross.push_back(Anchor{p, wild(random), kDz});
  }
  EXPECT_FALSE(
      internal::find_second_place(all_rejected(gross), first, kSigma, kLimit, kTolerance).found);
}

TEST(FindSecondPlace, AMirrorPairAboutAStraightTrackIsNoPlace) {
  // Ranges from a second place seen only from a straight stretch: the place
  // and its mirror image about the track fit alike, so neither is one.
  const Vec2 first(5.0, 30.0);
  const Vec2 second(15.0, 20.0);
  std::vector<Vec2> track;
  for (int i = 0; i < 80; ++i) {
    track.emplace_back(-40.0 + i, 0.0);
  }
  const std::vector<Anchor> rejected = ranges_to(track, second, 4);
  EXPECT_FALSE(
      internal::find_second_place(all_rejected(rejected), first, kSigma, kLimit, kTolerance).found);
}

TEST(FindSecondPlace, TooFewRangesSayNothing) {
  const Vec2 first(5.0, 3.0);
  const std::vector<Anchor> few = ranges_to(arc(11, 0.0, 2.0 * M_PI), Vec2(20.0, 3.0), 5);
  EXPECT_FALSE(
      internal::find_second_place(all_rejected(few), first, kSigma, kLimit, kTolerance).found);
}

// The transponders are looked at on several threads: each row's verdict is
// the one find_second_place gives it alone, on one thread or three, and only
// for the rows that may be conflicting.
TEST(FindSecondPlaces, EachTransponderIsJudgedAloneOnAnyNumberOfThreads) {
  const Vec2 first(5.0, 3.0);
  const std::vector<Vec2> around = arc(60, 0.0, 2.0 * M_PI);
  std::vector<internal::TransponderRanges> ranges;
  std::vector<Vec2> solved;
  Survey survey;
  for (int t = 0; t < 9; ++t) {
    // Every third moved by 1 m; the others stayed.
    const Vec2 second = t % 3 == 0 ? Vec2(6.0, 3.0) : first;
    std::vector<Anchor> anchors = ranges_to(around, first, 10 + t);
    const std::vector<Anchor> later = ranges_to(around, second, 30 + t);
    anchors.insert(anchors.end(), later.begin(), later.end());
    ranges.push_back(tested_against(anchors, first));
    solved.push_back(first);
    TransponderResult row;
    row.id = t + 1;
    row.status = t == 3 ? TransponderStatus::kKnown : TransponderStatus::kOk;
    survey.transponders.push_back(row);
  }
  Site site;
  site.range_sigma_m = kSigma;
  site.tolerance_m = kTolerance;
  const std::vector<internal::SecondPlace> one =
      internal::find_second_places(ranges, solved, site, kLimit, survey, 1);
  const std::vector<internal::SecondPlace> three =
      internal::find_second_places(ranges, solved, site, kLimit, survey, 3);
  ASSERT_EQ(one.size(), ranges.size());
  ASSERT_EQ(three.size(), ranges.size());
  for (std::size_t t = 0; t < ranges.size(); ++t) {
    const internal::SecondPlace alone =
        internal::find_second_place(ranges[t], solved[t], kSigma, kLimit, kTolerance);
    const bool judged = t != 3;  // a known row is never conflicting
    EXPECT_EQ(one[t].found, judged && alone.found) << "transponder " << t;
    EXPECT_EQ(three[t].found, one[t].found) << "transponder " << t;
    EXPECT_EQ(three[t].point, one[t].point) << "transponder " << t;
    EXPECT_EQ(three[t].ranges, one[t].ranges) << "transponder " << t;
  }
  EXPECT_TRUE(one[0].found && one[6].found) << "the moved ones";
  EXPECT_FALSE(one[1].found || one[3].found) << "one that stayed, and the known moved one";
}

// End to end on simulated sites with their default effects (5 % multipath
// bursts, gross errors, unit errors), mostly the seed site (20 transponders,
// 540 cycles): the drive, the truth and the true path by cycle.
struct SimulatedDrive {
  Simulation simulation;
  std::map<int, Vec2> truth;
  std::map<std::int64_t, Vec2> path;
};

SimulatedDrive simulated(SiteKind kind, int seed) {
  SimulationOptions options;
  options.kind = kind;
  options.seed = static_cast<std::uint64_t>(seed);
  SimulatedDrive d{simulate(options), {}, {}};
  for (const TruePosition& t : d.simulation.truth) {
    d.truth[static_cast<int>(t.key)] = Vec2(t.x_m, t.y_m);
  }
  for (const TruePosition& p : d.simulation.truth_trajectory) {
    d.path[p.key] = Vec2(p.x_m, p.y_m);
  }
  return d;
}

SimulatedDrive seed_site(int seed) {
  return simulated(SiteKind::kSeed, seed);
}

std::int64_t middle_cycle(const Drive& drive) {
  return (drive.ranges.front().cycle + drive.ranges.back().cycle) / 2;
}

const TransponderResult& row_of(const Survey& survey, int id) {
  for (const TransponderResult& row : survey.transponders) {
    if (row.id == id) {
      return row;
    }
  }
  ADD_FAILURE() << "no row for transponder " << id;
  return survey.transponders.front();
}

// No row reads ok with its position beyond the tolerance.
void expect_no_wrong_ok_row(const Survey& survey, const SimulatedDrive& d) {
  for (const TransponderResult& row : survey.transponders) {
    if (row.status == TransponderStatus::kOk) {
      const Vec2 truth = d.truth.at(row.id);
      EXPECT_LE(std::hypot(row.x_m - truth.x(), row.y_m - truth.y()), d.simulation.site.tolerance_m)
          << "transponder " << row.id << " is ok away from its truth";
    }
  }
}

TEST(TwoPlaces, IdsSwappedHalfwayThroughTheDriveAreConflictingNotOk) {
  // Transponders 3 and 7 exchange ids after the middle cycle. Before this
  // test, 3 was reported ok at 7's place, 92 m from its own, with 44 % of its
  // ranges rejected.
  SimulatedDrive d = seed_site(1);
  const std::int64_t middle = middle_cycle(d.simulation.drive);
  for (RangeMeasurement& r : d.simulation.drive.ranges) {
    if (r.cycle > middle && (r.transponder == 3 || r.transponder == 7)) {
      r.transponder = r.transponder == 3 ? 7 : 3;
    }
  }
  const Survey survey = solve(d.simulation.drive, d.simulation.site, SolveOptions{});
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  const TransponderResult& three = row_of(survey, 3);
  EXPECT_EQ(three.status, TransponderStatus::kConflicting) << to_string(three.status);
  // Both places are reported, and they are where transponders 3 and 7 stand.
  const double kept_to_7 = std::hypot(three.x_m - d.truth[7].x(), three.y_m - d.truth[7].y());
  const double alt_to_3 =
      std::hypot(three.x_alt_m - d.truth[3].x(), three.y_alt_m - d.truth[3].y());
  EXPECT_LE(std::max(kept_to_7, alt_to_3), d.simulation.site.tolerance_m)
      << kept_to_7 << " m, " << alt_to_3 << " m";
  EXPECT_EQ(survey.summary.transponders_conflicting, 1);
  EXPECT_NE(survey.summary.one_line().find("1 conflicting"), std::string::npos);
  expect_no_wrong_ok_row(survey, d);
}

TEST(TwoPlaces, TwoTranspondersAnsweringWithOneIdAreConflicting) {
  // Transponder 7 programmed with 3's id: both answer as 3 all through the
  // drive (where both answer in one cycle, the unit reports the first).
  SimulatedDrive d = seed_site(1);
  std::vector<RangeMeasurement> ranges;
  std::set<std::int64_t> cycles_with_3;
  for (const RangeMeasurement& r : d.simulation.drive.ranges) {
    RangeMeasurement relabelled = r;
    if (relabelled.transponder == 7) {
      relabelled.transponder = 3;
    }
    if (relabelled.transponder == 3 && !cycles_with_3.insert(r.cycle).second) {
      continue;
    }
    ranges.push_back(relabelled);
  }
  d.simulation.drive.ranges = ranges;
  std::vector<TransponderSpec>& specs = d.simulation.site.transponders;
  specs.erase(std::remove_if(specs.begin(), specs.end(),
                             [](const TransponderSpec& t) { return t.id == 7; }),
              specs.end());
  const Survey survey = solve(d.simulation.drive, d.simulation.site, SolveOptions{});
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  const TransponderResult& three = row_of(survey, 3);
  ASSERT_EQ(three.status, TransponderStatus::kConflicting) << to_string(three.status);
  const Vec2 kept(three.x_m, three.y_m);
  const Vec2 alt(three.x_alt_m, three.y_alt_m);
  const double error = std::min(std::max((kept - d.truth[3]).norm(), (alt - d.truth[7]).norm()),
                                std::max((kept - d.truth[7]).norm(), (alt - d.truth[3]).norm()));
  EXPECT_LE(error, d.simulation.site.tolerance_m);
  expect_no_wrong_ok_row(survey, d);
}

// Transponder `id` moved by (dx, dy) after the middle cycle: its later ranges
// are measured from the new place, with the noise and reflections they had.
void move_after_middle(SimulatedDrive* d, int id, const Vec2& by) {
  const double dz = d->simulation.site.height_of(id) - d->simulation.site.antenna_height_m;
  const std::int64_t middle = middle_cycle(d->simulation.drive);
  const Vec2 before = d->truth.at(id);
  const Vec2 after = before + by;
  for (RangeMeasurement& r : d->simulation.drive.ranges) {
    if (r.cycle > middle && r.transponder == id) {
      const Vec2 antenna = d->path.at(r.cycle);
      const double error = r.range_m - std::sqrt((before - antenna).squaredNorm() + dz * dz);
      r.range_m = std::sqrt((after - antenna).squaredNorm() + dz * dz) + error;
    }
  }
}

TEST(TwoPlaces, AKnownTransponderMovedDuringTheDriveIsNamedInOneLine) {
  // Transponder 12, both coordinates in the site file, moved by (2, 1) m
  // after the middle cycle: the survey stood on it for half the drive. It
  // was reported known, its 71 later ranges rejected without a word.
  SimulatedDrive d = seed_site(1);
  const Vec2 by(2.0, 1.0);
  move_after_middle(&d, 12, by);
  const TransponderSpec* spec = d.simulation.site.find(12);
  ASSERT_TRUE(spec != nullptr && spec->x_m && spec->y_m);
  d.simulation.site.source = "site.toml";
  try {
    solve(d.simulation.drive, d.simulation.site, SolveOptions{});
    FAIL() << "a known transponder at two places was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), "site.toml");
    EXPECT_EQ(e.line(), spec->source_line);
    EXPECT_EQ(e.field(), "transponder.x_m");
    const std::string what = e.what();
    EXPECT_NE(what.find("transponder 12: "), std::string::npos) << what;
    EXPECT_NE(what.find("moved during the drive"), std::string::npos) << what;
    const Vec2 moved = d.truth.at(12) + by;
    char place[64];
    std::snprintf(place, sizeof place, "(%.1f", moved.x());
    EXPECT_NE(what.find(place), std::string::npos) << what << " does not name " << moved.x();
  }
}

class MovedTransponder : public ::testing::TestWithParam<std::tuple<int, double>> {};

TEST_P(MovedTransponder, IsConflictingWithBothPlaces) {
  const auto [id, metres] = GetParam();
  SimulatedDrive d = seed_site(1);
  const Vec2 by = metres * Vec2(2.0, 1.0).normalized();
  move_after_middle(&d, id, by);
  const Survey survey = solve(d.simulation.drive, d.simulation.site, SolveOptions{});
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  const TransponderResult& row = row_of(survey, id);
  ASSERT_EQ(row.status, TransponderStatus::kConflicting) << to_string(row.status);
  const Vec2 kept(row.x_m, row.y_m);
  const Vec2 other(row.x_alt_m, row.y_alt_m);
  const Vec2 before = d.truth.at(id);
  const Vec2 after = before + by;
  // One place each, whichever the solve kept.
  const double error = std::min(std::max((kept - before).norm(), (other - after).norm()),
                                std::max((kept - after).norm(), (other - before).norm()));
  EXPECT_LE(error, d.simulation.site.tolerance_m);
  for (const TransponderResult& r : survey.transponders) {
    if (r.id != id) {
      EXPECT_NE(r.status, TransponderStatus::kConflicting) << "transponder " << r.id;
    }
  }
}

TEST(TwoPlaces, AWallTransponderMovedAwayFromTheWholeDriveIsConflicting) {
  // Hall seed 1's transponder 21, on the hall's wall, moved 2.2 m into it
  // after the middle cycle: every range the move changed is longer, as a
  // reflection's. It was ok at its first place with 731 of 1 367 ranges
  // rejected; the single switch in time, seen over 163 degrees, tells.
  SimulatedDrive d = simulated(SiteKind::kHall, 1);
  const Vec2 by(2.0, 1.0);
  move_after_middle(&d, 21, by);
  const Survey survey = solve(d.simulation.drive, d.simulation.site, SolveOptions{});
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  const TransponderResult& row = row_of(survey, 21);
  ASSERT_EQ(row.status, TransponderStatus::kConflicting) << to_string(row.status);
  const Vec2 before = d.truth.at(21);
  EXPECT_LE((Vec2(row.x_m, row.y_m) - before).norm(), d.simulation.site.tolerance_m);
  EXPECT_LE((Vec2(row.x_alt_m, row.y_alt_m) - (before + by)).norm(), d.simulation.site.tolerance_m);
  EXPECT_EQ(survey.summary.transponders_conflicting, 1);
}

// Transponders seen about as often before the middle as after it; a move
// under a metre is refused by the consistency test instead (the geometry
// bends around it), which names the transponder too.
INSTANTIATE_TEST_SUITE_P(SeedSite, MovedTransponder,
                         ::testing::Values(std::make_tuple(4, 1.0), std::make_tuple(9, 2.2),
                                           std::make_tuple(15, 11.0)));

TEST(TwoPlaces, IdsSwappedHalfwayThroughAnAsynchronousDriveAreBothConflicting) {
  // The continuous-time solve refused this drive before (a transponder that
  // lost more than a quarter of its ranges): the path is right, the two ids
  // are what is wrong, and the rest of the survey stands.
  SimulationOptions options;
  options.kind = SiteKind::kHall;
  options.seed = 1;
  options.asynchronous = true;
  Simulation simulation = simulate(options);
  const std::size_t half = simulation.drive.ranges.size() / 2;
  for (std::size_t i = half; i < simulation.drive.ranges.size(); ++i) {
    int& id = simulation.drive.ranges[i].transponder;
    if (id == 5 || id == 13) {
      id = id == 5 ? 13 : 5;
    }
  }
  std::map<int, Vec2> truth;
  for (const TruePosition& t : simulation.truth) {
    truth[static_cast<int>(t.key)] = Vec2(t.x_m, t.y_m);
  }
  const Survey survey = solve(simulation.drive, simulation.site, SolveOptions{});
  ASSERT_TRUE(survey.summary.usable()) << survey.summary.one_line();
  EXPECT_EQ(survey.summary.transponders_conflicting, 2) << survey.summary.one_line();
  for (const int id : {5, 13}) {
    const TransponderResult& row = row_of(survey, id);
    ASSERT_EQ(row.status, TransponderStatus::kConflicting) << id << ": " << to_string(row.status);
    // The two places are 5's and 13's, in either order.
    const int other = id == 5 ? 13 : 5;
    const Vec2 kept(row.x_m, row.y_m);
    const Vec2 alt(row.x_alt_m, row.y_alt_m);
    const double error = std::min(std::max((kept - truth[id]).norm(), (alt - truth[other]).norm()),
                                  std::max((kept - truth[other]).norm(), (alt - truth[id]).norm()));
    EXPECT_LE(error, simulation.site.tolerance_m) << id;
  }
  for (const TransponderResult& row : survey.transponders) {
    if (row.status == TransponderStatus::kOk) {
      EXPECT_LE(std::hypot(row.x_m - truth[row.id].x(), row.y_m - truth[row.id].y()),
                simulation.site.tolerance_m)
          << row.id;
    }
  }
}

TEST(TwoPlaces, AnUntouchedDriveHasNoConflictingTransponder) {
  for (int seed = 1; seed <= 3; ++seed) {
    SimulatedDrive d = seed_site(seed);
    const Survey survey = solve(d.simulation.drive, d.simulation.site, SolveOptions{});
    EXPECT_EQ(survey.summary.transponders_conflicting, 0) << "seed " << seed;
  }
}

}  // namespace
}  // namespace lprcal

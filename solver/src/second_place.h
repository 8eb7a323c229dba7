#pragma once
// A transponder whose ranges come from two places: moved during the drive, or
// its id exchanged with another's halfway through (a swapped cable, two units
// reprogrammed). The solve fits the place most of its ranges agree on and the
// residual test rejects the rest; were that all, the row would read `ok`
// with a share of rejections that long reflection bursts also reach. What
// tells the two apart is what the rejected ranges do on their own: a burst
// can agree on a point near the first, but only ever lengthens a range,
// while the ranges from a second place seen from around it are as often
// shorter than the first place allows as longer; and where they are all
// longer (moved away from the whole drive), they switch from the first
// place to the second once, seen over a wide sector, where a reflection
// comes and goes from a narrow one.

#include <vector>

#include "lprcal/site.h"
#include "lprcal/survey.h"
#include "multilateration.h"
#include "problem.h"

namespace lprcal::internal {

struct SecondPlace {
  bool found = false;
  Vec2 point = Vec2::Zero();
  int ranges = 0;           // rejected ranges that agree on it
  int shorter = 0;          // ... of them shorter than the first place allows
  double radius95_m = 0.0;  // its own 95 % error radius from those ranges
  double span_rad = 0.0;    // the sector about it that those ranges were measured from
  // Of the ranges that fit only one of the two places, the fewest that
  // would be out of place had the transponder moved once, at some instant.
  int out_of_place = 0;
};

// One transponder's ranges from located antenna positions, in time order,
// with the residual test's verdict on each.
struct TransponderRanges {
  std::vector<Anchor> anchors;
  std::vector<char> rejected;
};

// Looks for a second place among a transponder's rejected ranges, given the
// place `first` its used ranges agree on. `limit_m` is the residual test's
// threshold, `sigma_m` the range sigma, `tolerance_m` the site's tolerance:
// the second place must be located as well as an `ok` transponder is.
//
// Found where its ranges are shorter than the first place allows as often
// as a drive around both makes them (a fifth of them or more). Where they
// are all longer, as a reflection's are, only a single change of place in
// time tells a move away from the drive from an image source behind a wall,
// which comes and goes with the direct path: found only if the ranges that
// fit one place alone switch from one to the other once (at most a
// twentieth out of place), from a sector of a quarter turn or more.
SecondPlace find_second_place(const TransponderRanges& ranges, const Vec2& first, double sigma_m,
                              double limit_m, double tolerance_m);

// The ranges of each transponder of a per-cycle solve (not those the series
// filter took as multipath before it), indexed as the problem's.
std::vector<TransponderRanges> ranges_by_transponder(const Problem& problem, const State& state,
                                                     const std::vector<char>& allowed);

// find_second_place for every transponder of a converged survey that is ok
// or poor, `solved` its place; rows, positions and ranges are indexed alike.
// `limit_m` is the residual test's threshold. On `threads` (0: every core).
std::vector<SecondPlace> find_second_places(const std::vector<TransponderRanges>& ranges,
                                            const std::vector<Vec2>& solved, const Site& site,
                                            double limit_m, const Survey& survey, int threads = 1);

// A transponder whose coordinates the site file gives (`known_place`, where
// `fully_known` is set) and whose rejected ranges agree on a second place
// stood there for part of the drive only: moved during it, or its id
// swapped. Throws InputError naming its entry in the site file; `ids` are
// the transponders' ids, indexed as `ranges`.
void check_known_at_one_place(const std::vector<TransponderRanges>& ranges,
                              const std::vector<Vec2>& known_place,
                              const std::vector<char>& fully_known, const std::vector<int>& ids,
                              const Site& site, double limit_m);

// Marks each transponder with a second place found `conflicting` where its
// row is ok or poor, that place in (x_alt_m, y_alt_m), and recounts the
// summary's statuses. Returns the number marked.
int mark_conflicting(const std::vector<SecondPlace>& places, Survey* survey);

}  // namespace lprcal::internal

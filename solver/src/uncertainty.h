#pragma once
// From the solved state to the published table: covariance of every
// transponder from the reduced system (positions marginalised, known
// coordinates held), the 95 % error radius, residual statistics and status.

#include <vector>

#include "lprcal/site.h"
#include "lprcal/solve.h"
#include "lprcal/survey.h"
#include "problem.h"

namespace lprcal::internal {

// Radius r with P(|e| <= r) = p for e ~ N(0, covariance): the exact radius of
// the 2-D Gaussian (not the 1-sigma ellipse), found by bisection.
double error_radius(const Mat2& covariance, double probability);

// Marks as not located the positions of track pieces shorter than ten cycles,
// a piece ending wherever the position jumps further than the vehicle moves.
void drop_short_track_pieces(std::vector<PositionResult>* trajectory);

// Adds one transponder of this status to the summary's counts.
void count_status(TransponderStatus status, Summary* summary);

// The summary's status counts from the survey's rows, after a status changed.
void recount_statuses(Survey* survey);

// `joint_covariance`, if given, replaces the transponder covariance of the
// reduced system (in units of the range variance): the range calibration's
// uncertainty marginalised in.
void fill_results(const Problem& problem, const Site& site, const State& state,
                  const std::vector<char>& allowed, const SolveOptions& options, Survey* survey,
                  const std::vector<Mat2>* joint_covariance = nullptr);

// Survey::ranges: what became of every range of `drive` (the drive `problem`
// was built from), with the same rules of used and rejected as fill_results.
void fill_range_results(const Problem& problem, const Drive& drive, const State& state,
                        const std::vector<char>& allowed, Survey* survey);

}  // namespace lprcal::internal

#pragma once
// A survey of any length without solving: a loop road, transponders beside
// it, a vehicle going round at 2 m/s with a cycle every 0.25 s, ranges with
// noise, multipath outliers and unit errors, and the Survey a perfect solver
// would return for them. For tests of the report at sizes the solver would
// take minutes over.

#include <cstdint>

#include "lprcal/drive.h"
#include "lprcal/site.h"
#include "lprcal/survey.h"

namespace lprcal::testing {

struct SyntheticSurvey {
  Drive drive;
  Site site;
  Survey survey;
};

SyntheticSurvey make_synthetic_survey(std::int64_t cycles, std::uint64_t seed = 1);

}  // namespace lprcal::testing

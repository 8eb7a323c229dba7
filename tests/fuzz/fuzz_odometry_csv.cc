// Odometry CSV (docs/formats.md): parse_odometry_csv on arbitrary text. It
// must accept or refuse with an InputError naming the source; what it accepts
// obeys the format's rules: finite values, distances >= 0, heading changes
// within pi, times sorted and distinct.

#include <cmath>
#include <numbers>

#include "fuzz_target.h"
#include "lprcal/error.h"
#include "lprcal/trajectory.h"

LPRCAL_FUZZ_TARGET(odometry_csv) {
  using lprcal::fuzz::fuzz_check;
  const std::string text = lprcal::fuzz::as_text(data, size);
  lprcal::Odometry odometry;
  try {
    odometry = lprcal::parse_odometry_csv(text, "fuzz.csv");
  } catch (const lprcal::InputError& e) {
    fuzz_check(e.file() == "fuzz.csv", "an InputError names the source");
    fuzz_check(e.line() >= 0, "an InputError's line is not negative");
    return 0;
  }
  for (std::size_t i = 0; i < odometry.steps.size(); ++i) {
    const lprcal::OdometryStep& step = odometry.steps[i];
    fuzz_check(std::isfinite(step.time_s), "accepted times are finite");
    fuzz_check(std::isfinite(step.distance_m) && step.distance_m >= 0.0,
               "accepted distances are finite and >= 0");
    fuzz_check(std::isfinite(step.heading_change_rad) &&
                   std::abs(step.heading_change_rad) <= std::numbers::pi,
               "accepted heading changes are within pi");
    fuzz_check(step.source_line > 0, "every step knows its line");
    if (i > 0) {
      fuzz_check(odometry.steps[i - 1].time_s < step.time_s, "steps are sorted, times distinct");
    }
  }
  return 0;
}

// Drive CSV (docs/formats.md): parse_drive_csv on arbitrary text. It must
// accept or refuse with an InputError naming the source; what it accepts
// obeys the format's rules, and writing it out again does not fail.

#include <cmath>

#include "fuzz_target.h"
#include "lprcal/error.h"
#include "lprcal/io.h"

LPRCAL_FUZZ_TARGET(drive_csv) {
  using lprcal::fuzz::fuzz_check;
  const std::string text = lprcal::fuzz::as_text(data, size);
  lprcal::Drive drive;
  try {
    drive = lprcal::parse_drive_csv(text, "fuzz.csv");
  } catch (const lprcal::InputError& e) {
    fuzz_check(e.file() == "fuzz.csv", "an InputError names the source");
    fuzz_check(e.line() >= 0, "an InputError's line is not negative");
    return 0;
  }
  fuzz_check(!drive.ranges.empty(), "an accepted drive has ranges");
  for (const lprcal::RangeMeasurement& r : drive.ranges) {
    fuzz_check(std::isfinite(r.range_m), "accepted ranges are finite");
    fuzz_check(r.range_m > 0.0 || (r.error_code != 0 && r.range_m >= 0.0),
               "accepted ranges are > 0, or >= 0 when rejected by the unit");
    fuzz_check(r.transponder >= 0, "transponder ids are not negative");
    fuzz_check(r.source_line > 0, "every range knows its line");
    fuzz_check(std::isnan(r.time_s) || std::isfinite(r.time_s), "times are finite or not given");
  }
  [[maybe_unused]] const std::string written = lprcal::format_drive_csv(drive);
  return 0;
}

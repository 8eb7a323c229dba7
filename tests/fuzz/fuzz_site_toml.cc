// Site TOML (docs/formats.md): parse_site_toml on arbitrary text. Accepted or
// refused with an InputError; an accepted site obeys the format's rules and
// writes back to a file that reads to the same site.

#include <cmath>

#include "fuzz_target.h"
#include "lprcal/error.h"
#include "lprcal/io.h"

LPRCAL_FUZZ_TARGET(site_toml) {
  using lprcal::fuzz::fuzz_check;
  const std::string text = lprcal::fuzz::as_text(data, size);
  lprcal::Site site;
  try {
    site = lprcal::parse_site_toml(text, "fuzz.toml");
  } catch (const lprcal::InputError& e) {
    fuzz_check(e.file() == "fuzz.toml", "an InputError names the source");
    return 0;
  }
  fuzz_check(std::isfinite(site.antenna_height_m) && std::isfinite(site.transponder_height_m),
             "heights are finite");
  fuzz_check(site.tolerance_m > 0.0 && std::isfinite(site.tolerance_m), "tolerance is > 0");
  fuzz_check(site.range_sigma_m > 0.0 && std::isfinite(site.range_sigma_m), "sigma is > 0");
  for (const lprcal::TransponderSpec& t : site.transponders) {
    fuzz_check(t.id >= 0, "ids are not negative");
    fuzz_check(!t.x_m || std::isfinite(*t.x_m), "known x is finite");
    fuzz_check(!t.y_m || std::isfinite(*t.y_m), "known y is finite");
  }
  // "every number in the shortest form that reads back to exactly the same value"
  const lprcal::Site again = lprcal::parse_site_toml(lprcal::format_site_toml(site), "again.toml");
  fuzz_check(again.name == site.name, "the name survives writing and reading");
  fuzz_check(again.tolerance_m == site.tolerance_m, "the tolerance survives writing and reading");
  fuzz_check(again.transponders.size() == site.transponders.size(),
             "every transponder survives writing and reading");
  return 0;
}

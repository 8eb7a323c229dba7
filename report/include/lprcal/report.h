#pragma once
// The calibration report a site engineer signs off on: one self-contained
// HTML file (inline SVG and CSS, no scripts, nothing from the network) with
// the site map, every transponder's ranges over time with the curve the
// solved positions predict, the residuals, the table with pass/fail against
// the tolerance and where it all came from (docs/report.md).
//
// `lprcal solve --report` and `lprcal report` (from lprcald's store) both
// call render_report_html, so the two reports of one survey look the same.

#include <cstddef>
#include <string>
#include <vector>

#include "lprcal/drive.h"
#include "lprcal/site.h"
#include "lprcal/survey.h"

namespace lprcal {

// Where the survey came from. Shown as given (HTML-escaped); an empty field
// is shown as "not recorded".
struct ReportProvenance {
  std::string program_version;  // the lprcal that solved
  std::string drive;            // the drive file, or lprcald's drive id, name and source
  std::string site_source;      // the site file's name
  std::string site_text;        // the site file as it was solved with ("" if not at hand)
  std::string options;          // the solver options
  std::string calibration;      // lprcald's calibration id and state ("" offline)
  std::string solved_at;        // when the survey was computed, ISO 8601 UTC
  std::string created_at;       // when the report was made; "" means now
};

// An estimated range correction. Issue 3 (range offset and scale) fills these
// from the Survey; until then the list is empty and the report says the
// corrections were not estimated.
struct RangeCorrection {
  std::string name;   // e.g. "range offset"
  std::string scope;  // e.g. "all transponders", "transponder 7"
  double value = 0.0;
  double sigma = 0.0;  // 1 sigma
  std::string unit;    // e.g. "m", "ppm"
};

struct ReportInput {
  const Drive* drive = nullptr;  // required: the drive that was solved
  const Site* site = nullptr;    // required: the site it was solved with
  // Null when there is no survey (a calibration that failed before the
  // solver finished, or was cancelled): the report then shows the drive,
  // the verdict FAIL and `no_survey_reason`.
  const Survey* survey = nullptr;
  std::string no_survey_reason;
  ReportProvenance provenance;
  std::vector<RangeCorrection> corrections;
  // An earlier transponder table (read_table_csv) to find moved transponders
  // in, by the rule of daemon/table_formats.h moved_transponders; null: none.
  const std::vector<TransponderResult>* previous = nullptr;
  std::string previous_source;
  double move_tolerance_m = 0.0;  // 0: the site tolerance
};

// Drawing limits. Only the drawing is thinned, deterministically; counts,
// histograms and statistics always use every range.
struct ReportOptions {
  std::size_t max_path_points = 2000;  // drive path on the site map
  std::size_t max_plot_points = 1500;  // per range plot (points and curve together)
};

// The whole report. Throws InputError naming `previous_source` for a previous
// table the unit could not hold (ids outside 1..65534), std::invalid_argument
// for a missing drive or site.
std::string render_report_html(const ReportInput& input, const ReportOptions& options = {});

// "PASS" when the survey converged and every transponder is ok or known,
// else "FAIL"; the same verdict the report shows in its element id="verdict".
bool report_passes(const Survey* survey);

// Seconds since 1970 as the report writes times: "2024-05-14 09:30:00 UTC".
std::string report_utc_time(double unix_seconds);

}  // namespace lprcal

// The report as text: what it contains for a solved site, a refused survey,
// a calibration without survey and a moved transponder; that input text is
// escaped; that drawing stays bounded and deterministic on long drives.
// (What a browser makes of it: test_report_browser.cc.)

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <regex>
#include <set>
#include <string>
#include <vector>

#include "browser.h"
#include "lprcal/error.h"
#include "lprcal/io.h"
#include "lprcal/report.h"
#include "lprcal/simulate.h"
#include "lprcal/solve.h"
#include "synthetic.h"
#include "table_formats.h"
#include "text.h"
#include "thinning.h"

namespace lprcal {
namespace {

using report_internal::douglas_peucker;
using report_internal::escape;
using report_internal::first_per_cell;
using report_internal::min_max_per_column;
using report_internal::min_max_within;
using testing::count_of;

// The seed site, solved once for all tests here (a second).
struct Solved {
  Simulation simulation;
  Survey survey;
};

const Solved& seed_site() {
  static const Solved solved = [] {
    SimulationOptions options;
    options.kind = SiteKind::kSeed;
    options.seed = 2;
    Solved s;
    s.simulation = simulate(options);
    SolveOptions solve_options;
    solve_options.threads = 2;
    s.survey = solve(s.simulation.drive, s.simulation.site, solve_options);
    return s;
  }();
  return solved;
}

ReportInput input_for(const Drive& drive, const Site& site, const Survey* survey) {
  ReportInput input;
  input.drive = &drive;
  input.site = &site;
  input.survey = survey;
  input.provenance.program_version = "test";
  input.provenance.drive = "drive.csv";
  input.provenance.site_source = "site.toml";
  input.provenance.created_at = "2024-05-14 09:30:00 UTC";  // a fixed date: comparable reports
  return input;
}

// 1234567 as the report writes counts: "1 234 567" with thin spaces.
std::string grouped(std::size_t n) {
  const std::string digits = std::to_string(n);
  std::string out;
  for (std::size_t i = 0; i < digits.size(); ++i) {
    if (i > 0 && (digits.size() - i) % 3 == 0) {
      out += "\u2009";
    }
    out += digits[i];
  }
  return out;
}

// The text of the element with id="verdict".
std::string verdict_of(const std::string& html) {
  std::smatch match;
  static const std::regex verdict("id=\"verdict\"[^>]*><span class=\"word\">([A-Z]+)</span>");
  return std::regex_search(html, match, verdict) ? match[1].str() : "";
}

TEST(ReportText, EscapesEveryCharacterThatMeansSomethingInHtml) {
  EXPECT_EQ(escape("<a href=\"x\">Tom's & Jerry's</a>"),
            "&lt;a href=&quot;x&quot;&gt;Tom&#39;s &amp; Jerry&#39;s&lt;/a&gt;");
  EXPECT_EQ(escape("tab\tnewline\nbell\a"), "tab\tnewline\nbell\uFFFD");
  EXPECT_EQ(escape("north yard \u00fc \u20ac"), "north yard \u00fc \u20ac");
}

TEST(ReportThinning, MinMaxPerColumnKeepsEveryColumnsExtremes) {
  std::mt19937 random(3);
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<double> x;
  std::vector<double> y;
  for (int i = 0; i < 100000; ++i) {
    x.push_back(i * 0.01);
    y.push_back(noise(random));
  }
  y[51234] = 50.0;  // one spike must survive any thinning
  const std::vector<std::size_t> kept = min_max_per_column(x, y, 0.0, 1000.0, 500);
  EXPECT_LE(kept.size(), 1000U);
  EXPECT_GE(kept.size(), 990U);
  EXPECT_TRUE(std::is_sorted(kept.begin(), kept.end()));
  EXPECT_NE(std::find(kept.begin(), kept.end(), 51234U), kept.end());
  const auto global_min =
      static_cast<std::size_t>(std::min_element(y.begin(), y.end()) - y.begin());
  EXPECT_NE(std::find(kept.begin(), kept.end(), global_min), kept.end());
  EXPECT_EQ(min_max_per_column(x, y, 0.0, 1000.0, 500), kept) << "not deterministic";
  // Few points are all kept.
  const std::vector<double> few{1.0, 2.0, 3.0};
  EXPECT_EQ(min_max_per_column(few, few, 0.0, 3.0, 500).size(), 3U);
}

TEST(ReportThinning, MinMaxWithinUsesTheBudgetWhenThePointsBunch) {
  // Points in 3 short stretches of a long axis: fixed columns would keep only
  // the few that fall in the stretches' columns; finer columns fill the budget.
  std::vector<double> x;
  std::vector<double> y;
  for (int stretch = 0; stretch < 3; ++stretch) {
    for (int i = 0; i < 20000; ++i) {
      x.push_back(stretch * 400.0 + i * 0.001);
      y.push_back(std::sin(i * 0.01));
    }
  }
  const std::vector<std::size_t> kept = min_max_within(x, y, 0.0, 1000.0, 1000);
  EXPECT_LE(kept.size(), 1000U);
  EXPECT_GE(kept.size(), 500U);
  EXPECT_LT(min_max_per_column(x, y, 0.0, 1000.0, 500).size(), 100U);
  // Spread points fill it too.
  std::vector<double> spread_x;
  for (std::size_t i = 0; i < x.size(); ++i) {
    spread_x.push_back(static_cast<double>(i) * 1000.0 / static_cast<double>(x.size()));
  }
  const std::vector<std::size_t> spread = min_max_within(spread_x, y, 0.0, 1000.0, 1000);
  EXPECT_LE(spread.size(), 1000U);
  EXPECT_GE(spread.size(), 500U);
  EXPECT_EQ(min_max_within(spread_x, y, 0.0, 1000.0, 1000), spread) << "not deterministic";
  EXPECT_EQ(min_max_within(x, y, 0.0, 1000.0, 5000000).size(), x.size());
}

TEST(ReportThinning, DouglasPeuckerKeepsTheShapeAndThePieceEnds) {
  // Two pieces: a noisy straight line (a few points suffice) and a circle.
  std::vector<double> x;
  std::vector<double> y;
  std::vector<int> piece;
  for (int i = 0; i < 10000; ++i) {
    x.push_back(i * 0.1);
    y.push_back(50.0 + 0.01 * std::sin(i * 1.7));
    piece.push_back(0);
  }
  for (int i = 0; i <= 10000; ++i) {
    const double a = i * 2.0 * 3.14159265358979 / 10000;
    x.push_back(500.0 + 100.0 * std::cos(a));
    y.push_back(300.0 + 100.0 * std::sin(a));
    piece.push_back(1);
  }
  const std::vector<std::size_t> kept = douglas_peucker(x, y, piece, 0.3);
  EXPECT_TRUE(std::is_sorted(kept.begin(), kept.end()));
  for (const std::size_t end :
       {std::size_t{0}, std::size_t{9999}, std::size_t{10000}, x.size() - 1}) {
    EXPECT_NE(std::find(kept.begin(), kept.end(), end), kept.end()) << end;
  }
  const auto on_line = static_cast<std::size_t>(
      std::count_if(kept.begin(), kept.end(), [](std::size_t i) { return i < 10000; }));
  EXPECT_EQ(on_line, 2U) << "the line needs its two ends only";
  // A circle of radius r drawn within tolerance e needs about pi / sqrt(2 e / r) chords.
  EXPECT_GT(kept.size() - on_line, 40U);
  EXPECT_LT(kept.size() - on_line, 120U);
  // No dropped point of the circle is farther than the tolerance from its chord.
  for (std::size_t n = on_line; n + 1 < kept.size(); ++n) {
    const std::size_t a = kept[n];
    const std::size_t b = kept[n + 1];
    for (std::size_t i = a + 1; i < b; ++i) {
      const double dx = x[b] - x[a];
      const double dy = y[b] - y[a];
      const double d = std::abs(dx * (y[i] - y[a]) - dy * (x[i] - x[a])) / std::hypot(dx, dy);
      ASSERT_LE(d, 0.3) << i;
    }
  }
}

TEST(ReportThinning, FirstPerCellCoversWhereTheDriveWent) {
  // 500 laps of a square: the cells are those of one lap, whatever the laps.
  std::vector<double> x;
  std::vector<double> y;
  for (int lap = 0; lap < 500; ++lap) {
    for (int i = 0; i < 400; ++i) {
      const double s = i * 1.0;
      x.push_back(s < 100 ? s : s < 200 ? 100 : s < 300 ? 300 - s : 0);
      y.push_back(s < 100 ? 0 : s < 200 ? s - 100 : s < 300 ? 100 : 400 - s);
    }
  }
  const std::vector<std::size_t> kept = first_per_cell(x, y, 2.0);
  EXPECT_GE(kept.size(), 200U);
  EXPECT_LE(kept.size(), 410U);
  EXPECT_TRUE(std::is_sorted(kept.begin(), kept.end()));
  EXPECT_LT(kept.back(), 400U) << "the first lap reaches every cell first";
  EXPECT_EQ(first_per_cell(x, y, 2.0), kept) << "not deterministic";
}

TEST(Report, ShowsTheMapARangePlotPerTransponderAndTheVerdict) {
  const Solved& s = seed_site();
  ASSERT_TRUE(s.survey.summary.usable()) << s.survey.summary.one_line();
  const std::string html =
      render_report_html(input_for(s.simulation.drive, s.simulation.site, &s.survey));
  EXPECT_EQ(count_of(html, "id=\"site-map\""), 1U);
  EXPECT_EQ(count_of(html, "class=\"range-plot\""), s.survey.transponders.size());
  EXPECT_EQ(count_of(html, "class=\"residual-plot\""), s.survey.transponders.size());
  EXPECT_EQ(count_of(html, "id=\"residual-histogram\""), 1U);
  EXPECT_EQ(count_of(html, "id=\"transponder-table\""), 1U);
  EXPECT_EQ(verdict_of(html), report_passes(&s.survey) ? "PASS" : "FAIL");
  EXPECT_EQ(count_of(html, "id=\"ellipse-scale\""), 1U);
  EXPECT_NE(html.find("95 % error ellipse, magnified \u00d7"), std::string::npos);
  EXPECT_NE(html.find("id=\"corrections-status\">Not estimated."), std::string::npos);
  EXPECT_NE(html.find("No previous table to compare with"), std::string::npos);
  // Self-contained: no script, nothing to fetch.
  EXPECT_EQ(html.find("<script"), std::string::npos);
  EXPECT_EQ(html.find("http:"), std::string::npos);
  EXPECT_EQ(html.find("https:"), std::string::npos);
  EXPECT_EQ(html.find(" src="), std::string::npos);
  EXPECT_EQ(html.find("@import"), std::string::npos);
  EXPECT_EQ(count_of(html, "url("), count_of(html, "url(#")) << "only references within the page";
  EXPECT_NE(html.find("@media print"), std::string::npos);
  // Deterministic: the same input makes the same page.
  EXPECT_EQ(render_report_html(input_for(s.simulation.drive, s.simulation.site, &s.survey)), html);
}

TEST(Report, EscapesTextFromTheInputs) {
  const Solved& s = seed_site();
  Site site = s.simulation.site;
  site.name = "<b>yard \"3\" & 'north'</b>";
  ReportInput input = input_for(s.simulation.drive, site, &s.survey);
  input.provenance.drive = "<img src=x onerror=alert(1)>.csv";
  input.provenance.options = "</code><script>alert(2)</script>";
  input.provenance.site_text = "name = \"</pre><h1>x</h1>\"";
  const std::string html = render_report_html(input);
  EXPECT_EQ(html.find("<b>yard"), std::string::npos);
  EXPECT_NE(html.find("&lt;b&gt;yard &quot;3&quot; &amp; &#39;north&#39;&lt;/b&gt;"),
            std::string::npos);
  EXPECT_EQ(html.find("<img"), std::string::npos);
  EXPECT_EQ(html.find("<script"), std::string::npos);
  EXPECT_EQ(html.find("<h1>x</h1>"), std::string::npos);
  EXPECT_NE(html.find("&lt;/pre&gt;&lt;h1&gt;x&lt;/h1&gt;"), std::string::npos);
}

TEST(Report, ListsTransponderThatMovedSinceThePreviousTable) {
  const Solved& s = seed_site();
  ASSERT_TRUE(s.survey.summary.usable());
  // The previous table is this survey's own table with one transponder 1 m away.
  std::vector<TransponderResult> previous =
      parse_table_csv(format_table_csv(s.survey), "previous.csv");
  int moved_id = 0;
  for (TransponderResult& t : previous) {
    if (t.status == TransponderStatus::kOk && moved_id == 0) {
      moved_id = t.id;
      t.x_m += 1.0;
    }
  }
  ASSERT_NE(moved_id, 0);
  ReportInput input = input_for(s.simulation.drive, s.simulation.site, &s.survey);
  input.previous = &previous;
  input.previous_source = "previous.csv";
  const std::string html = render_report_html(input);
  // The same answer as lprcal compare gives (table_formats.h).
  Survey previous_survey;
  previous_survey.transponders = previous;
  const std::vector<MovedTransponder> moved = moved_transponders(
      s.survey, table_from_survey(previous_survey, true), s.simulation.site.tolerance_m);
  ASSERT_EQ(moved.size(), 1U);
  EXPECT_EQ(moved[0].id, moved_id);
  EXPECT_NE(html.find("<strong>1 moved.</strong>"), std::string::npos);
  EXPECT_NE(html.find("<tr class=\"fail\"><td>" + std::to_string(moved_id) + "</td><td>1.000"),
            std::string::npos);
  EXPECT_NE(html.find("1 transponders moved</strong> since the previous table"), std::string::npos);

  // A table the unit could not hold is named.
  previous[0].id = 70000;
  try {
    render_report_html(input);
    ADD_FAILURE() << "accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), "previous.csv");
  }
}

TEST(Report, WithoutASurveyShowsTheDriveAndFails) {
  const Solved& s = seed_site();
  ReportInput input = input_for(s.simulation.drive, s.simulation.site, nullptr);
  input.no_survey_reason = "calibration 4 failed: site.toml: field 'x': <bad>";
  const std::string html = render_report_html(input);
  EXPECT_EQ(verdict_of(html), "FAIL");
  EXPECT_NE(html.find("no survey: calibration 4 failed: site.toml: field &#39;x&#39;: &lt;bad&gt;"),
            std::string::npos);
  // One plot per transponder of the drive, its raw ranges.
  std::set<int> ids;
  for (const RangeMeasurement& r : s.simulation.drive.ranges) {
    ids.insert(r.transponder);
  }
  EXPECT_EQ(count_of(html, "class=\"range-plot\""), ids.size());
  EXPECT_EQ(count_of(html, "id=\"site-map\""), 1U);
}

TEST(Report, ASurveyStoredWithoutPerRangeResultsStillReports) {
  const Solved& s = seed_site();
  Survey old = s.survey;  // as a format_version 1 survey reads back
  old.ranges.clear();
  const std::string html =
      render_report_html(input_for(s.simulation.drive, s.simulation.site, &old));
  EXPECT_EQ(verdict_of(html), report_passes(&old) ? "PASS" : "FAIL");
  EXPECT_EQ(count_of(html, "class=\"range-plot\""), old.transponders.size());
  EXPECT_NE(html.find("this survey carries no per-range results"), std::string::npos);
  EXPECT_NE(html.find("Ranges in mid grey have no per-range result"), std::string::npos);
}

TEST(Report, ARefusedSurveyOrAPoorTransponderFails) {
  const Solved& s = seed_site();
  Survey refused = s.survey;
  refused.summary.termination = TerminationType::kNoConvergence;
  refused.summary.message = "12 % of the cycles fit no position";
  const std::string refused_html =
      render_report_html(input_for(s.simulation.drive, s.simulation.site, &refused));
  EXPECT_EQ(verdict_of(refused_html), "FAIL");
  EXPECT_NE(refused_html.find("the solver refused the survey (no_convergence): 12 % of the cycles"),
            std::string::npos);

  Survey poor = s.survey;
  for (TransponderResult& t : poor.transponders) {
    if (t.status == TransponderStatus::kOk) {
      t.status = TransponderStatus::kPoor;
      t.error_radius95_m = 0.4;
      break;
    }
  }
  EXPECT_FALSE(report_passes(&poor));
  const std::string poor_html =
      render_report_html(input_for(s.simulation.drive, s.simulation.site, &poor));
  EXPECT_EQ(verdict_of(poor_html), "FAIL");
  EXPECT_NE(poor_html.find("poor (95 % radius above it)"), std::string::npos);
  EXPECT_NE(poor_html.find("FAIL: r95 &gt; 0.150"), std::string::npos);
}

TEST(Report, AConflictingTransponderFailsWithItsSecondPlace) {
  const Solved& s = seed_site();
  Survey conflicting = s.survey;
  for (TransponderResult& t : conflicting.transponders) {
    if (t.status == TransponderStatus::kOk) {
      t.status = TransponderStatus::kConflicting;
      t.x_alt_m = t.x_m + 91.25;
      t.y_alt_m = t.y_m;
      break;
    }
  }
  EXPECT_FALSE(report_passes(&conflicting));
  const std::string html =
      render_report_html(input_for(s.simulation.drive, s.simulation.site, &conflicting));
  EXPECT_EQ(verdict_of(html), "FAIL");
  EXPECT_NE(html.find("conflicting (ranges from two places: moved during the drive, or ids "
                      "swapped)"),
            std::string::npos);
  EXPECT_NE(html.find("FAIL: ranges from two places, also "), std::string::npos);
  EXPECT_NE(html.find("1 conflicting"), std::string::npos);
}

TEST(Report, ALongDriveIsThinnedForDrawingOnly) {
  const testing::SyntheticSurvey big = testing::make_synthetic_survey(200000);
  ReportInput input = input_for(big.drive, big.site, &big.survey);
  ReportOptions options;
  const std::string html = render_report_html(input, options);
  // Every range plot draws at most max_plot_points points and curve vertices.
  // Found with find(), not std::regex: libstdc++'s regex recurses once per
  // character, and a plot's 100 kB overflowed the stack under ASan.
  const std::string open = "<svg class=\"range-plot\"";
  std::size_t plots = 0;
  for (std::size_t at = html.find(open); at != std::string::npos; at = html.find(open, at + 1)) {
    const std::size_t end = html.find("</svg>", at);
    ASSERT_NE(end, std::string::npos);
    const std::string svg = html.substr(at, end + 6 - at);
    const std::size_t dots = count_of(svg, "h0");
    const std::size_t path = svg.find("class=\"curve\"");
    ASSERT_NE(path, std::string::npos);
    const std::size_t curve_begin = svg.rfind("<path d=\"", path);
    const std::string curve = svg.substr(curve_begin, path - curve_begin);
    const std::size_t vertices = count_of(curve, " ") / 2 + 1;
    EXPECT_LE(dots + vertices, options.max_plot_points + 10) << "plot " << plots;
    EXPECT_GE(dots, 500U);
    ++plots;
  }
  EXPECT_EQ(plots, 30U);
  // The counts come from every range, not the drawn ones.
  std::size_t used = 0;
  for (const RangeResult& r : big.survey.ranges) {
    used += r.use == RangeUse::kUsed ? 1 : 0;
  }
  EXPECT_NE(html.find("Residuals of all " + grouped(used) + " used ranges"), std::string::npos);
  EXPECT_NE(html.find("ranges</dt><dd>" + grouped(big.drive.ranges.size()) + ": "),
            std::string::npos);
  EXPECT_LT(html.size(), 5U * 1000 * 1000);
}

}  // namespace
}  // namespace lprcal

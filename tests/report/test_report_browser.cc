// The report in a real browser (Debian's chromium, headless): the page
// renders to a 1280 px screenshot that is not blank, and the DOM the browser
// built has the map, one range plot per transponder and the verdict. Then the
// sizes that matter: a 10^6-cycle drive's report stays under 5 MB and renders
// in under 5 s. And `lprcal report` against a real lprcald, for every
// calibration it holds.
//
// Without chromium the browser tests skip, unless CI=true, where they fail.

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <regex>
#include <set>
#include <string>
#include <vector>

#include "browser.h"
#include "control_server.h"
#include "lprcal/io.h"
#include "lprcal/report.h"
#include "support/process.h"
#include "synthetic.h"

namespace lprcal {
namespace {

using std::chrono::seconds;

const std::string kBin = LPRCAL_BIN_DIR;
const std::string kOutput = LPRCAL_REPORT_TEST_OUTPUT;  // screenshots land here

std::string verdict_of(const std::string& dom) {
  std::smatch match;
  static const std::regex verdict("id=\"verdict\"[^>]*><span class=\"word\">([A-Z]+)</span>");
  return std::regex_search(dom, match, verdict) ? match[1].str() : "";
}

// Skips (or fails under CI=true) when there is no browser.
#define REQUIRE_CHROMIUM(chromium)                                                       \
  do {                                                                                   \
    if ((chromium).empty()) {                                                            \
      if (testing::browser_required()) {                                                 \
        FAIL() << "chromium is not installed and CI=true (scripts/install-deps.sh)";     \
      }                                                                                  \
      GTEST_SKIP() << "chromium is not installed (scripts/install-deps.sh installs it)"; \
    }                                                                                    \
  } while (false)

struct Rendered {
  double screenshot_seconds = 0.0;
  std::string dom;
};

// Screenshot and DOM of `html`, each checked: the PNG is width x height and
// shows a page (many colours, a fair share of ink), the DOM has the report's parts.
Rendered expect_rendered(const std::string& chromium, const std::string& html,
                         const std::string& png, std::size_t transponders,
                         const std::string& verdict, int height = 2000) {
  constexpr int kWidth = 1280;
  Rendered rendered;
  const testing::BrowserRun shot = testing::screenshot(chromium, html, png, kWidth, height);
  rendered.screenshot_seconds = shot.seconds;
  EXPECT_EQ(shot.exit_code, 0) << shot.err;
  testing::Image image;
  const std::string problem = testing::read_png(png, &image);
  EXPECT_EQ(problem, "");
  EXPECT_EQ(image.width, kWidth);
  EXPECT_EQ(image.height, height);
  if (problem.empty()) {
    std::vector<bool> seen(1 << 24, false);
    std::size_t colours = 0;
    std::size_t ink = 0;
    const std::size_t pixels = image.rgb.size() / 3;
    for (std::size_t p = 0; p < pixels; ++p) {
      const std::uint32_t c = (static_cast<std::uint32_t>(image.rgb[3 * p]) << 16) |
                              (static_cast<std::uint32_t>(image.rgb[3 * p + 1]) << 8) |
                              image.rgb[3 * p + 2];
      if (!seen[c]) {
        seen[c] = true;
        ++colours;
      }
      ink += c != 0xFFFFFF ? 1 : 0;
    }
    // A blank page is one colour; a page of text alone, a few dozen greys.
    EXPECT_GE(colours, 200U) << png;
    EXPECT_GE(static_cast<double>(ink) / static_cast<double>(pixels), 0.05) << png;
  }
  const testing::BrowserRun dom = testing::dump_dom(chromium, html);
  EXPECT_EQ(dom.exit_code, 0) << dom.err;
  rendered.dom = dom.out;
  EXPECT_EQ(testing::count_of(dom.out, "id=\"site-map\""), 1U);
  EXPECT_EQ(testing::count_of(dom.out, "class=\"range-plot\""), transponders);
  EXPECT_EQ(verdict_of(dom.out), verdict);
  return rendered;
}

class ReportBrowser : public ::testing::Test {
 protected:
  std::string chromium_ = testing::find_chromium();
  testing::TempDir dir_{"lprcal-report"};
};

// The loop simulation solved by `lprcal solve --report`; its screenshot is
// docs/report-loop.png (scripts/update-report-screenshots.sh copies it).
TEST_F(ReportBrowser, LoopSimulationReport) {
  REQUIRE_CHROMIUM(chromium_);
  const testing::CommandResult sim = testing::run_command(
      {kBin + "/lprcal", "simulate", "--kind", "loop", "--seed", "1", "--out", dir_.file("loop")});
  ASSERT_EQ(sim.exit_code, 0) << sim.err;
  const std::string html = dir_.file("loop/report.html");
  const testing::CommandResult solve =
      testing::run_command({kBin + "/lprcal", "solve", "--drive", dir_.file("loop/drive.csv"),
                            "--site", dir_.file("loop/site.toml"), "--out",
                            dir_.file("loop/table.csv"), "--report", html, "--quiet"},
                           seconds(300));
  ASSERT_EQ(solve.exit_code, 0) << solve.out << solve.err;
  const std::size_t transponders = read_table_csv(dir_.file("loop/table.csv")).size();
  ASSERT_EQ(transponders, 30U);
  // Tall enough for the docs to show the map, the table, the residuals and
  // the first range plots.
  const std::string png = kOutput + "/report-loop.png";
  const Rendered rendered = expect_rendered(chromium_, html, png, transponders, "PASS", 3700);
  // The table as the browser shows it: a row per transponder.
  EXPECT_EQ(testing::count_of(rendered.dom, "<td class=\"check\">pass"), transponders);
  std::printf("loop report: %ju bytes, screenshot %.2f s -> %s\n",
              static_cast<std::uintmax_t>(std::filesystem::file_size(html)),
              rendered.screenshot_seconds, png.c_str());
}

// The real asynchronous Plaza1 drive (tests/data/plaza1) solved with its
// odometry and the range scale, aligned to the surveyed tags; its screenshot
// is docs/report-plaza1.png (scripts/update-report-screenshots.sh).
TEST_F(ReportBrowser, Plaza1ValidationReport) {
  REQUIRE_CHROMIUM(chromium_);
  // Relative, so the report's provenance (and the screenshot in docs/) does
  // not show the path of whichever checkout ran the test.
  const std::string data =
      std::filesystem::relative(std::string(LPRCAL_SOURCE_DIR) + "/tests/data/plaza1").string();
  const std::string html = dir_.file("plaza1.html");
  const testing::CommandResult solve = testing::run_command(
      {kBin + "/lprcal", "solve", "--drive", data + "/drive.csv", "--site", data + "/site.toml",
       "--odometry", data + "/odometry.csv", "--range-scale", "--align", data + "/align.csv",
       "--out", dir_.file("plaza1.csv"), "--report", html, "--quiet"},
      seconds(120));
  ASSERT_EQ(solve.exit_code, 0) << solve.out << solve.err;
  const std::string png = kOutput + "/report-plaza1.png";
  const Rendered rendered = expect_rendered(chromium_, html, png, 4, "PASS", 3000);
  // The scale estimate is shown, and the ranges are plotted over time.
  EXPECT_EQ(testing::count_of(rendered.dom, "<td>range scale</td><td>all transponders</td>"), 1U);
  EXPECT_GE(testing::count_of(rendered.dom, "time (s)"), 4U);
  std::printf("plaza1 report: %ju bytes, screenshot %.2f s -> %s\n",
              static_cast<std::uintmax_t>(std::filesystem::file_size(html)),
              rendered.screenshot_seconds, png.c_str());
}

// On paper: the print stylesheet lays the report out on A4 pages.
TEST_F(ReportBrowser, PrintsToPaper) {
  REQUIRE_CHROMIUM(chromium_);
  const testing::SyntheticSurvey survey = testing::make_synthetic_survey(20000);
  ReportInput input;
  input.drive = &survey.drive;
  input.site = &survey.site;
  input.survey = &survey.survey;
  const std::string html = dir_.file("print.html");
  write_file_atomic(html, render_report_html(input));
  const std::string pdf = dir_.file("print.pdf");
  const testing::BrowserRun run =
      testing::run_chromium(chromium_, html, {"--no-pdf-header-footer", "--print-to-pdf=" + pdf});
  ASSERT_EQ(run.exit_code, 0) << run.err;
  const std::string text = testing::read_text(pdf);
  ASSERT_EQ(text.rfind("%PDF-", 0), 0U);
  // The page tree's count: one transponder's plots a row, 30 of them, so
  // several pages, but not one per plot.
  std::size_t pages = 0;
  static const std::regex count("/Count ([0-9]+)");
  for (auto it = std::sregex_iterator(text.begin(), text.end(), count);
       it != std::sregex_iterator(); ++it) {
    pages = std::max<std::size_t>(pages, std::stoul((*it)[1].str()));
  }
  EXPECT_GE(pages, 4U);
  EXPECT_LE(pages, 30U);
  std::printf("printed: %zu A4 pages\n", pages);
}

// The limits: a 10^6-cycle drive's report under 5 MB, rendered in under 5 s.
// The drive and its survey are synthetic (no solve); the report is the real one.
TEST_F(ReportBrowser, MillionCycleDriveStaysSmallAndFast) {
  REQUIRE_CHROMIUM(chromium_);
  constexpr std::int64_t kCycles = 1000000;
  const auto made = std::chrono::steady_clock::now();
  const testing::SyntheticSurvey big = testing::make_synthetic_survey(kCycles);
  ReportInput input;
  input.drive = &big.drive;
  input.site = &big.site;
  input.survey = &big.survey;
  input.provenance.drive = "synthetic, 10^6 cycles";
  const auto started = std::chrono::steady_clock::now();
  const std::string html = render_report_html(input);
  const double render_seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  const double made_seconds = std::chrono::duration<double>(started - made).count();
  const std::string path = dir_.file("million.html");
  write_file_atomic(path, html);
  EXPECT_LT(html.size(), 5U * 1000 * 1000);

  // The browser's own start-up, on a page with nothing in it, for comparison.
  write_file_atomic(dir_.file("empty.html"), "<!DOCTYPE html><html><body></body></html>\n");
  const testing::BrowserRun empty =
      testing::screenshot(chromium_, dir_.file("empty.html"), dir_.file("empty.png"), 1280, 2000);
  ASSERT_EQ(empty.exit_code, 0) << empty.err;
  const Rendered rendered =
      expect_rendered(chromium_, path, kOutput + "/report-million.png", 30, "PASS");
  const double page_seconds = rendered.screenshot_seconds - empty.seconds;
  std::printf(
      "10^6 cycles, %zu ranges: synthetic drive %.1f s, report %.2f s, %zu bytes; chromium "
      "screenshot %.2f s (an empty page %.2f s: the report itself %.2f s)\n",
      big.drive.ranges.size(), made_seconds, render_seconds, html.size(),
      rendered.screenshot_seconds, empty.seconds, page_seconds);
  RecordProperty("report_bytes", std::to_string(html.size()));
  RecordProperty("screenshot_seconds", std::to_string(rendered.screenshot_seconds));
  RecordProperty("empty_page_seconds", std::to_string(empty.seconds));
  // The page itself renders in under 5 s; the browser's start-up (a few
  // seconds on a loaded machine) is not the report's.
  EXPECT_LT(page_seconds, 5.0);
  EXPECT_LT(rendered.screenshot_seconds, 30.0) << "browser start-up alone took " << empty.seconds;
}

// `lprcal report` for every calibration lprcald holds: one that converged,
// one that failed before the solver had a survey. The drive is imported, so
// no unit is needed; the bus points at a port nothing listens on.
class ReportFromDaemon : public ::testing::Test {
 protected:
  void SetUp() override {
    const testing::CommandResult sim = testing::run_command(
        {kBin + "/lprcal", "simulate", "--kind", "seed", "--seed", "3", "--out", dir_.file("sim")});
    ASSERT_EQ(sim.exit_code, 0) << sim.err;
    socket_ = dir_.file("control.sock");
    testing::write_text(
        dir_.file("lprcald.toml"),
        "[bus]\nkind = \"modbus-tcp\"\nmodbus_host = \"127.0.0.1\"\nmodbus_port = " +
            std::to_string(testing::free_tcp_port()) +
            "\nreopen_min_ms = 200\nreopen_max_ms = 2000\n[site]\nfile = \"" +
            dir_.file("sim/site.toml") + "\"\n[storage]\ndatabase = \"" + dir_.file("lprcal.db") +
            "\"\n[control]\nsocket = \"" + socket_ + "\"\n[recording]\ncoverage_interval_s = 0\n");
    daemon_ = testing::ChildProcess({kBin + "/lprcald", "--config", dir_.file("lprcald.toml")},
                                    dir_.file("daemon.log"));
    ASSERT_TRUE(testing::wait_until(
        [&] {
          try {
            return control_request(socket_, {{"cmd", "status"}}, 500).value("ok", false);
          } catch (const std::exception&) {
            return false;
          }
        },
        seconds(10)))
        << testing::read_text(dir_.file("daemon.log"));
  }

  void TearDown() override { daemon_.stop(); }

  testing::CommandResult client(std::vector<std::string> args) {
    args.insert(args.begin(), kBin + "/lprcal");
    args.push_back("--socket");
    args.push_back(socket_);
    return testing::run_command(args, seconds(120));
  }

  testing::TempDir dir_{"lprcal-report-daemon"};
  std::string socket_;
  testing::ChildProcess daemon_;
};

TEST_F(ReportFromDaemon, ReportsEveryCalibrationItHolds) {
  // A name with markup: the report must show it as text.
  const testing::CommandResult import =
      client({"import", dir_.file("sim/drive.csv"), "--name", "north <yard> & \"bay 3\""});
  ASSERT_EQ(import.exit_code, 0) << import.err;
  const testing::CommandResult calibrate = client({"calibrate"});
  ASSERT_EQ(calibrate.exit_code, 0) << calibrate.out << calibrate.err;
  // A drive without the site's known transponders: the solver refuses the
  // input, and the calibration fails with no survey at all.
  testing::write_text(dir_.file("stranger.csv"),
                      "cycle,transponder,range_m\n1,901,10.0\n1,902,11.0\n1,903,12.0\n"
                      "2,901,10.5\n2,902,11.5\n2,903,12.5\n");
  ASSERT_EQ(client({"import", dir_.file("stranger.csv")}).exit_code, 0);
  const testing::CommandResult failed = client({"calibrate"});
  ASSERT_EQ(failed.exit_code, 1) << failed.out << failed.err;

  const testing::CommandResult list = client({"calibrations", "--json"});
  ASSERT_EQ(list.exit_code, 0) << list.err;
  const nlohmann::json calibrations = nlohmann::json::parse(list.out);
  ASSERT_EQ(calibrations.size(), 2U);
  const std::string chromium = testing::find_chromium();
  std::set<std::string> states;
  for (const nlohmann::json& c : calibrations) {
    const std::string id = std::to_string(c.value("id", 0));
    const std::string state = c.value("state", "");
    states.insert(state);
    SCOPED_TRACE("calibration " + id + " (" + state + ")");
    const std::string html = dir_.file("report-" + id + ".html");
    const testing::CommandResult report = client({"report", "--calibration", id, "--out", html});
    ASSERT_EQ(report.exit_code, 0) << report.out << report.err;
    const std::string text = testing::read_text(html);
    const std::string verdict = state == "done" ? "PASS" : "FAIL";
    EXPECT_EQ(verdict_of(text), verdict);
    EXPECT_NE(text.find("lprcald calibration " + id + " (" + state + ")"), std::string::npos);
    // One range plot per transponder of the calibration's drive.
    const std::string drive =
        state == "done" ? dir_.file("sim/drive.csv") : dir_.file("stranger.csv");
    std::set<int> ids;
    for (const RangeMeasurement& r : read_drive_csv(drive).ranges) {
      ids.insert(r.transponder);
    }
    EXPECT_EQ(testing::count_of(text, "class=\"range-plot\""), ids.size());
    if (state == "done") {
      EXPECT_EQ(text.find("<yard>"), std::string::npos);
      EXPECT_NE(text.find("north &lt;yard&gt; &amp; &quot;bay 3&quot;"), std::string::npos);
      // The stored survey carries the per-range results: the residuals are drawn.
      EXPECT_NE(text.find("Residuals of all "), std::string::npos);
      if (!chromium.empty()) {
        expect_rendered(chromium, html, dir_.file("report-" + id + ".png"), ids.size(), "PASS");
      }
    } else {
      EXPECT_NE(text.find("no survey: calibration " + id + " failed"), std::string::npos);
    }
  }
  EXPECT_EQ(states, (std::set<std::string>{"done", "failed"}));

  // No such calibration: refused by the daemon, exit 1.
  const testing::CommandResult missing =
      client({"report", "--calibration", "99", "--out", dir_.file("none.html")});
  EXPECT_EQ(missing.exit_code, 1);
  EXPECT_NE(missing.err.find("no calibration 99"), std::string::npos) << missing.err;
  EXPECT_FALSE(std::filesystem::exists(dir_.file("none.html")));
}

}  // namespace
}  // namespace lprcal

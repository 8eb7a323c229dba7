// `lprcal solve --report` as the site engineer runs it: the report is one
// more output of the solve, written with the others or not at all; a refused
// survey still gets its report (it says why); --previous is checked before
// the solve.

#include <gtest/gtest.h>

#include <filesystem>
#include <string>
#include <vector>

#include "browser.h"
#include "support/process.h"

namespace lprcal {
namespace {

using std::chrono::seconds;

const std::string kLprcal = std::string(LPRCAL_BIN_DIR) + "/lprcal";

class ReportCli : public ::testing::Test {
 protected:
  void SetUp() override {
    const testing::CommandResult sim = testing::run_command(
        {kLprcal, "simulate", "--kind", "seed", "--seed", "2", "--out", dir_.file("seed")});
    ASSERT_EQ(sim.exit_code, 0) << sim.err;
  }

  testing::CommandResult solve(const std::vector<std::string>& extra) {
    std::vector<std::string> argv = {kLprcal,   "solve",
                                     "--drive", dir_.file("seed/drive.csv"),
                                     "--site",  dir_.file("seed/site.toml"),
                                     "--out",   dir_.file("table.csv"),
                                     "--quiet"};
    argv.insert(argv.end(), extra.begin(), extra.end());
    return testing::run_command(argv, seconds(120));
  }

  bool exists(const std::string& name) { return std::filesystem::exists(dir_.file(name)); }

  testing::TempDir dir_{"lprcal-report-cli"};
};

TEST_F(ReportCli, WritesTheReportWithTheTable) {
  const testing::CommandResult run = solve({"--report", dir_.file("report.html")});
  ASSERT_EQ(run.exit_code, 0) << run.err;
  ASSERT_TRUE(exists("table.csv"));
  const std::string html = testing::read_text(dir_.file("report.html"));
  EXPECT_EQ(html.rfind("<!DOCTYPE html>", 0), 0U);
  EXPECT_NE(html.find("<span class=\"word\">PASS</span>"), std::string::npos);
  EXPECT_EQ(testing::count_of(html, "class=\"range-plot\""), 20U);  // the seed site's 20

  // Compared with its own table, nothing moved.
  const testing::CommandResult again =
      solve({"--report", dir_.file("again.html"), "--previous", dir_.file("table.csv")});
  ASSERT_EQ(again.exit_code, 0) << again.err;
  EXPECT_NE(testing::read_text(dir_.file("again.html")).find("<strong>0 moved.</strong>"),
            std::string::npos);
}

// A survey the solver refuses: the seed site with every second range a gross
// error, as from a unit that garbles half its replies. Real drives that were
// refused served before (the straight track, then the seed site with every
// effect, seed 5), until the solver learnt to survey them; no solver should
// survey this one.
TEST_F(ReportCli, ARefusedSurveyGetsItsReportButNoTable) {
  const testing::CommandResult sim =
      testing::run_command({kLprcal, "simulate", "--kind", "seed", "--seed", "1", "--gross", "0.5",
                            "--out", dir_.file("refused")});
  ASSERT_EQ(sim.exit_code, 0) << sim.err;
  const testing::CommandResult run =
      testing::run_command({kLprcal, "solve", "--drive", dir_.file("refused/drive.csv"), "--site",
                            dir_.file("refused/site.toml"), "--out", dir_.file("table.csv"),
                            "--report", dir_.file("report.html"), "--quiet"},
                           seconds(120));
  ASSERT_EQ(run.exit_code, 1) << run.out << run.err;
  EXPECT_NE(run.err.find("no table written (the report says why)"), std::string::npos) << run.err;
  EXPECT_FALSE(exists("table.csv"));
  const std::string html = testing::read_text(dir_.file("report.html"));
  EXPECT_NE(html.find("<span class=\"word\">FAIL</span><span>the solver refused the survey"),
            std::string::npos);
}

TEST_F(ReportCli, ABadPreviousTableIsBadInputBeforeTheSolve) {
  const testing::CommandResult missing =
      solve({"--report", dir_.file("report.html"), "--previous", dir_.file("nope.csv")});
  EXPECT_EQ(missing.exit_code, 2);
  EXPECT_EQ(missing.err, "lprcal: " + dir_.file("nope.csv") + ": No such file or directory\n");
  EXPECT_EQ(missing.out, "") << "no solve summary: refused before solving";
  testing::write_text(dir_.file("bad.csv"), "transponder,x_m,y_m,status\n1,2,3,moved\n");
  const testing::CommandResult bad =
      solve({"--report", dir_.file("report.html"), "--previous", dir_.file("bad.csv")});
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_EQ(bad.err, "lprcal: " + dir_.file("bad.csv") +
                         ":2: field 'status': expected known, ok, poor, unobservable, "
                         "ambiguous or conflicting, got 'moved'\n");
  EXPECT_FALSE(exists("table.csv"));
  EXPECT_FALSE(exists("report.html"));
}

TEST_F(ReportCli, AReportThatCannotBeWrittenLeavesNoTable) {
  const testing::CommandResult run = solve({"--report", dir_.file("missing/report.html")});
  EXPECT_EQ(run.exit_code, 3);
  EXPECT_NE(run.err.find("missing/report.html"), std::string::npos) << run.err;
  EXPECT_FALSE(exists("table.csv")) << "outputs are written all or none";
}

}  // namespace
}  // namespace lprcal

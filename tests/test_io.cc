// The file formats of docs/formats.md: every reader rule has a test that
// pins the exact file, line, field and message of the error it raises.

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <optional>
#include <sstream>
#include <string>
#include <system_error>
#include <vector>

#include "lprcal/drive.h"
#include "lprcal/error.h"
#include "lprcal/io.h"
#include "lprcal/site.h"
#include "lprcal/survey.h"

namespace lprcal {
namespace {

namespace fs = std::filesystem;

// Runs `action`, which must throw an InputError, and checks every part of it.
void ExpectInputError(const std::function<void()>& action, const std::string& file, int line,
                      const std::string& field, const std::string& message) {
  try {
    action();
  } catch (const InputError& error) {
    EXPECT_EQ(error.file(), file);
    EXPECT_EQ(error.line(), line);
    EXPECT_EQ(error.field(), field);
    EXPECT_EQ(std::string(error.what()), message);
    EXPECT_EQ(std::string(error.what()).find_first_of("\r\n"), std::string::npos)
        << "message is not one line";
    return;
  }
  ADD_FAILURE() << "no InputError thrown, expected: " << message;
}

#define EXPECT_INPUT_ERROR(statement, file, line, field, message)             \
  do {                                                                        \
    SCOPED_TRACE(#statement);                                                 \
    ExpectInputError([&] { (void)(statement); }, file, line, field, message); \
  } while (false)

bool SameOrBothNan(double a, double b) {
  return (std::isnan(a) && std::isnan(b)) || a == b;
}

// A fresh directory per test: ctest runs tests in parallel processes.
class IoFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() / ("lprcal_test_io_" + std::to_string(::getpid()) + "_" +
                                        info->test_suite_name() + "_" + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string path(const std::string& name) const { return (dir_ / name).string(); }

  static std::string Slurp(const std::string& file) {
    std::ifstream in(file, std::ios::binary);
    std::ostringstream content;
    content << in.rdbuf();
    return content.str();
  }

  static void Put(const std::string& file, const std::string& content) {
    std::ofstream out(file, std::ios::binary);
    out << content;
  }

  std::vector<std::string> Entries() const {
    std::vector<std::string> names;
    for (const auto& entry : fs::directory_iterator(dir_)) {
      names.push_back(entry.path().filename().string());
    }
    std::sort(names.begin(), names.end());
    return names;
  }

  fs::path dir_;
};

// ---------------------------------------------------------------- InputError

TEST(IoInputError, MessageNamesFileLineAndField) {
  const InputError error("drive.csv", 12, "range_m", "must be > 0 m, got '0'");
  EXPECT_STREQ(error.what(), "drive.csv:12: field 'range_m': must be > 0 m, got '0'");
  EXPECT_EQ(error.file(), "drive.csv");
  EXPECT_EQ(error.line(), 12);
  EXPECT_EQ(error.field(), "range_m");
}

TEST(IoInputError, MessageOmitsLineZeroAndEmptyField) {
  EXPECT_STREQ(InputError("drive.csv", 0, "", "drive has no ranges").what(),
               "drive.csv: drive has no ranges");
  EXPECT_STREQ(InputError("site.toml", 0, "site", "missing [site] table").what(),
               "site.toml: field 'site': missing [site] table");
  EXPECT_STREQ(InputError("drive.csv", 3, "", "bad row").what(), "drive.csv:3: bad row");
}

TEST(IoInputError, MessageIsOneLineEvenIfTheProblemIsNot) {
  const InputError error("a.csv", 2, "x\r", "first\nsecond");
  EXPECT_STREQ(error.what(), "a.csv:2: field 'x ': first second");
  EXPECT_EQ(error.field(), "x\r");  // the accessor keeps what the caller passed
}

// ----------------------------------------------------------------- drive CSV

TEST(IoDriveCsv, ParsesRequiredColumns) {
  const Drive drive = parse_drive_csv(
      "transponder,range_m,cycle\n"
      "7,12.5,1\n"
      "0,1e3,-4\n",
      "drive.csv");
  EXPECT_EQ(drive.source, "drive.csv");
  EXPECT_FALSE(drive.has_time);
  EXPECT_FALSE(drive.has_level);
  EXPECT_FALSE(drive.has_error_code);
  ASSERT_EQ(drive.ranges.size(), 2u);
  EXPECT_EQ(drive.ranges[0].transponder, 7);
  EXPECT_EQ(drive.ranges[0].range_m, 12.5);
  EXPECT_EQ(drive.ranges[0].cycle, 1);
  EXPECT_TRUE(std::isnan(drive.ranges[0].time_s));
  EXPECT_TRUE(std::isnan(drive.ranges[0].level_db));
  EXPECT_EQ(drive.ranges[0].error_code, 0);
  EXPECT_EQ(drive.ranges[0].source_line, 2);
  EXPECT_EQ(drive.ranges[1].transponder, 0);
  EXPECT_EQ(drive.ranges[1].range_m, 1000.0);
  EXPECT_EQ(drive.ranges[1].cycle, -4);
  EXPECT_EQ(drive.ranges[1].source_line, 3);
}

TEST(IoDriveCsv, ParsesOptionalColumnsInAnyOrderAndSetsFlags) {
  const Drive drive = parse_drive_csv(
      "error_code,level_db,time_s,cycle,range_m,transponder\n"
      "0,-61.5,10.25,3,40.125,2\n"
      "5,-80,10.5,4,0,2\n",
      "d.csv");
  EXPECT_TRUE(drive.has_time);
  EXPECT_TRUE(drive.has_level);
  EXPECT_TRUE(drive.has_error_code);
  ASSERT_EQ(drive.ranges.size(), 2u);
  EXPECT_EQ(drive.ranges[0].time_s, 10.25);
  EXPECT_EQ(drive.ranges[0].level_db, -61.5);
  EXPECT_EQ(drive.ranges[0].error_code, 0);
  EXPECT_EQ(drive.ranges[0].range_m, 40.125);
  EXPECT_EQ(drive.ranges[1].error_code, 5);
  EXPECT_EQ(drive.ranges[1].range_m, 0.0);
}

TEST(IoDriveCsv, SkipsCommentsAndBlankLinesAndCountsThemInLineNumbers) {
  const Drive drive = parse_drive_csv(
      "# exported by unit 4\r\n"
      "\r\n"
      "  # indented comment\r\n"
      "transponder,range_m,cycle\r\n"
      "   \t\r\n"
      "1,10,1\r\n"
      "# between rows\r\n"
      "2,20,1",  // no newline at the end
      "d.csv");
  ASSERT_EQ(drive.ranges.size(), 2u);
  EXPECT_EQ(drive.ranges[0].source_line, 6);
  EXPECT_EQ(drive.ranges[1].source_line, 8);
  EXPECT_EQ(drive.ranges[1].range_m, 20.0);
}

TEST(IoDriveCsv, TrimsSpacesAroundFieldsAndNames) {
  const Drive drive = parse_drive_csv(" transponder , range_m\t,cycle \n 3 ,\t7.5 , 9 \n", "d");
  ASSERT_EQ(drive.ranges.size(), 1u);
  EXPECT_EQ(drive.ranges[0].transponder, 3);
  EXPECT_EQ(drive.ranges[0].range_m, 7.5);
  EXPECT_EQ(drive.ranges[0].cycle, 9);
}

TEST(IoDriveCsv, IgnoresUnknownColumns) {
  const Drive drive =
      parse_drive_csv("operator,transponder,range_m,cycle,note\nanna,3,7.5,9,not a number\n", "d");
  ASSERT_EQ(drive.ranges.size(), 1u);
  EXPECT_EQ(drive.ranges[0].range_m, 7.5);
}

TEST(IoDriveCsv, StripsUtf8ByteOrderMark) {
  const Drive drive = parse_drive_csv("\xEF\xBB\xBFtransponder,range_m,cycle\n3,7.5,9\n", "d");
  ASSERT_EQ(drive.ranges.size(), 1u);
}

TEST(IoDriveCsv, EmptyTimeOrLevelIsNotGiven) {
  const Drive drive =
      parse_drive_csv("transponder,range_m,cycle,time_s,level_db\n3,7.5,9,,\n", "d");
  ASSERT_EQ(drive.ranges.size(), 1u);
  EXPECT_TRUE(std::isnan(drive.ranges[0].time_s));
  EXPECT_TRUE(std::isnan(drive.ranges[0].level_db));
}

TEST(IoDriveCsv, RejectsDuplicateHeaderColumn) {
  EXPECT_INPUT_ERROR(parse_drive_csv("#c\ntransponder,range_m,cycle,range_m\n1,2,3,4\n", "d.csv"),
                     "d.csv", 2, "range_m",
                     "d.csv:2: field 'range_m': column appears twice in the header");
}

TEST(IoDriveCsv, RejectsHeaderColumnWithoutName) {
  EXPECT_INPUT_ERROR(parse_drive_csv("transponder,range_m,,cycle\n", "d.csv"), "d.csv", 1, "",
                     "d.csv:1: column 3 of the header has no name");
}

TEST(IoDriveCsv, RejectsMissingRequiredColumn) {
  EXPECT_INPUT_ERROR(parse_drive_csv("\nrange_m,cycle\n2,3\n", "d.csv"), "d.csv", 2, "transponder",
                     "d.csv:2: field 'transponder': required column is missing from the header");
  EXPECT_INPUT_ERROR(parse_drive_csv("transponder,cycle\n2,3\n", "d.csv"), "d.csv", 1, "range_m",
                     "d.csv:1: field 'range_m': required column is missing from the header");
  EXPECT_INPUT_ERROR(parse_drive_csv("transponder,range_m\n2,3\n", "d.csv"), "d.csv", 1, "cycle",
                     "d.csv:1: field 'cycle': required column is missing from the header (an "
                     "asynchronous drive gives time_s instead)");
}

TEST(IoDriveCsv, RejectsRowWithWrongNumberOfFields) {
  EXPECT_INPUT_ERROR(parse_drive_csv("transponder,range_m,cycle\n1,2,3\n1,2,3,4\n", "d.csv"),
                     "d.csv", 3, "", "d.csv:3: expected 3 fields as in the header (line 1), got 4");
  EXPECT_INPUT_ERROR(parse_drive_csv("transponder,range_m,cycle\n1,2\n", "d.csv"), "d.csv", 2, "",
                     "d.csv:2: expected 3 fields as in the header (line 1), got 2");
}

TEST(IoDriveCsv, RejectsNonNumericRange) {
  const std::string header = "transponder,range_m,cycle\n";
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "1,abc,3\n", "d.csv"), "d.csv", 2, "range_m",
                     "d.csv:2: field 'range_m': expected a number, got 'abc'");
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "1,12.5m,3\n", "d.csv"), "d.csv", 2, "range_m",
                     "d.csv:2: field 'range_m': expected a number, got '12.5m'");
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "1,0x10,3\n", "d.csv"), "d.csv", 2, "range_m",
                     "d.csv:2: field 'range_m': expected a number, got '0x10'");
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "1,1 2,3\n", "d.csv"), "d.csv", 2, "range_m",
                     "d.csv:2: field 'range_m': expected a number, got '1 2'");
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "1,,3\n", "d.csv"), "d.csv", 2, "range_m",
                     "d.csv:2: field 'range_m': missing value");
}

TEST(IoDriveCsv, RejectsNegativeOrZeroRange) {
  const std::string header = "transponder,range_m,cycle\n";
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "1,-2.5,3\n", "d.csv"), "d.csv", 2, "range_m",
                     "d.csv:2: field 'range_m': must be > 0 m, got '-2.5'");
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "1,0,3\n", "d.csv"), "d.csv", 2, "range_m",
                     "d.csv:2: field 'range_m': must be > 0 m, got '0'");
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "1,-0.0,3\n", "d.csv"), "d.csv", 2, "range_m",
                     "d.csv:2: field 'range_m': must be > 0 m, got '-0.0'");
}

TEST(IoDriveCsv, RejectsNonFiniteRange) {
  const std::string header = "transponder,range_m,cycle\n";
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "1,inf,3\n", "d.csv"), "d.csv", 2, "range_m",
                     "d.csv:2: field 'range_m': expected a finite number, got 'inf'");
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "1,nan,3\n", "d.csv"), "d.csv", 2, "range_m",
                     "d.csv:2: field 'range_m': expected a finite number, got 'nan'");
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "1,1e999,3\n", "d.csv"), "d.csv", 2, "range_m",
                     "d.csv:2: field 'range_m': number out of range, got '1e999'");
}

TEST(IoDriveCsv, RangeRejectedByTheUnitMayBeZeroButNotNegativeOrMissing) {
  const std::string header = "transponder,range_m,cycle,error_code\n";
  const Drive drive = parse_drive_csv(header + "1,0,3,2\n", "d.csv");
  ASSERT_EQ(drive.ranges.size(), 1u);
  EXPECT_EQ(drive.ranges[0].error_code, 2);
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "1,-1,3,2\n", "d.csv"), "d.csv", 2, "range_m",
                     "d.csv:2: field 'range_m': must be >= 0 m, got '-1'");
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "1,,3,2\n", "d.csv"), "d.csv", 2, "range_m",
                     "d.csv:2: field 'range_m': missing value");
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "1,0,3,0\n", "d.csv"), "d.csv", 2, "range_m",
                     "d.csv:2: field 'range_m': must be > 0 m, got '0'");
}

TEST(IoDriveCsv, RejectsBadTransponderId) {
  const std::string header = "transponder,range_m,cycle\n";
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "-1,2,3\n", "d.csv"), "d.csv", 2, "transponder",
                     "d.csv:2: field 'transponder': must be between 0 and 2147483647, got '-1'");
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "2147483648,2,3\n", "d.csv"), "d.csv", 2,
                     "transponder",
                     "d.csv:2: field 'transponder': must be between 0 and 2147483647, got "
                     "'2147483648'");
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "7.0,2,3\n", "d.csv"), "d.csv", 2, "transponder",
                     "d.csv:2: field 'transponder': expected an integer, got '7.0'");
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "+7,2,3\n", "d.csv"), "d.csv", 2, "transponder",
                     "d.csv:2: field 'transponder': expected an integer, got '+7'");
  EXPECT_INPUT_ERROR(parse_drive_csv(header + ",2,3\n", "d.csv"), "d.csv", 2, "transponder",
                     "d.csv:2: field 'transponder': missing value");
  const Drive drive = parse_drive_csv(header + "2147483647,2,3\n", "d.csv");
  EXPECT_EQ(drive.ranges[0].transponder, 2147483647);
}

TEST(IoDriveCsv, RejectsBadCycle) {
  const std::string header = "transponder,range_m,cycle\n";
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "1,2,3.5\n", "d.csv"), "d.csv", 2, "cycle",
                     "d.csv:2: field 'cycle': expected an integer, got '3.5'");
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "1,2,9223372036854775808\n", "d.csv"), "d.csv", 2,
                     "cycle",
                     "d.csv:2: field 'cycle': integer out of range, got '9223372036854775808'");
  const Drive drive = parse_drive_csv(header + "1,2,9223372036854775807\n", "d.csv");
  EXPECT_EQ(drive.ranges[0].cycle, std::numeric_limits<std::int64_t>::max());
}

TEST(IoDriveCsv, RejectsBadOptionalValues) {
  const std::string header = "transponder,range_m,cycle,time_s,level_db,error_code\n";
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "1,2,3,inf,-60,0\n", "d.csv"), "d.csv", 2, "time_s",
                     "d.csv:2: field 'time_s': expected a finite number, got 'inf'");
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "1,2,3,4,loud,0\n", "d.csv"), "d.csv", 2, "level_db",
                     "d.csv:2: field 'level_db': expected a number, got 'loud'");
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "1,2,3,4,-60,-1\n", "d.csv"), "d.csv", 2,
                     "error_code",
                     "d.csv:2: field 'error_code': must be between 0 and 2147483647, got '-1'");
  EXPECT_INPUT_ERROR(parse_drive_csv(header + "1,2,3,4,-60,\n", "d.csv"), "d.csv", 2, "error_code",
                     "d.csv:2: field 'error_code': missing value");
}

TEST(IoDriveCsv, QuotesAtMostFortyCharactersOfABadValue) {
  const std::string garbage(100, 'x');
  EXPECT_INPUT_ERROR(
      parse_drive_csv("transponder,range_m,cycle\n1," + garbage + ",3\n", "d.csv"), "d.csv", 2,
      "range_m",
      "d.csv:2: field 'range_m': expected a number, got '" + std::string(40, 'x') + "...'");
}

TEST(IoDriveCsv, RejectsDriveWithoutRanges) {
  EXPECT_INPUT_ERROR(parse_drive_csv("transponder,range_m,cycle\n# nothing\n\n", "d.csv"), "d.csv",
                     0, "", "d.csv: drive has no ranges");
  EXPECT_INPUT_ERROR(parse_drive_csv("", "d.csv"), "d.csv", 0, "", "d.csv: drive has no ranges");
  EXPECT_INPUT_ERROR(parse_drive_csv("# only\n\n", "d.csv"), "d.csv", 0, "",
                     "d.csv: drive has no ranges");
}

TEST(IoDriveCsv, RejectsTransponderTwiceInOneCycle) {
  std::string text = "transponder,range_m,cycle\n";
  for (int line = 2; line < 30; ++line) {
    text += std::to_string(line) + ",10," + std::to_string(line % 3) + "\n";
  }
  text += "7,10,12\n";  // line 30
  text += "7,11,13\n";  // another cycle: fine
  text += "7,12,12\n";  // line 32
  EXPECT_INPUT_ERROR(parse_drive_csv(text, "d.csv"), "d.csv", 32, "transponder",
                     "d.csv:32: field 'transponder': transponder 7 appears twice in cycle 12 "
                     "(first on line 30)");
}

TEST(IoDriveCsv, ReportsTheFirstBadLine) {
  EXPECT_INPUT_ERROR(parse_drive_csv("transponder,range_m,cycle\n1,2,3\n1,x,4\n1,y,5\n", "d.csv"),
                     "d.csv", 3, "range_m", "d.csv:3: field 'range_m': expected a number, got 'x'");
}

TEST(IoDriveCsv, RoundTripsThroughFormatDriveCsv) {
  Drive drive;
  drive.source = "sim";
  drive.has_time = true;
  drive.has_level = true;
  drive.has_error_code = true;
  drive.ranges = {
      {.transponder = 3,
       .range_m = 12.3456,
       .cycle = 0,
       .time_s = 0.0,
       .level_db = -60.5,
       .error_code = 0,
       .source_line = 0},
      {.transponder = 4,
       .range_m = 123.0001,
       .cycle = 0,
       .time_s = 0.0,
       .level_db = -71.0,
       .error_code = 0,
       .source_line = 0},
      {.transponder = 3,
       .range_m = 0.0,
       .cycle = 1,
       .time_s = kNotGiven,
       .level_db = kNotGiven,
       .error_code = 9,
       .source_line = 0},
      {.transponder = 2147483647,
       .range_m = 5.5,
       .cycle = -7,
       .time_s = 1234.5678,
       .level_db = -0.5,
       .error_code = 0,
       .source_line = 0},
  };
  const std::string text = format_drive_csv(drive);
  EXPECT_EQ(text,
            "cycle,transponder,range_m,time_s,level_db,error_code\n"
            "0,3,12.3456,0.0000,-60.5,0\n"
            "0,4,123.0001,0.0000,-71.0,0\n"
            "1,3,0.0000,,,9\n"
            "-7,2147483647,5.5000,1234.5678,-0.5,0\n");
  const Drive back = parse_drive_csv(text, "again.csv");
  EXPECT_EQ(back.source, "again.csv");
  EXPECT_TRUE(back.has_time);
  EXPECT_TRUE(back.has_level);
  EXPECT_TRUE(back.has_error_code);
  ASSERT_EQ(back.ranges.size(), drive.ranges.size());
  for (std::size_t i = 0; i < drive.ranges.size(); ++i) {
    SCOPED_TRACE(i);
    EXPECT_EQ(back.ranges[i].transponder, drive.ranges[i].transponder);
    EXPECT_EQ(back.ranges[i].range_m, drive.ranges[i].range_m);
    EXPECT_EQ(back.ranges[i].cycle, drive.ranges[i].cycle);
    EXPECT_TRUE(SameOrBothNan(back.ranges[i].time_s, drive.ranges[i].time_s));
    EXPECT_TRUE(SameOrBothNan(back.ranges[i].level_db, drive.ranges[i].level_db));
    EXPECT_EQ(back.ranges[i].error_code, drive.ranges[i].error_code);
    EXPECT_EQ(back.ranges[i].source_line, static_cast<int>(i) + 2);
  }
}

TEST(IoDriveCsv, FormatWritesOnlyTheColumnsTheDriveHas) {
  Drive drive;
  drive.ranges = {{.transponder = 1, .range_m = 2.0, .cycle = 3}};
  EXPECT_EQ(format_drive_csv(drive), "cycle,transponder,range_m\n3,1,2.0000\n");
  drive.has_level = true;
  drive.ranges[0].level_db = -59.96;
  EXPECT_EQ(format_drive_csv(drive), "cycle,transponder,range_m,level_db\n3,1,2.0000,-60.0\n");
}

TEST_F(IoFiles, ReadDriveCsvNamesThePath) {
  const std::string file = path("drive.csv");
  Put(file, "transponder,range_m,cycle\n1,x,3\n");
  EXPECT_INPUT_ERROR(read_drive_csv(file), file, 2, "range_m",
                     file + ":2: field 'range_m': expected a number, got 'x'");
  Put(file, "transponder,range_m,cycle\n1,2,3\n");
  EXPECT_EQ(read_drive_csv(file).source, file);
  EXPECT_INPUT_ERROR(read_drive_csv(path("missing.csv")), path("missing.csv"), 0, "",
                     path("missing.csv") + ": No such file or directory");
}

// ----------------------------------------------------------------- site TOML

constexpr const char* kExampleSite = R"(# bay 3, surveyed 2024
[site]
name = "bay 3"
antenna_height_m = 17.5      # H, antenna above the site datum
transponder_height_m = 11.0  # default h of every transponder
tolerance_m = 0.15           # acceptance limit per transponder
range_sigma_m = 0.05

[[transponder]]
id = 1
x_m = 0.0
y_m = 0.0
height_m = 11.2

[[transponder]]
id = 2
y_m = -3

[[transponder]]
# no coordinates: just listed
id = 3
)";

TEST(IoSiteToml, ParsesTheDocumentedExample) {
  const Site site = parse_site_toml(kExampleSite, "site.toml");
  EXPECT_EQ(site.source, "site.toml");
  EXPECT_EQ(site.name, "bay 3");
  EXPECT_EQ(site.antenna_height_m, 17.5);
  EXPECT_EQ(site.transponder_height_m, 11.0);
  EXPECT_EQ(site.tolerance_m, 0.15);
  EXPECT_EQ(site.range_sigma_m, 0.05);
  ASSERT_EQ(site.transponders.size(), 3u);
  EXPECT_EQ(site.transponders[0].id, 1);
  EXPECT_EQ(site.transponders[0].x_m, 0.0);
  EXPECT_EQ(site.transponders[0].y_m, 0.0);
  EXPECT_EQ(site.transponders[0].height_m, 11.2);
  EXPECT_EQ(site.transponders[0].source_line, 10);
  EXPECT_EQ(site.transponders[1].id, 2);
  EXPECT_FALSE(site.transponders[1].x_m.has_value());
  EXPECT_EQ(site.transponders[1].y_m, -3.0);  // an integer is a number too
  EXPECT_FALSE(site.transponders[1].height_m.has_value());
  EXPECT_EQ(site.transponders[1].source_line, 16);
  EXPECT_EQ(site.transponders[2].id, 3);
  EXPECT_EQ(site.transponders[2].source_line, 21);
  EXPECT_EQ(site.height_of(1), 11.2);
  EXPECT_EQ(site.height_of(2), 11.0);
}

TEST(IoSiteToml, OptionalKeysHaveDefaults) {
  const Site site = parse_site_toml(
      "[site]\nantenna_height_m = 17\ntransponder_height_m = 11\ntolerance_m = 1\n", "s.toml");
  EXPECT_EQ(site.name, "");
  EXPECT_EQ(site.antenna_height_m, 17.0);
  EXPECT_EQ(site.tolerance_m, 1.0);
  EXPECT_EQ(site.range_sigma_m, 0.03);
  EXPECT_TRUE(site.transponders.empty());
}

const std::string kMinimalSite =
    "[site]\n"
    "antenna_height_m = 17.5\n"
    "transponder_height_m = 11.0\n"
    "tolerance_m = 0.15\n";

TEST(IoSiteToml, RequiresTheSiteTable) {
  EXPECT_INPUT_ERROR(parse_site_toml("", "s.toml"), "s.toml", 0, "site",
                     "s.toml: field 'site': missing [site] table");
  EXPECT_INPUT_ERROR(parse_site_toml("site = 3\n", "s.toml"), "s.toml", 1, "site",
                     "s.toml:1: field 'site': expected a table, got an integer");
}

TEST(IoSiteToml, RequiresHeightsAndTolerance) {
  EXPECT_INPUT_ERROR(
      parse_site_toml("# x\n[site]\ntransponder_height_m = 11.0\ntolerance_m = 0.15\n", "s.toml"),
      "s.toml", 2, "site.antenna_height_m",
      "s.toml:2: field 'site.antenna_height_m': missing required key");
  EXPECT_INPUT_ERROR(
      parse_site_toml("[site]\nantenna_height_m = 17.5\ntolerance_m = 0.15\n", "s.toml"), "s.toml",
      1, "site.transponder_height_m",
      "s.toml:1: field 'site.transponder_height_m': missing required key");
  EXPECT_INPUT_ERROR(
      parse_site_toml("[site]\nantenna_height_m = 17.5\ntransponder_height_m = 11.0\n", "s.toml"),
      "s.toml", 1, "site.tolerance_m", "s.toml:1: field 'site.tolerance_m': missing required key");
}

TEST(IoSiteToml, RejectsNonPositiveToleranceAndSigma) {
  EXPECT_INPUT_ERROR(
      parse_site_toml("[site]\nantenna_height_m = 1\ntransponder_height_m = 1\ntolerance_m = 0\n",
                      "s.toml"),
      "s.toml", 4, "site.tolerance_m", "s.toml:4: field 'site.tolerance_m': must be > 0, got 0");
  EXPECT_INPUT_ERROR(parse_site_toml(kMinimalSite + "range_sigma_m = -0.5\n", "s.toml"), "s.toml",
                     5, "site.range_sigma_m",
                     "s.toml:5: field 'site.range_sigma_m': must be > 0, got -0.5");
}

TEST(IoSiteToml, RejectsNonFiniteNumbers) {
  EXPECT_INPUT_ERROR(
      parse_site_toml("[site]\nantenna_height_m = inf\ntransponder_height_m = 1\ntolerance_m = 1\n",
                      "s.toml"),
      "s.toml", 2, "site.antenna_height_m",
      "s.toml:2: field 'site.antenna_height_m': expected a finite number, got inf");
  EXPECT_INPUT_ERROR(
      parse_site_toml(kMinimalSite + "[[transponder]]\nid = 1\nx_m = nan\n", "s.toml"), "s.toml", 7,
      "transponder.x_m", "s.toml:7: field 'transponder.x_m': expected a finite number, got nan");
}

TEST(IoSiteToml, RejectsWrongTypes) {
  EXPECT_INPUT_ERROR(
      parse_site_toml(kMinimalSite + "[[transponder]]\nid = 1\nx_m = \"1.5\"\n", "s.toml"),
      "s.toml", 7, "transponder.x_m",
      "s.toml:7: field 'transponder.x_m': expected a number, got a string");
  EXPECT_INPUT_ERROR(parse_site_toml(kMinimalSite + "name = 3\n", "s.toml"), "s.toml", 5,
                     "site.name", "s.toml:5: field 'site.name': expected a string, got an integer");
  EXPECT_INPUT_ERROR(parse_site_toml(kMinimalSite + "range_sigma_m = true\n", "s.toml"), "s.toml",
                     5, "site.range_sigma_m",
                     "s.toml:5: field 'site.range_sigma_m': expected a number, got a boolean");
}

TEST(IoSiteToml, RejectsUnknownKeys) {
  EXPECT_INPUT_ERROR(parse_site_toml(kMinimalSite + "antena_height_m = 1\n", "s.toml"), "s.toml", 5,
                     "site.antena_height_m",
                     "s.toml:5: field 'site.antena_height_m': unknown key (known keys: name, "
                     "antenna_height_m, transponder_height_m, tolerance_m, range_sigma_m)");
  EXPECT_INPUT_ERROR(
      parse_site_toml(kMinimalSite + "\n[[transponder]]\nid = 1\nheigth_m = 1\n", "s.toml"),
      "s.toml", 8, "transponder.heigth_m",
      "s.toml:8: field 'transponder.heigth_m': unknown key (known keys: id, x_m, "
      "y_m, height_m)");
  EXPECT_INPUT_ERROR(parse_site_toml(kMinimalSite + "\n[sight]\nname = 1\n", "s.toml"), "s.toml", 6,
                     "sight",
                     "s.toml:6: field 'sight': unknown key (known keys: site, transponder, "
                     "calibration)");
  EXPECT_INPUT_ERROR(parse_site_toml("version = 2\n" + kMinimalSite, "s.toml"), "s.toml", 1,
                     "version",
                     "s.toml:1: field 'version': unknown key (known keys: site, transponder, "
                     "calibration)");
  EXPECT_INPUT_ERROR(parse_site_toml(kMinimalSite + "[site.extra]\na = 1\n", "s.toml"), "s.toml", 5,
                     "site.extra",
                     "s.toml:5: field 'site.extra': unknown key (known keys: name, "
                     "antenna_height_m, transponder_height_m, tolerance_m, range_sigma_m)");
}

TEST(IoSiteToml, ReadsTheCalibrationTable) {
  const Site none = parse_site_toml(kMinimalSite, "s.toml");
  EXPECT_EQ(none.range_offset, RangeOffsetModel::kNone);
  EXPECT_FALSE(none.range_scale);
  EXPECT_EQ(parse_site_toml(kMinimalSite + "[calibration]\n", "s.toml").range_offset,
            RangeOffsetModel::kNone);
  const Site global = parse_site_toml(
      kMinimalSite + "[calibration]\nrange_offset = \"global\"\nrange_scale = true\n", "s.toml");
  EXPECT_EQ(global.range_offset, RangeOffsetModel::kGlobal);
  EXPECT_TRUE(global.range_scale);
  const Site each = parse_site_toml(
      kMinimalSite + "[calibration]\nrange_offset = \"per_transponder\"\n", "s.toml");
  EXPECT_EQ(each.range_offset, RangeOffsetModel::kPerTransponder);
  EXPECT_FALSE(each.range_scale);
  const Site per_drive =
      parse_site_toml(kMinimalSite + "[calibration]\nrange_offset = \"per_drive\"\n", "s.toml");
  EXPECT_EQ(per_drive.range_offset, RangeOffsetModel::kPerDrive);
  // The writer keeps what the reader read.
  const Site again = parse_site_toml(format_site_toml(global), "again.toml");
  EXPECT_EQ(again.range_offset, RangeOffsetModel::kGlobal);
  EXPECT_TRUE(again.range_scale);
  EXPECT_EQ(parse_site_toml(format_site_toml(per_drive), "again.toml").range_offset,
            RangeOffsetModel::kPerDrive);
  EXPECT_EQ(parse_site_toml(format_site_toml(each), "again.toml").range_offset,
            RangeOffsetModel::kPerTransponder);
}

TEST(IoSiteToml, RefusesAnUnknownRangeOffsetModel) {
  EXPECT_INPUT_ERROR(
      parse_site_toml(kMinimalSite + "[calibration]\nrange_offset = \"per-unit\"\n", "s.toml"),
      "s.toml", 6, "calibration.range_offset",
      "s.toml:6: field 'calibration.range_offset': expected \"none\", \"global\", "
      "\"per_transponder\" or \"per_drive\", got \"per-unit\"");
}

TEST(IoSiteToml, ChecksTheKeysOfTheCalibrationTable) {
  EXPECT_INPUT_ERROR(
      parse_site_toml(kMinimalSite + "[calibration]\nrange_ofset = \"a\"\n", "s.toml"), "s.toml", 6,
      "calibration.range_ofset",
      "s.toml:6: field 'calibration.range_ofset': unknown key (known keys: "
      "range_offset, range_scale)");
  EXPECT_INPUT_ERROR(
      parse_site_toml(kMinimalSite + "[calibration]\nrange_offset = 0.1\n", "s.toml"), "s.toml", 6,
      "calibration.range_offset",
      "s.toml:6: field 'calibration.range_offset': expected a string, got a "
      "floating-point number");
  EXPECT_INPUT_ERROR(parse_site_toml(kMinimalSite + "[calibration]\nrange_scale = 1\n", "s.toml"),
                     "s.toml", 6, "calibration.range_scale",
                     "s.toml:6: field 'calibration.range_scale': expected a boolean, got an "
                     "integer");
  EXPECT_INPUT_ERROR(parse_site_toml("calibration = 1\n" + kMinimalSite, "s.toml"), "s.toml", 1,
                     "calibration",
                     "s.toml:1: field 'calibration': expected a table, got an integer");
}

TEST(IoSiteToml, RequiresAnIntegerIdPerTransponder) {
  EXPECT_INPUT_ERROR(parse_site_toml(kMinimalSite + "\n[[transponder]]\nx_m = 1\n", "s.toml"),
                     "s.toml", 6, "transponder.id",
                     "s.toml:6: field 'transponder.id': missing required key");
  EXPECT_INPUT_ERROR(parse_site_toml(kMinimalSite + "[[transponder]]\nid = -1\n", "s.toml"),
                     "s.toml", 6, "transponder.id",
                     "s.toml:6: field 'transponder.id': must be between 0 and 2147483647, got -1");
  EXPECT_INPUT_ERROR(parse_site_toml(kMinimalSite + "[[transponder]]\nid = 2147483648\n", "s.toml"),
                     "s.toml", 6, "transponder.id",
                     "s.toml:6: field 'transponder.id': must be between 0 and 2147483647, got "
                     "2147483648");
  EXPECT_INPUT_ERROR(parse_site_toml(kMinimalSite + "[[transponder]]\nid = 1.0\n", "s.toml"),
                     "s.toml", 6, "transponder.id",
                     "s.toml:6: field 'transponder.id': expected an integer, got a floating-point "
                     "number");
  EXPECT_INPUT_ERROR(parse_site_toml(kMinimalSite + "[[transponder]]\nid = \"7\"\n", "s.toml"),
                     "s.toml", 6, "transponder.id",
                     "s.toml:6: field 'transponder.id': expected an integer, got a string");
}

TEST(IoSiteToml, RejectsDuplicateTransponderId) {
  EXPECT_INPUT_ERROR(
      parse_site_toml(kMinimalSite + "[[transponder]]\nid = 4\n"            // lines 5-6
                                     "[[transponder]]\nid = 5\n"            // lines 7-8
                                     "[[transponder]]\nx_m = 1\nid = 4\n",  // lines 9-11
                      "s.toml"),
      "s.toml", 11, "transponder.id",
      "s.toml:11: field 'transponder.id': transponder 4 is listed twice (first on "
      "line 6)");
}

TEST(IoSiteToml, RequiresTransponderToBeAnArrayOfTables) {
  EXPECT_INPUT_ERROR(parse_site_toml(kMinimalSite + "[transponder]\nid = 1\n", "s.toml"), "s.toml",
                     5, "transponder",
                     "s.toml:5: field 'transponder': expected an array of tables "
                     "([[transponder]]), got a table");
  EXPECT_INPUT_ERROR(parse_site_toml("transponder = [1]\n" + kMinimalSite, "s.toml"), "s.toml", 1,
                     "transponder",
                     "s.toml:1: field 'transponder': expected a table ([[transponder]]), got an "
                     "integer");
}

TEST(IoSiteToml, ReportsSyntaxErrorsWithTheParsersLine) {
  EXPECT_INPUT_ERROR(parse_site_toml("[site]\nname = \"bay\nantenna_height_m = 1\n", "s.toml"),
                     "s.toml", 2, "",
                     "s.toml:2: Error while parsing string: unescaped control characters other "
                     "than TAB (U+0009) are explicitly prohibited");
  EXPECT_INPUT_ERROR(parse_site_toml(kMinimalSite + "tolerance_m = 0.2\n", "s.toml"), "s.toml", 5,
                     "",
                     "s.toml:5: Error while parsing key-value pair: cannot redefine existing "
                     "floating-point 'tolerance_m'");
}

TEST(IoSiteToml, ReportsTheProblemThatComesFirstInTheFile) {
  // toml++ iterates keys alphabetically; the report must follow the file.
  EXPECT_INPUT_ERROR(parse_site_toml("[site]\n"
                                     "zz_unknown = 1\n"
                                     "antenna_height_m = \"high\"\n"
                                     "transponder_height_m = 11.0\n"
                                     "tolerance_m = 0.15\n"
                                     "aa_unknown = 1\n",
                                     "s.toml"),
                     "s.toml", 2, "site.zz_unknown",
                     "s.toml:2: field 'site.zz_unknown': unknown key (known keys: name, "
                     "antenna_height_m, transponder_height_m, tolerance_m, range_sigma_m)");
}

TEST(IoSiteToml, RoundTripsThroughFormatSiteToml) {
  Site site;
  site.name = "bay \"3\"\\east\n\t\x01 größe";
  site.antenna_height_m = 17.0;
  site.transponder_height_m = -0.0;
  site.tolerance_m = 0.1 + 0.2;
  site.range_sigma_m = 1e-22;
  site.transponders = {
      {.id = 0, .x_m = 1e22, .y_m = -123456.789012345678, .height_m = std::nullopt},
      {.id = 2147483647, .x_m = std::nullopt, .y_m = std::nullopt, .height_m = 5e-324},
      {.id = 9, .x_m = 0.0, .y_m = std::nullopt, .height_m = 11.2},
  };
  const std::string text = format_site_toml(site);
  const Site back = parse_site_toml(text, "s.toml");
  EXPECT_EQ(back.source, "s.toml");
  EXPECT_EQ(back.name, site.name);
  EXPECT_EQ(back.antenna_height_m, site.antenna_height_m);
  EXPECT_EQ(back.transponder_height_m, 0.0);
  EXPECT_TRUE(std::signbit(back.transponder_height_m));
  EXPECT_EQ(back.tolerance_m, site.tolerance_m);
  EXPECT_EQ(back.range_sigma_m, site.range_sigma_m);
  ASSERT_EQ(back.transponders.size(), site.transponders.size());
  for (std::size_t i = 0; i < site.transponders.size(); ++i) {
    SCOPED_TRACE(i);
    EXPECT_EQ(back.transponders[i].id, site.transponders[i].id);
    EXPECT_EQ(back.transponders[i].x_m, site.transponders[i].x_m);
    EXPECT_EQ(back.transponders[i].y_m, site.transponders[i].y_m);
    EXPECT_EQ(back.transponders[i].height_m, site.transponders[i].height_m);
  }
  // Formatting what was read gives the same text, line numbers included.
  EXPECT_EQ(format_site_toml(back), text);
  const Site again = parse_site_toml(format_site_toml(back), "s.toml");
  for (std::size_t i = 0; i < site.transponders.size(); ++i) {
    EXPECT_EQ(again.transponders[i].source_line, back.transponders[i].source_line);
  }
}

TEST(IoSiteToml, FormatWritesTheDocumentedLayout) {
  Site site;
  site.name = "bay 3";
  site.antenna_height_m = 17.5;
  site.transponder_height_m = 11.0;
  site.tolerance_m = 0.15;
  site.range_sigma_m = 0.03;
  TransponderSpec listed_only;
  listed_only.id = 2;
  site.transponders = {{.id = 1, .x_m = 0.0, .y_m = 0.0, .height_m = 11.2}, listed_only};
  EXPECT_EQ(format_site_toml(site),
            "[site]\n"
            "name = \"bay 3\"\n"
            "antenna_height_m = 17.5\n"
            "transponder_height_m = 11.0\n"
            "tolerance_m = 0.15\n"
            "range_sigma_m = 0.03\n"
            "\n"
            "[[transponder]]\n"
            "id = 1\n"
            "x_m = 0.0\n"
            "y_m = 0.0\n"
            "height_m = 11.2\n"
            "\n"
            "[[transponder]]\n"
            "id = 2\n");
}

TEST_F(IoFiles, ReadSiteTomlNamesThePath) {
  const std::string file = path("site.toml");
  Put(file, kMinimalSite + "bogus = 1\n");
  EXPECT_INPUT_ERROR(read_site_toml(file), file, 5, "site.bogus",
                     file +
                         ":5: field 'site.bogus': unknown key (known keys: name, "
                         "antenna_height_m, transponder_height_m, tolerance_m, range_sigma_m)");
  Put(file, kMinimalSite);
  EXPECT_EQ(read_site_toml(file).source, file);
}

// ------------------------------------------------------------ output tables

TEST(IoTableCsv, WritesOneRowPerTransponderWithEmptyNotGivenFields) {
  Survey survey;
  TransponderResult known;
  known.id = 1;
  known.x_m = 0.0;
  known.y_m = 10.0;
  known.z_m = -6.5;
  known.sigma_x_m = 0.0;
  known.sigma_y_m = 0.0;
  known.error_radius95_m = 0.0;
  known.ranges_used = 40;
  known.ranges_rejected = 1;
  known.rms_residual_m = 0.02125;
  known.status = TransponderStatus::kKnown;
  TransponderResult ok;
  ok.id = 2;
  ok.x_m = 12.34564;
  ok.y_m = -0.00001;  // rounds to zero: no "-0.0000"
  ok.z_m = -6.5;
  ok.sigma_x_m = 0.01234;
  ok.sigma_y_m = 0.5;
  ok.error_radius95_m = 0.04;
  ok.ranges_used = 38;
  ok.ranges_rejected = 0;
  ok.rms_residual_m = 0.03;
  ok.status = TransponderStatus::kOk;
  TransponderResult unobservable;
  unobservable.id = 3;
  unobservable.ranges_used = 2;
  unobservable.status = TransponderStatus::kUnobservable;
  survey.transponders = {known, ok, unobservable};
  EXPECT_EQ(format_table_csv(survey),
            "transponder,x_m,y_m,z_m,sigma_x_m,sigma_y_m,error_radius95_m,ranges_used,"
            "ranges_rejected,rms_residual_m,status,x_alt_m,y_alt_m\n"
            "1,0.0000,10.0000,-6.5000,0.0000,0.0000,0.0000,40,1,0.0213,known,,\n"
            "2,12.3456,0.0000,-6.5000,0.0123,0.5000,0.0400,38,0,0.0300,ok,,\n"
            "3,,,,,,,2,0,,unobservable,,\n");
}

TEST(IoTrajectoryCsv, WritesLocatedPositionsOnly) {
  Survey survey;
  survey.trajectory = {
      {.cycle = 1, .time_s = 0.1234, .x_m = 1.0, .y_m = 2.0, .located = true},
      {.cycle = 2, .time_s = 0.2, .x_m = kNotGiven, .y_m = kNotGiven, .located = false},
      {.cycle = 3, .time_s = kNotGiven, .x_m = -1.23456, .y_m = 1e6, .located = true},
  };
  EXPECT_EQ(format_trajectory_csv(survey),
            "cycle,time_s,x_m,y_m\n"
            "1,0.123,1.0000,2.0000\n"
            "3,,-1.2346,1000000.0000\n");
}

TEST_F(IoFiles, TruthFilesRoundTrip) {
  const std::vector<TruePosition> truth = {{.key = 1, .x_m = 0.1234567, .y_m = -2.0},
                                           {.key = 0, .x_m = 1e5, .y_m = 3.25}};
  const std::string truth_text = format_truth_csv(truth);
  EXPECT_EQ(truth_text, "transponder,x_m,y_m\n1,0.123457,-2.000000\n0,100000.000000,3.250000\n");
  write_file_atomic(path("truth.csv"), truth_text);
  const std::vector<TruePosition> back = read_truth_csv(path("truth.csv"));
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[0].key, 1);
  EXPECT_EQ(back[0].x_m, 0.123457);
  EXPECT_EQ(back[0].y_m, -2.0);
  EXPECT_TRUE(std::isnan(back[0].time_s));
  EXPECT_EQ(back[1].key, 0);

  const std::vector<TruePosition> trajectory = {
      {.key = 5, .time_s = 0.5, .x_m = 1.0, .y_m = 2.0},
      {.key = -6, .time_s = kNotGiven, .x_m = 3.0, .y_m = 4.0000006}};
  const std::string trajectory_text = format_truth_trajectory_csv(trajectory);
  EXPECT_EQ(trajectory_text,
            "cycle,time_s,x_m,y_m\n5,0.500000,1.000000,2.000000\n-6,,3.000000,4.000001\n");
  write_file_atomic(path("truth_trajectory.csv"), trajectory_text);
  const std::vector<TruePosition> cycles = read_truth_csv(path("truth_trajectory.csv"));
  ASSERT_EQ(cycles.size(), 2u);
  EXPECT_EQ(cycles[0].key, 5);
  EXPECT_EQ(cycles[0].time_s, 0.5);
  EXPECT_EQ(cycles[1].key, -6);
  EXPECT_TRUE(std::isnan(cycles[1].time_s));
  EXPECT_EQ(cycles[1].y_m, 4.000001);
}

TEST_F(IoFiles, ReadTruthCsvAppliesTheCsvRules) {
  const std::string file = path("truth.csv");
  Put(file, "id,x_m,y_m\n1,2,3\n");
  EXPECT_INPUT_ERROR(read_truth_csv(file), file, 1, "",
                     file +
                         ":1: not a truth file: the first column must be 'transponder' or "
                         "'cycle'");
  Put(file, "# truth\ntransponder,x_m,y_m\n1,2,3\n2,2,3\n1,5,6\n");
  EXPECT_INPUT_ERROR(read_truth_csv(file), file, 5, "transponder",
                     file +
                         ":5: field 'transponder': transponder 1 appears twice (first on line "
                         "3)");
  Put(file, "cycle,time_s,x_m,y_m\n1,0,2,3\n1,1,2,3\n");
  EXPECT_INPUT_ERROR(read_truth_csv(file), file, 3, "cycle",
                     file + ":3: field 'cycle': cycle 1 appears twice (first on line 2)");
  Put(file, "transponder,x_m\n1,2\n");
  EXPECT_INPUT_ERROR(read_truth_csv(file), file, 1, "y_m",
                     file + ":1: field 'y_m': required column is missing from the header");
  Put(file, "transponder,x_m,y_m\n1,2,nan\n");
  EXPECT_INPUT_ERROR(read_truth_csv(file), file, 2, "y_m",
                     file + ":2: field 'y_m': expected a finite number, got 'nan'");
  Put(file, "transponder,x_m,y_m\n-1,2,3\n");
  EXPECT_INPUT_ERROR(read_truth_csv(file), file, 2, "transponder",
                     file + ":2: field 'transponder': must be between 0 and 2147483647, got '-1'");
  Put(file, "transponder,x_m,y_m\n1,2\n");
  EXPECT_INPUT_ERROR(read_truth_csv(file), file, 2, "",
                     file + ":2: expected 3 fields as in the header (line 1), got 2");
  Put(file, "transponder,x_m,y_m\n");
  EXPECT_INPUT_ERROR(read_truth_csv(file), file, 0, "", file + ": file has no positions");
}

// --------------------------------------------------------------- file access

TEST_F(IoFiles, WriteFileAtomicWritesAndReplacesContent) {
  const std::string file = path("table.csv");
  write_file_atomic(file, "first\n");
  EXPECT_EQ(Slurp(file), "first\n");
  write_file_atomic(file, std::string("second\0binary", 13));
  EXPECT_EQ(Slurp(file), std::string("second\0binary", 13));
  write_file_atomic(file, "");
  EXPECT_EQ(Slurp(file), "");
  EXPECT_EQ(Entries(), std::vector<std::string>{"table.csv"});  // no tmp file left behind
}

TEST_F(IoFiles, WriteFileAtomicFailsWithoutCreatingAnythingWhenTheDirectoryIsMissing) {
  const std::string file = path("missing/table.csv");
  try {
    write_file_atomic(file, "x");
    ADD_FAILURE() << "no exception";
  } catch (const std::system_error& error) {
    EXPECT_EQ(error.code().value(), ENOENT);
    EXPECT_NE(std::string(error.what()).find("'" + file + "'"), std::string::npos) << error.what();
  }
  EXPECT_TRUE(Entries().empty());
}

TEST_F(IoFiles, WriteFileAtomicFailsWhenTheParentIsARegularFile) {
  Put(path("plain"), "keep");
  const std::string file = path("plain/table.csv");
  try {
    write_file_atomic(file, "x");
    ADD_FAILURE() << "no exception";
  } catch (const std::system_error& error) {
    EXPECT_EQ(error.code().value(), ENOTDIR);
    EXPECT_NE(std::string(error.what()).find("'" + file + "'"), std::string::npos) << error.what();
  }
  EXPECT_EQ(Slurp(path("plain")), "keep");
  EXPECT_EQ(Entries(), std::vector<std::string>{"plain"});
}

TEST_F(IoFiles, WriteFileAtomicLeavesAnExistingDestinationUntouchedOnFailure) {
  // The destination is a directory: the tmp file gets written, the rename fails.
  const std::string file = path("out");
  fs::create_directory(file);
  Put(path("out/keep.txt"), "kept");
  try {
    write_file_atomic(file, "new content");
    ADD_FAILURE() << "no exception";
  } catch (const std::system_error& error) {
    EXPECT_EQ(error.code().value(), EISDIR);
    EXPECT_EQ(std::string(error.what()),
              "cannot write '" + file +
                  "' (renaming the temporary file over it): " + std::strerror(EISDIR));
  }
  EXPECT_TRUE(fs::is_directory(file));
  EXPECT_EQ(Slurp(path("out/keep.txt")), "kept");
  EXPECT_EQ(Entries(), std::vector<std::string>{"out"});  // the tmp file is gone
}

TEST_F(IoFiles, ReadFileReturnsTheExactBytes) {
  const std::string content = std::string("a\r\nb\0c", 6) + std::string(200000, 'z');
  Put(path("f"), content);
  EXPECT_EQ(read_file(path("f")), content);
}

TEST_F(IoFiles, ReadFileNamesThePathAndTheSystemError) {
  const std::string missing = path("nope.csv");
  EXPECT_INPUT_ERROR(read_file(missing), missing, 0, "", missing + ": No such file or directory");
  EXPECT_INPUT_ERROR(read_file(dir_.string()), dir_.string(), 0, "",
                     dir_.string() + ": Is a directory");
}

}  // namespace
}  // namespace lprcal

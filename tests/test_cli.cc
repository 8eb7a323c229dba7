// End-to-end tests of the lprcal command line: the real binary is run on
// simulated and deliberately broken inputs, and its exit status, its stdout
// and stderr and the files it leaves behind are checked against the rules of
// cli/lprcal_main.cc and docs/formats.md.
//
// Every test gets a fresh temporary directory:
//   ROOT/work     the binary's working directory, inputs and outputs
//   ROOT/capture  the binary's stdout and stderr (outside `work`, so the
//                 snapshot of `work` sees only what the binary wrote)

#include <fcntl.h>
#include <gtest/gtest.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <system_error>
#include <vector>

extern char** environ;

namespace lprcal {
namespace {

namespace fs = std::filesystem;

constexpr char kBinary[] = LPRCAL_BIN_DIR "/lprcal";

constexpr char kTableHeader[] =
    "transponder,x_m,y_m,z_m,sigma_x_m,sigma_y_m,error_radius95_m,ranges_used,ranges_rejected,"
    "rms_residual_m,status,x_alt_m,y_alt_m";
constexpr char kTrajectoryHeader[] = "cycle,time_s,x_m,y_m";

// Positions the solver reports must be this close to the simulated truth.
constexpr double kPositionTolerance = 0.05;

// Content of output files that exist before a run that must not touch them.
constexpr char kOldTable[] = "old table, must survive\n1,2,3\n";
constexpr char kOldTrajectory[] = "old trajectory, must survive\n4,5,6\n";

constexpr int kExitOk = 0;
constexpr int kExitBadInput = 2;
constexpr int kExitOutputFailed = 3;

struct RunResult {
  int status = -1;  // exit status; -1 when the process did not exit normally
  std::string out;
  std::string err;
};

std::string ReadFile(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream content;
  content << in.rdbuf();
  return content.str();
}

void WriteFile(const fs::path& path, const std::string& content) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << content;
  out.close();
  ASSERT_TRUE(out) << "cannot write " << path;
}

// Lines without their line ends; a final line end does not make an empty line.
std::vector<std::string> SplitLines(const std::string& text) {
  std::vector<std::string> lines;
  std::string line;
  std::istringstream in(text);
  while (std::getline(in, line)) {
    lines.push_back(line);
  }
  return lines;
}

std::vector<std::string> ReadLines(const fs::path& path) {
  return SplitLines(ReadFile(path));
}

void WriteLines(const fs::path& path, const std::vector<std::string>& lines) {
  std::string content;
  for (const std::string& line : lines) {
    content += line;
    content += '\n';
  }
  WriteFile(path, content);
}

std::vector<std::string> SplitFields(const std::string& line) {
  std::vector<std::string> fields;
  std::size_t begin = 0;
  while (true) {
    const std::size_t comma = line.find(',', begin);
    fields.push_back(line.substr(begin, comma - begin));
    if (comma == std::string::npos) {
      break;
    }
    begin = comma + 1;
  }
  return fields;
}

std::string JoinFields(const std::vector<std::string>& fields) {
  std::string line;
  for (std::size_t i = 0; i < fields.size(); ++i) {
    if (i > 0) {
      line += ',';
    }
    line += fields[i];
  }
  return line;
}

// Parses a whole field as a number; false when it is not one.
bool ParseNumber(const std::string& text, double* value) {
  if (text.empty()) {
    return false;
  }
  char* end = nullptr;
  errno = 0;
  *value = std::strtod(text.c_str(), &end);
  return errno == 0 && end == text.c_str() + text.size() && std::isfinite(*value);
}

int ColumnIndex(const std::vector<std::string>& header, const std::string& name) {
  const auto it = std::find(header.begin(), header.end(), name);
  return it == header.end() ? -1 : static_cast<int>(it - header.begin());
}

// Index of the first line that starts with `prefix`, -1 when there is none.
int FindLine(const std::vector<std::string>& lines, const std::string& prefix) {
  for (std::size_t i = 0; i < lines.size(); ++i) {
    if (lines[i].rfind(prefix, 0) == 0) {
      return static_cast<int>(i);
    }
  }
  return -1;
}

// Every file and directory under `dir` with the content of the files.
using Snapshot = std::map<std::string, std::string>;

Snapshot TakeSnapshot(const fs::path& dir) {
  Snapshot snapshot;
  for (const fs::directory_entry& entry : fs::recursive_directory_iterator(dir)) {
    const std::string name = fs::relative(entry.path(), dir).string();
    if (entry.is_directory()) {
      snapshot[name + "/"] = "";
    } else {
      snapshot[name] = ReadFile(entry.path());
    }
  }
  return snapshot;
}

// The files added, removed or changed between two snapshots; empty when equal.
std::string Changes(const Snapshot& before, const Snapshot& after) {
  std::string changes;
  for (const auto& [name, content] : before) {
    const auto it = after.find(name);
    if (it == after.end()) {
      changes += "removed " + name + "\n";
    } else if (it->second != content) {
      changes += "changed " + name + "\n";
    }
  }
  for (const auto& [name, content] : after) {
    if (before.count(name) == 0) {
      changes += "added " + name + "\n";
    }
  }
  return changes;
}

// What the one line on stderr must look like.
struct ErrorLine {
  // The line must start with this ("lprcal: FILE:LINE: field 'FIELD': ...").
  std::string prefix;
  // ... and contain this, when not empty.
  std::string contains;
  // The location names no field: no "field '" right after the prefix.
  bool no_field = false;
};

// "lprcal: FILE:LINE: field 'FIELD': PROBLEM" as docs/formats.md specifies it;
// line 0 and an empty field are left out.
ErrorLine InputErrorLine(const std::string& file, int line, const std::string& field,
                         const std::string& problem_start) {
  ErrorLine expected;
  expected.prefix = "lprcal: " + file;
  if (line > 0) {
    expected.prefix += ":" + std::to_string(line);
  }
  expected.prefix += ": ";
  if (field.empty()) {
    expected.no_field = true;
  } else {
    expected.prefix += "field '" + field + "': ";
  }
  expected.prefix += problem_start;
  return expected;
}

void ExpectOneErrorLine(const std::string& err, const ErrorLine& expected) {
  ASSERT_FALSE(err.empty()) << "nothing on stderr";
  EXPECT_EQ(err.back(), '\n') << "stderr: " << err;
  EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << "stderr is not one line: " << err;
  EXPECT_EQ(err.find('\r'), std::string::npos) << "stderr: " << err;
  EXPECT_EQ(err.rfind("lprcal: ", 0), 0u) << "stderr: " << err;
  EXPECT_EQ(err.rfind(expected.prefix, 0), 0u)
      << "stderr:   " << err << "expected: " << expected.prefix << "...";
  if (!expected.contains.empty()) {
    EXPECT_NE(err.find(expected.contains), std::string::npos)
        << "stderr: " << err << "does not contain: " << expected.contains;
  }
  if (expected.no_field && err.rfind(expected.prefix, 0) == 0) {
    EXPECT_NE(err.compare(expected.prefix.size(), 7, "field '"), 0)
        << "stderr names a field: " << err;
  }
}

class CliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string pattern = (fs::temp_directory_path() / "lprcal_cli_XXXXXX").string();
    ASSERT_NE(::mkdtemp(pattern.data()), nullptr) << std::strerror(errno);
    root_ = pattern;
    work_ = root_ / "work";
    capture_ = root_ / "capture";
    fs::create_directory(work_);
    fs::create_directory(capture_);
    drive_ = (work_ / "drive.csv").string();
    site_ = (work_ / "site.toml").string();
    truth_ = (work_ / "truth.csv").string();
    truth_trajectory_ = (work_ / "truth_trajectory.csv").string();
    table_ = (work_ / "T.csv").string();
    trajectory_ = (work_ / "X.csv").string();
  }

  void TearDown() override {
    std::error_code error;
    fs::remove_all(root_, error);
  }

  // Runs the binary in `work_` with stdin from /dev/null.
  RunResult Run(const std::vector<std::string>& args) {
    RunResult result;
    const std::string out_path = (capture_ / "stdout").string();
    const std::string err_path = (capture_ / "stderr").string();
    const std::string work = work_.string();
    std::vector<std::string> storage{kBinary};
    storage.insert(storage.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (std::string& arg : storage) {
      argv.push_back(arg.data());
    }
    argv.push_back(nullptr);

    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_addopen(&actions, 1, out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC,
                                     0644);
    posix_spawn_file_actions_addopen(&actions, 2, err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC,
                                     0644);
    posix_spawn_file_actions_addchdir_np(&actions, work.c_str());
    pid_t pid = 0;
    const int spawned = ::posix_spawn(&pid, kBinary, &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    if (spawned != 0) {
      ADD_FAILURE() << "cannot run " << kBinary << ": " << std::strerror(spawned);
      return result;
    }
    int status = 0;
    while (::waitpid(pid, &status, 0) < 0) {
      if (errno != EINTR) {
        ADD_FAILURE() << "waitpid: " << std::strerror(errno);
        return result;
      }
    }
    if (WIFEXITED(status)) {
      result.status = WEXITSTATUS(status);
    } else {
      ADD_FAILURE() << "lprcal did not exit normally (wait status " << status << ")";
    }
    result.out = ReadFile(out_path);
    result.err = ReadFile(err_path);
    return result;
  }

  // The `seed` site, seed 3, in `work_`: drive.csv, site.toml, truth*.csv.
  void Simulate() {
    const RunResult run = Run({"simulate", "--kind", "seed", "--seed", "3", "--out", work_});
    ASSERT_EQ(run.status, kExitOk) << run.err;
    ASSERT_TRUE(fs::exists(drive_));
    ASSERT_TRUE(fs::exists(site_));
  }

  std::vector<std::string> SolveArgs(const std::string& drive, const std::string& site) const {
    return {"solve", "--drive", drive,          "--site",    site,
            "--out", table_,    "--trajectory", trajectory_, "--quiet"};
  }

  // Runs `args` twice, first with no output file there, then with `T.csv`
  // and `X.csv` already there, and checks both times: the exit status, the
  // one line on stderr, and that nothing in `work_` was added or changed.
  void ExpectRejected(const std::vector<std::string>& args, int exit_status,
                      const ErrorLine& expected) {
    fs::remove(table_);
    fs::remove(trajectory_);
    for (const bool outputs_exist : {false, true}) {
      SCOPED_TRACE(outputs_exist ? "outputs existed before the run" : "no outputs before the run");
      if (outputs_exist) {
        WriteFile(table_, kOldTable);
        WriteFile(trajectory_, kOldTrajectory);
      }
      const Snapshot before = TakeSnapshot(work_);
      const RunResult run = Run(args);
      EXPECT_EQ(run.status, exit_status) << "stderr: " << run.err;
      ExpectOneErrorLine(run.err, expected);
      EXPECT_EQ(Changes(before, TakeSnapshot(work_)), "");
      if (outputs_exist) {
        EXPECT_TRUE(ReadFile(table_) == kOldTable) << table_ << " was changed";
        EXPECT_TRUE(ReadFile(trajectory_) == kOldTrajectory) << trajectory_ << " was changed";
      } else {
        EXPECT_FALSE(fs::exists(table_)) << table_ << " was written";
        EXPECT_FALSE(fs::exists(trajectory_)) << trajectory_ << " was written";
      }
    }
  }

  // A solve of `drive_` and `site_` that must fail with a bad-input error.
  void ExpectBadInput(const ErrorLine& expected) {
    ExpectRejected(SolveArgs(drive_, site_), kExitBadInput, expected);
  }

  fs::path root_;
  fs::path work_;
  fs::path capture_;
  std::string drive_;
  std::string site_;
  std::string truth_;
  std::string truth_trajectory_;
  std::string table_;
  std::string trajectory_;
};

// ---------------------------------------------------------------------------
// Drive CSV

class CliDriveInput : public CliTest {
 protected:
  void SetUp() override {
    CliTest::SetUp();
    ASSERT_NO_FATAL_FAILURE(Simulate());
    lines_ = ReadLines(drive_);
    ASSERT_GT(lines_.size(), 20u);
    header_ = SplitFields(lines_[0]);
    range_column_ = ColumnIndex(header_, "range_m");
    error_column_ = ColumnIndex(header_, "error_code");
    ASSERT_GE(range_column_, 0);
    ASSERT_GE(error_column_, 0) << "the simulated drive has no error_code column";
  }

  // Index into lines_ of a range the unit accepted, at `from` or after.
  int AcceptedRow(int from) const {
    for (int i = from; i < static_cast<int>(lines_.size()); ++i) {
      if (SplitFields(lines_[i])[error_column_] == "0") {
        return i;
      }
    }
    return -1;
  }

  // Sets the field `column` of lines_[row] and writes the drive.
  void SetField(int row, int column, const std::string& value) {
    std::vector<std::string> fields = SplitFields(lines_[row]);
    fields[column] = value;
    lines_[row] = JoinFields(fields);
    WriteLines(drive_, lines_);
  }

  // Removes the column `name` from the header and every row.
  void DropColumn(const std::string& name) {
    const int column = ColumnIndex(header_, name);
    ASSERT_GE(column, 0) << name;
    for (std::string& line : lines_) {
      std::vector<std::string> fields = SplitFields(line);
      fields.erase(fields.begin() + column);
      line = JoinFields(fields);
    }
    header_.erase(header_.begin() + column);
    WriteLines(drive_, lines_);
  }

  std::vector<std::string> lines_;
  std::vector<std::string> header_;
  int range_column_ = -1;
  int error_column_ = -1;
};

TEST_F(CliDriveInput, MissingTransponderColumn) {
  ASSERT_NO_FATAL_FAILURE(DropColumn("transponder"));
  ExpectBadInput(
      InputErrorLine(drive_, 1, "transponder", "required column is missing from the header"));
}

TEST_F(CliDriveInput, MissingRangeColumn) {
  ASSERT_NO_FATAL_FAILURE(DropColumn("range_m"));
  ExpectBadInput(
      InputErrorLine(drive_, 1, "range_m", "required column is missing from the header"));
}

TEST_F(CliDriveInput, MissingCycleColumn) {
  // Without cycle but with time_s the drive is asynchronous; without both it is incomplete.
  ASSERT_NO_FATAL_FAILURE(DropColumn("cycle"));
  ASSERT_NO_FATAL_FAILURE(DropColumn("time_s"));
  ExpectBadInput(InputErrorLine(drive_, 1, "cycle",
                                "required column is missing from the header (an asynchronous "
                                "drive gives time_s instead)"));
}

TEST_F(CliDriveInput, NonNumericRange) {
  const int row = AcceptedRow(17);
  ASSERT_GT(row, 0);
  SetField(row, range_column_, "abc");
  ExpectBadInput(InputErrorLine(drive_, row + 1, "range_m", "expected a number, got 'abc'"));
}

TEST_F(CliDriveInput, NegativeRange) {
  const int row = AcceptedRow(23);
  ASSERT_GT(row, 0);
  SetField(row, range_column_, "-2.5");
  ExpectBadInput(InputErrorLine(drive_, row + 1, "range_m", "must be > 0 m, got '-2.5'"));
}

TEST_F(CliDriveInput, NegativeRangeRejectedByUnit) {
  const int row = AcceptedRow(29);
  ASSERT_GT(row, 0);
  std::vector<std::string> fields = SplitFields(lines_[row]);
  fields[error_column_] = "3";
  fields[range_column_] = "-1";
  lines_[row] = JoinFields(fields);
  WriteLines(drive_, lines_);
  ExpectBadInput(InputErrorLine(drive_, row + 1, "range_m", "must be >= 0 m, got '-1'"));
}

TEST_F(CliDriveInput, ZeroRange) {
  const int row = AcceptedRow(31);
  ASSERT_GT(row, 0);
  SetField(row, range_column_, "0");
  ExpectBadInput(InputErrorLine(drive_, row + 1, "range_m", "must be > 0 m, got '0'"));
}

TEST_F(CliDriveInput, DuplicateCycleAndTransponder) {
  const int row = AcceptedRow(41);
  ASSERT_GT(row, 0);
  const std::vector<std::string> fields = SplitFields(lines_[row]);
  std::vector<std::string> copy = fields;
  copy[range_column_] = "50.0000";
  lines_.insert(lines_.begin() + row + 1, JoinFields(copy));
  WriteLines(drive_, lines_);
  const std::string transponder = fields[ColumnIndex(header_, "transponder")];
  const std::string cycle = fields[ColumnIndex(header_, "cycle")];
  ExpectBadInput(InputErrorLine(drive_, row + 2, "transponder",
                                "transponder " + transponder + " appears twice in cycle " + cycle +
                                    " (first on line " + std::to_string(row + 1) + ")"));
}

TEST_F(CliDriveInput, HeaderOnly) {
  lines_.resize(1);
  WriteLines(drive_, lines_);
  ExpectBadInput(InputErrorLine(drive_, 0, "", "drive has no ranges"));
}

TEST_F(CliDriveInput, WrongFieldCount) {
  const int row = AcceptedRow(53);
  ASSERT_GT(row, 0);
  lines_[row] += ",7";
  WriteLines(drive_, lines_);
  ExpectBadInput(InputErrorLine(drive_, row + 1, "",
                                "expected " + std::to_string(header_.size()) +
                                    " fields as in the header (line 1), got " +
                                    std::to_string(header_.size() + 1)));
}

TEST_F(CliDriveInput, MissingFile) {
  const std::string missing = (work_ / "absent.csv").string();
  ExpectRejected(SolveArgs(missing, site_), kExitBadInput,
                 InputErrorLine(missing, 0, "", "No such file or directory"));
}

// Cross-file: a drive in which the unit rejected every range has nothing to solve.
TEST_F(CliDriveInput, NoUsableRanges) {
  for (std::size_t i = 1; i < lines_.size(); ++i) {
    std::vector<std::string> fields = SplitFields(lines_[i]);
    fields[error_column_] = std::string(1, '1');
    lines_[i] = JoinFields(fields);
  }
  WriteLines(drive_, lines_);
  ExpectBadInput(InputErrorLine(drive_, 0, "error_code", ""));
}

// ---------------------------------------------------------------------------
// Site TOML

class CliSiteInput : public CliTest {
 protected:
  void SetUp() override {
    CliTest::SetUp();
    ASSERT_NO_FATAL_FAILURE(Simulate());
    lines_ = ReadLines(site_);
    // The simulated seed site: [site], 12 fully known, 13 by y, 19 by x.
    ASSERT_EQ(FindLine(lines_, "[site]"), 0);
    ASSERT_GE(Find("antenna_height_m = "), 0);
    ASSERT_GE(Find("tolerance_m = "), 0);
    ASSERT_GE(Find("id = 12"), 0);
    ASSERT_GE(Find("id = 13"), 0);
    ASSERT_GE(Find("id = 19"), 0);
    ASSERT_GE(Find("x_m = 705.2876"), 0);
    ASSERT_GE(Find("y_m = 559.2341"), 0);
    ASSERT_GE(Find("x_m = 745.9496"), 0);
  }

  int Find(const std::string& prefix) const { return FindLine(lines_, prefix); }

  void Save() { WriteLines(site_, lines_); }

  std::vector<std::string> lines_;
};

TEST_F(CliSiteInput, MissingSiteTable) {
  // Drop the [site] table: its header and keys up to the first blank line.
  const auto blank = std::find(lines_.begin(), lines_.end(), std::string());
  ASSERT_NE(blank, lines_.end());
  lines_.erase(lines_.begin(), blank);
  Save();
  ExpectBadInput(InputErrorLine(site_, 0, "site", "missing [site] table"));
}

TEST_F(CliSiteInput, MissingAntennaHeight) {
  lines_.erase(lines_.begin() + Find("antenna_height_m = "));
  Save();
  ExpectBadInput(InputErrorLine(site_, 1, "site.antenna_height_m", "missing required key"));
}

TEST_F(CliSiteInput, UnknownKey) {
  const int line = Find("antenna_height_m = ") + 1;
  lines_.insert(lines_.begin() + line, "antena_height_m = 2.5");
  Save();
  ExpectBadInput(
      InputErrorLine(site_, line + 1, "site.antena_height_m", "unknown key (known keys: "));
}

TEST_F(CliSiteInput, DuplicateTransponderId) {
  const int first = Find("id = 12");
  const int second = Find("id = 13");
  lines_[second] = "id = 12";
  Save();
  ExpectBadInput(InputErrorLine(
      site_, second + 1, "transponder.id",
      "transponder 12 is listed twice (first on line " + std::to_string(first + 1) + ")"));
}

TEST_F(CliSiteInput, WrongType) {
  const int line = Find("x_m = 705.2876");
  lines_[line] = "x_m = \"705.2876\"";
  Save();
  ExpectBadInput(
      InputErrorLine(site_, line + 1, "transponder.x_m", "expected a number, got a string"));
}

TEST_F(CliSiteInput, TomlSyntaxError) {
  const int line = Find("tolerance_m = ");
  lines_[line] = "tolerance_m = = 0.15";
  Save();
  ExpectBadInput(InputErrorLine(site_, line + 1, "", ""));
}

TEST_F(CliSiteInput, TransponderNotInDrive) {
  lines_.push_back("");
  lines_.push_back("[[transponder]]");
  lines_.push_back("id = 99");
  const int line = static_cast<int>(lines_.size());
  lines_.push_back("height_m = 4.0");
  Save();
  ErrorLine expected =
      InputErrorLine(site_, line, "transponder.id", "transponder 99 is not in the drive");
  ExpectBadInput(expected);
}

TEST_F(CliSiteInput, OnlyOneTransponderKnown) {
  // Keep transponder 12 fully known, drop the y of 13 and the x of 19.
  lines_.erase(lines_.begin() + Find("y_m = 559.2341"));
  lines_.erase(lines_.begin() + Find("x_m = 745.9496"));
  Save();
  ErrorLine expected = InputErrorLine(site_, 0, "transponder", "");
  expected.contains = "fix the frame";
  ExpectBadInput(expected);
}

// The paper's scheme: one transponder fully known, two more by y only. The
// mirror image about the vertical line through the full one keeps every
// known value, so the frame is not fixed.
TEST_F(CliSiteInput, OneFullyKnownTwoByYLeavesMirror) {
  lines_[Find("x_m = 745.9496")] = "y_m = 557.2879";
  Save();
  ErrorLine expected = InputErrorLine(site_, 0, "transponder", "");
  expected.contains = "fix the frame";
  ExpectBadInput(expected);
}

// ---------------------------------------------------------------------------
// Command line

class CliCommandLine : public CliTest {
 protected:
  void SetUp() override {
    CliTest::SetUp();
    ASSERT_NO_FATAL_FAILURE(Simulate());
  }

  static ErrorLine Mentioning(const std::string& text) {
    ErrorLine expected;
    expected.prefix = "lprcal: ";
    expected.contains = text;
    return expected;
  }
};

TEST_F(CliCommandLine, UnknownOption) {
  std::vector<std::string> args = SolveArgs(drive_, site_);
  args.push_back("--bogus");
  ExpectRejected(args, kExitBadInput, Mentioning("--bogus"));
}

TEST_F(CliCommandLine, MissingDrive) {
  std::vector<std::string> args = SolveArgs(drive_, site_);
  args.erase(args.begin() + 1, args.begin() + 3);  // "--drive" and its path
  ExpectRejected(args, kExitBadInput, Mentioning("--drive"));
}

TEST_F(CliCommandLine, BadObjective) {
  std::vector<std::string> args = SolveArgs(drive_, site_);
  args.push_back("--objective");
  args.push_back("fastest");
  ExpectRejected(args, kExitBadInput, Mentioning("--objective"));
}

TEST_F(CliCommandLine, BadKind) {
  const std::string out = (work_ / "simulated").string();
  ExpectRejected({"simulate", "--kind", "cave", "--seed", "3", "--out", out}, kExitBadInput,
                 Mentioning("--kind"));
  EXPECT_FALSE(fs::exists(out));
}

// ---------------------------------------------------------------------------
// Outputs

class CliOutput : public CliTest {
 protected:
  void SetUp() override {
    CliTest::SetUp();
    ASSERT_NO_FATAL_FAILURE(Simulate());
  }
};

TEST_F(CliOutput, OutIntoMissingDirectory) {
  const std::string out = (work_ / "no_such_dir" / "T.csv").string();
  ErrorLine expected;
  expected.prefix = "lprcal: ";
  expected.contains = out;
  ExpectRejected({"solve", "--drive", drive_, "--site", site_, "--out", out, "--quiet"},
                 kExitOutputFailed, expected);
  EXPECT_FALSE(fs::exists(work_ / "no_such_dir"));
}

// When the table cannot be written, the trajectory asked for with it must not
// be written either (nor replace an existing trajectory file).
TEST_F(CliOutput, OutIntoMissingDirectoryWritesNoTrajectory) {
  const std::string out = (work_ / "no_such_dir" / "T.csv").string();
  ErrorLine expected;
  expected.prefix = "lprcal: ";
  expected.contains = out;
  ExpectRejected({"solve", "--drive", drive_, "--site", site_, "--out", out, "--trajectory",
                  trajectory_, "--quiet"},
                 kExitOutputFailed, expected);
  EXPECT_FALSE(fs::exists(work_ / "no_such_dir"));
}

// ---------------------------------------------------------------------------
// Runs that succeed

class CliSimulate : public CliTest {};

TEST_F(CliSimulate, SeedWritesFourFiles) {
  const std::string out = (work_ / "sim").string();
  const RunResult run = Run({"simulate", "--kind", "seed", "--seed", "3", "--out", out});
  EXPECT_EQ(run.status, kExitOk) << run.err;
  std::set<std::string> names;
  for (const fs::directory_entry& entry : fs::directory_iterator(out)) {
    names.insert(entry.path().filename().string());
    EXPECT_TRUE(entry.is_regular_file()) << entry.path();
    EXPECT_GT(entry.file_size(), 0u) << entry.path();
  }
  EXPECT_EQ(names,
            (std::set<std::string>{"drive.csv", "site.toml", "truth.csv", "truth_trajectory.csv"}));
  EXPECT_EQ(ReadLines(fs::path(out) / "truth.csv").at(0), "transponder,x_m,y_m");
  EXPECT_EQ(ReadLines(fs::path(out) / "truth_trajectory.csv").at(0), "cycle,time_s,x_m,y_m");
}

struct TruePoint {
  double x = 0.0;
  double y = 0.0;
  double time = 0.0;
};

// truth.csv or truth_trajectory.csv: key -> position.
std::map<long long, TruePoint> ReadTruth(const fs::path& path) {
  std::map<long long, TruePoint> truth;
  const std::vector<std::string> lines = ReadLines(path);
  if (lines.empty()) {
    ADD_FAILURE() << path << " is empty";
    return truth;
  }
  const std::vector<std::string> header = SplitFields(lines[0]);
  const int x = ColumnIndex(header, "x_m");
  const int y = ColumnIndex(header, "y_m");
  const int time = ColumnIndex(header, "time_s");
  for (std::size_t i = 1; i < lines.size(); ++i) {
    const std::vector<std::string> fields = SplitFields(lines[i]);
    TruePoint point;
    EXPECT_TRUE(ParseNumber(fields.at(x), &point.x)) << lines[i];
    EXPECT_TRUE(ParseNumber(fields.at(y), &point.y)) << lines[i];
    if (time >= 0) {
      EXPECT_TRUE(ParseNumber(fields.at(time), &point.time)) << lines[i];
    }
    truth[std::stoll(fields.at(0))] = point;
  }
  return truth;
}

class CliSolve : public CliTest {
 protected:
  void SetUp() override {
    CliTest::SetUp();
    ASSERT_NO_FATAL_FAILURE(Simulate());
  }

  // Checks the table against truth.csv: one row per transponder in id order,
  // every status ok or known, every position within kPositionTolerance.
  void ExpectTableMatchesTruth() {
    const std::map<long long, TruePoint> truth = ReadTruth(truth_);
    ASSERT_FALSE(truth.empty());
    const std::vector<std::string> lines = ReadLines(table_);
    ASSERT_FALSE(lines.empty()) << table_ << " is empty";
    EXPECT_EQ(lines[0], kTableHeader);
    const std::vector<std::string> header = SplitFields(kTableHeader);
    const int x_column = ColumnIndex(header, "x_m");
    const int y_column = ColumnIndex(header, "y_m");
    const int status_column = ColumnIndex(header, "status");
    std::vector<long long> ids;
    for (std::size_t i = 1; i < lines.size(); ++i) {
      SCOPED_TRACE(lines[i]);
      const std::vector<std::string> fields = SplitFields(lines[i]);
      ASSERT_EQ(fields.size(), header.size());
      const long long id = std::stoll(fields[0]);
      ids.push_back(id);
      const std::string& status = fields[status_column];
      EXPECT_TRUE(status == "ok" || status == "known") << "status " << status;
      double x = 0.0;
      double y = 0.0;
      ASSERT_TRUE(ParseNumber(fields[x_column], &x));
      ASSERT_TRUE(ParseNumber(fields[y_column], &y));
      const auto it = truth.find(id);
      ASSERT_NE(it, truth.end()) << "transponder " << id << " is not in truth.csv";
      if (status == "ok") {
        EXPECT_LE(std::hypot(x - it->second.x, y - it->second.y), kPositionTolerance)
            << "transponder " << id << " truth " << it->second.x << "," << it->second.y;
      }
    }
    std::vector<long long> truth_ids;
    for (const auto& [id, point] : truth) {
      truth_ids.push_back(id);
    }
    EXPECT_EQ(ids, truth_ids) << "rows must be the transponders of truth.csv in id order";
  }
};

TEST_F(CliSolve, SeedSiteMatchesTruth) {
  const RunResult run =
      Run({"solve", "--drive", drive_, "--site", site_, "--out", table_, "--quiet"});
  ASSERT_EQ(run.status, kExitOk) << "stdout: " << run.out << "stderr: " << run.err;
  EXPECT_EQ(std::count(run.out.begin(), run.out.end(), '\n'), 1) << run.out;
  EXPECT_EQ(run.out.rfind("converged", 0), 0u) << run.out;
  EXPECT_FALSE(fs::exists(trajectory_));
  ExpectTableMatchesTruth();
}

TEST_F(CliSolve, WritesTrajectory) {
  const RunResult run = Run({"solve", "--drive", drive_, "--site", site_, "--out", table_,
                             "--trajectory", trajectory_, "--quiet"});
  ASSERT_EQ(run.status, kExitOk) << "stdout: " << run.out << "stderr: " << run.err;
  ASSERT_TRUE(fs::exists(table_));
  const std::map<long long, TruePoint> truth = ReadTruth(truth_trajectory_);
  const std::vector<std::string> lines = ReadLines(trajectory_);
  ASSERT_GT(lines.size(), 1u) << trajectory_ << " has no rows";
  EXPECT_EQ(lines[0], kTrajectoryHeader);
  long long previous = 0;
  std::vector<double> errors;
  for (std::size_t i = 1; i < lines.size(); ++i) {
    SCOPED_TRACE(lines[i]);
    const std::vector<std::string> fields = SplitFields(lines[i]);
    ASSERT_EQ(fields.size(), 4u);
    const long long cycle = std::stoll(fields[0]);
    if (i > 1) {
      EXPECT_GT(cycle, previous) << "rows are not ordered by cycle";
    }
    previous = cycle;
    double time = 0.0;
    double x = 0.0;
    double y = 0.0;
    ASSERT_TRUE(ParseNumber(fields[1], &time));
    ASSERT_TRUE(ParseNumber(fields[2], &x));
    ASSERT_TRUE(ParseNumber(fields[3], &y));
    const auto it = truth.find(cycle);
    ASSERT_NE(it, truth.end()) << "cycle " << cycle << " is not in truth_trajectory.csv";
    EXPECT_NEAR(time, it->second.time, 1e-3);  // written with 3 decimals
    errors.push_back(std::hypot(x - it->second.x, y - it->second.y));
  }
  ASSERT_FALSE(errors.empty());
  std::nth_element(errors.begin(), errors.begin() + errors.size() / 2, errors.end());
  EXPECT_LT(errors[errors.size() / 2], 0.1) << "median antenna position error";
}

TEST_F(CliSolve, SeedObjectiveMatchesTruth) {
  const RunResult run = Run({"solve", "--drive", drive_, "--site", site_, "--out", table_,
                             "--objective", "seed", "--quiet"});
  ASSERT_EQ(run.status, kExitOk) << "stdout: " << run.out << "stderr: " << run.err;
  EXPECT_EQ(run.out.rfind("converged", 0), 0u) << run.out;
  ExpectTableMatchesTruth();
}

// The real asynchronous Plaza1 drive through the command line: odometry,
// the scale term, the free frame and its alignment (docs/validation.md).
class CliPlaza1 : public CliTest {
 protected:
  std::string data(const std::string& name) const {
    return std::string(LPRCAL_SOURCE_DIR) + "/tests/data/plaza1/" + name;
  }
};

TEST_F(CliPlaza1, OdometryScaleAndAlignmentPrintTheFrameAndTheResiduals) {
  const RunResult run =
      Run({"solve", "--drive", data("drive.csv"), "--site", data("site.toml"), "--odometry",
           data("odometry.csv"), "--range-scale", "--align", data("align.csv"), "--out", table_,
           "--trajectory", trajectory_, "--quiet"});
  ASSERT_EQ(run.status, kExitOk) << "stdout: " << run.out << "stderr: " << run.err;
  EXPECT_NE(run.out.find("range scale (all transponders): 1.06"), std::string::npos) << run.out;
  EXPECT_NE(run.out.find("frame: free frame: transponder 0 at the origin, transponder 1 on the "
                         "+x axis"),
            std::string::npos)
      << run.out;
  EXPECT_NE(run.out.find("alignment to " + data("align.csv") + " (rigid)"), std::string::npos)
      << run.out;
  for (const char* tag : {"transponder 0:", "transponder 1:", "transponder 5:", "transponder 6:"}) {
    EXPECT_NE(run.out.find(tag), std::string::npos) << tag;
  }
  // The table is in the surveyed points' frame: tag 0 near its surveyed (-46.6, 11.0).
  const std::vector<std::string> lines = ReadLines(table_);
  ASSERT_EQ(lines.size(), 5u);
  const std::vector<std::string> fields = SplitFields(lines[1]);
  double x = 0.0;
  double y = 0.0;
  ASSERT_TRUE(ParseNumber(fields[1], &x));
  ASSERT_TRUE(ParseNumber(fields[2], &y));
  EXPECT_LT(std::hypot(x + 46.623, y - 11.026), 0.3) << lines[1];
  // One trajectory row per range, ordered by time.
  EXPECT_EQ(ReadLines(trajectory_).size(), 3529u + 1u);
}

TEST_F(CliPlaza1, BadOdometryRowIsBadInputNamingFileLineAndField) {
  const std::string odometry = (work_ / "odometry.csv").string();
  WriteFile(odometry, "time_s,distance_m,heading_change_rad\n1.0,0.1,0\n1.2,-0.1,0\n");
  const RunResult run = Run({"solve", "--drive", data("drive.csv"), "--site", data("site.toml"),
                             "--odometry", odometry, "--out", table_, "--quiet"});
  EXPECT_EQ(run.status, kExitBadInput);
  EXPECT_NE(run.err.find(odometry + ":3: field 'distance_m': must be >= 0 m"), std::string::npos)
      << run.err;
  EXPECT_FALSE(fs::exists(table_));
}

TEST_F(CliPlaza1, AlignOnASiteWithKnownCoordinatesIsRefused) {
  const std::string site = (work_ / "site.toml").string();
  WriteFile(site, ReadFile(data("site.toml")) +
                      "[[transponder]]\nid = 0\nx_m = 0.0\ny_m = 0.0\n[[transponder]]\nid = "
                      "1\nx_m = 57.7\n[[transponder]]\nid = 5\ny_m = 48.0\n");
  const RunResult run =
      Run({"solve", "--drive", data("drive.csv"), "--site", site, "--odometry",
           data("odometry.csv"), "--align", data("align.csv"), "--out", table_, "--quiet"});
  EXPECT_EQ(run.status, kExitBadInput) << run.out << run.err;
  EXPECT_NE(run.err.find("--align"), std::string::npos) << run.err;
}

// Real-world effects on: the site file asks for offset and scale, the solve
// writes calibration.json next to the table and names both in its line.
TEST_F(CliSolve, RealEffectsWriteCalibrationJsonNextToTheTable) {
  const std::string out = (work_ / "real").string();
  const RunResult simulated =
      Run({"simulate", "--kind", "seed", "--seed", "3", "--effects", "real", "--out", out});
  ASSERT_EQ(simulated.status, kExitOk) << simulated.err;
  const std::string site = ReadFile(fs::path(out) / "site.toml");
  EXPECT_NE(site.find("range_offset = \"global\""), std::string::npos) << site;
  EXPECT_NE(site.find("range_scale = true"), std::string::npos) << site;
  const std::string table = (fs::path(out) / "table.csv").string();
  const RunResult run = Run({"solve", "--drive", (fs::path(out) / "drive.csv").string(), "--site",
                             (fs::path(out) / "site.toml").string(), "--out", table, "--quiet"});
  ASSERT_EQ(run.status, kExitOk) << "stdout: " << run.out << "stderr: " << run.err;
  EXPECT_NE(run.out.find("range offset +0.1"), std::string::npos) << run.out;
  EXPECT_NE(run.out.find("range scale 1.00"), std::string::npos) << run.out;
  const std::string json = ReadFile(fs::path(out) / "calibration.json");
  EXPECT_NE(json.find("\"name\": \"range offset\", \"scope\": \"all transponders\""),
            std::string::npos)
      << json;
  EXPECT_NE(json.find("\"name\": \"range scale\""), std::string::npos) << json;
  EXPECT_NE(json.find("\"unit\": \"m\""), std::string::npos) << json;
}

class CliHelp : public CliTest {};

TEST_F(CliHelp, TopLevelHelpExitsZero) {
  const RunResult run = Run({"--help"});
  EXPECT_EQ(run.status, kExitOk) << run.err;
  EXPECT_NE(run.out.find("solve"), std::string::npos) << run.out;
  EXPECT_TRUE(TakeSnapshot(work_).empty());
}

TEST_F(CliHelp, SolveHelpExitsZero) {
  const RunResult run = Run({"solve", "--help"});
  EXPECT_EQ(run.status, kExitOk) << run.err;
  EXPECT_NE(run.out.find("--drive"), std::string::npos) << run.out;
  EXPECT_TRUE(TakeSnapshot(work_).empty());
}

}  // namespace
}  // namespace lprcal

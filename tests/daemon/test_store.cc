// The daemon's store: schema and migrations, every record's round trip,
// recovery after a kill, and what the disk can do to it (read-only, full,
// SIGKILL in the middle of a transaction).

#include <gtest/gtest.h>
#include <sched.h>
#include <signal.h>
#include <sqlite3.h>
#include <sys/mount.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <limits>
#include <optional>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "cycle_writer.h"
#include "lprcal/drive_cycles.h"
#include "lprcal/frames.h"
#include "lprcal/simulate.h"
#include "store.h"

namespace lprcal {
namespace {

namespace fs = std::filesystem;

bool SameBits(double a, double b) {
  return std::memcmp(&a, &b, sizeof a) == 0;
}

// Bit-identical, doubles included (-0.0 is not 0.0 here).
void ExpectSameCycle(const CycleRecord& actual, const CycleRecord& expected, std::size_t index) {
  SCOPED_TRACE("cycle index " + std::to_string(index));
  EXPECT_EQ(actual.cycle, expected.cycle);
  EXPECT_EQ(actual.ranges, expected.ranges);
  EXPECT_EQ(actual.complete, expected.complete);
  EXPECT_EQ(actual.lost_ranges, expected.lost_ranges);
  EXPECT_TRUE(SameBits(actual.rx_realtime_s, expected.rx_realtime_s))
      << actual.rx_realtime_s << " vs " << expected.rx_realtime_s;
  EXPECT_TRUE(SameBits(actual.rx_monotonic_s, expected.rx_monotonic_s))
      << actual.rx_monotonic_s << " vs " << expected.rx_monotonic_s;
}

void ExpectSameCycles(const std::vector<CycleRecord>& actual,
                      const std::vector<CycleRecord>& expected) {
  ASSERT_EQ(actual.size(), expected.size());
  for (std::size_t i = 0; i < actual.size(); ++i) {
    ExpectSameCycle(actual[i], expected[i], i);
  }
}

void ExpectSameDrive(const Drive& actual, const Drive& expected) {
  EXPECT_EQ(actual.source, expected.source);
  EXPECT_EQ(actual.has_time, expected.has_time);
  EXPECT_EQ(actual.has_level, expected.has_level);
  EXPECT_EQ(actual.has_error_code, expected.has_error_code);
  ASSERT_EQ(actual.ranges.size(), expected.ranges.size());
  for (std::size_t i = 0; i < actual.ranges.size(); ++i) {
    SCOPED_TRACE("range " + std::to_string(i));
    const RangeMeasurement& a = actual.ranges[i];
    const RangeMeasurement& e = expected.ranges[i];
    EXPECT_EQ(a.transponder, e.transponder);
    EXPECT_TRUE(SameBits(a.range_m, e.range_m)) << a.range_m << " vs " << e.range_m;
    EXPECT_EQ(a.cycle, e.cycle);
    // NaN ("not given") comes back as a NaN, not necessarily the same payload.
    EXPECT_TRUE(SameBits(a.time_s, e.time_s) || (std::isnan(a.time_s) && std::isnan(e.time_s)))
        << a.time_s << " vs " << e.time_s;
    EXPECT_TRUE(SameBits(a.level_db, e.level_db) ||
                (std::isnan(a.level_db) && std::isnan(e.level_db)))
        << a.level_db << " vs " << e.level_db;
    EXPECT_EQ(a.error_code, e.error_code);
    EXPECT_EQ(a.source_line, e.source_line);
  }
}

// The content of cycle `index` of batch `batch`: a pure function, so a
// reader can tell a complete batch from a torn one.
CycleRecord TestCycle(std::int64_t batch, int index, int ranges) {
  CycleRecord cycle;
  const std::int64_t n = batch * 100 + index;
  cycle.cycle = static_cast<std::uint32_t>(n);
  cycle.complete = n % 7 != 0;
  cycle.lost_ranges = cycle.complete ? 0 : static_cast<std::uint32_t>(n % 5 + 1);
  cycle.rx_realtime_s = 1.7e9 + static_cast<double>(n) * 0.1 + 1.0 / 3.0;
  cycle.rx_monotonic_s = 12345.678 + static_cast<double>(n) * 0.1;
  for (int r = 0; r < ranges; ++r) {
    RangeRecord range;
    range.transponder = static_cast<std::uint16_t>(1 + (n + r) % 65534);
    range.distance_mm = (n + r) % 11 == 0 ? kNoDistance : static_cast<std::uint32_t>(n * 31 + r);
    range.level_db =
        (n + r) % 13 == 0 ? kLevelNotReported : static_cast<std::int8_t>(-(40 + (n + r) % 80));
    range.error = (n + r) % 17 == 0 ? static_cast<std::uint8_t>(RangeError::kPeakTooLow) : 0;
    cycle.ranges.push_back(range);
  }
  return cycle;
}

std::vector<CycleRecord> TestBatch(std::int64_t batch, int cycles = 100, int ranges = 30) {
  std::vector<CycleRecord> result;
  for (int i = 0; i < cycles; ++i) {
    result.push_back(TestCycle(batch, i, ranges));
  }
  return result;
}

// Throws what `action` throws and checks it is a StoreError whose message is
// `expected` (or contains every part of `parts`), on one line.
std::string StoreErrorOf(const std::function<void()>& action) {
  try {
    action();
  } catch (const StoreError& error) {
    const std::string message = error.what();
    EXPECT_EQ(message.find_first_of("\r\n"), std::string::npos) << "not one line: " << message;
    return message;
  } catch (const std::exception& error) {
    ADD_FAILURE() << "not a StoreError: " << error.what();
    return "";
  }
  ADD_FAILURE() << "no StoreError thrown";
  return "";
}

// The database as SQLite sees it, for what the Store does not expose.
class RawDatabase {
 public:
  explicit RawDatabase(const std::string& path) {
    if (sqlite3_open_v2(path.c_str(), &db_, SQLITE_OPEN_READWRITE, nullptr) != SQLITE_OK) {
      ADD_FAILURE() << "cannot open " << path << ": " << sqlite3_errmsg(db_);
    }
  }
  ~RawDatabase() { sqlite3_close(db_); }
  RawDatabase(const RawDatabase&) = delete;
  RawDatabase& operator=(const RawDatabase&) = delete;

  void Exec(const std::string& sql) {
    char* error = nullptr;
    if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &error) != SQLITE_OK) {
      ADD_FAILURE() << sql << ": " << (error != nullptr ? error : "?");
    }
    sqlite3_free(error);
  }
  // The first column of the first row as text ("" if none).
  std::string Query(const std::string& sql) {
    sqlite3_stmt* stmt = nullptr;
    if (sqlite3_prepare_v2(db_, sql.c_str(), -1, &stmt, nullptr) != SQLITE_OK) {
      ADD_FAILURE() << sql << ": " << sqlite3_errmsg(db_);
      return "";
    }
    std::string result;
    if (sqlite3_step(stmt) == SQLITE_ROW && sqlite3_column_text(stmt, 0) != nullptr) {
      result = reinterpret_cast<const char*>(sqlite3_column_text(stmt, 0));
    }
    sqlite3_finalize(stmt);
    return result;
  }

 private:
  sqlite3* db_ = nullptr;
};

// Puts this process in a mount namespace of its own, once, so a tmpfs a test
// mounts is seen by nobody else and disappears with the process whatever
// happens to the test. "" on success, else why not (not root, no
// CAP_SYS_ADMIN, threads already running).
std::string PrivateMountNamespace() {
  static const std::string result = [] {
    if (::unshare(CLONE_NEWNS) != 0) {
      return std::string("unshare(CLONE_NEWNS): ") + std::strerror(errno);
    }
    if (::mount(nullptr, "/", nullptr, MS_REC | MS_PRIVATE, nullptr) != 0) {
      return std::string("mount --make-rprivate /: ") + std::strerror(errno);
    }
    return std::string();
  }();
  return result;
}

// A fresh directory per test: ctest runs tests in parallel processes.
class StoreTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() / ("lprcal_test_store_" + std::to_string(::getpid()) + "_" +
                                        info->test_suite_name() + "_" + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    if (mounted_) {
      ::umount2(dir_.c_str(), MNT_DETACH);
    }
    fs::remove_all(dir_);
  }

  std::string db_path() const { return (dir_ / "lprcal.db").string(); }

  // A tmpfs of `size_kib` on the test directory; "" or why not.
  std::string MountTmpfs(int size_kib) {
    const std::string reason = PrivateMountNamespace();
    if (!reason.empty()) {
      return reason;
    }
    const std::string options = "size=" + std::to_string(size_kib) + "k";
    if (::mount("tmpfs", dir_.c_str(), "tmpfs", 0, options.c_str()) != 0) {
      return "mount -t tmpfs: " + std::string(std::strerror(errno));
    }
    mounted_ = true;
    return "";
  }
  std::string RemountReadOnly() {
    if (::mount("tmpfs", dir_.c_str(), "tmpfs", MS_REMOUNT | MS_RDONLY, nullptr) != 0) {
      return "mount -o remount,ro: " + std::string(std::strerror(errno));
    }
    return "";
  }

  fs::path dir_;
  bool mounted_ = false;
};

TEST_F(StoreTest, FreshDatabaseHasTheCurrentSchemaInWalMode) {
  {
    Store store(db_path());
    EXPECT_EQ(store.schema_version(), Store::kSchemaVersion);
    EXPECT_EQ(store.path(), db_path());
    EXPECT_TRUE(store.integrity_ok());
    EXPECT_TRUE(store.drives().empty());
    EXPECT_TRUE(store.calibrations().empty());
    EXPECT_TRUE(store.table_writes().empty());
    const DaemonState state = store.load_state();
    EXPECT_EQ(state.state, "idle");
    EXPECT_EQ(state.detail, "");
    EXPECT_EQ(state.drive_id, 0);
    EXPECT_EQ(state.calibration_id, 0);
  }
  RawDatabase raw(db_path());
  EXPECT_EQ(raw.Query("PRAGMA journal_mode"), "wal");
  EXPECT_EQ(raw.Query("PRAGMA user_version"), std::to_string(Store::kSchemaVersion));
  for (const char* table : {"drives", "cycles", "ranges", "imported_ranges", "calibrations",
                            "table_writes", "daemon_state"}) {
    EXPECT_EQ(
        raw.Query(std::string("SELECT count(*) FROM sqlite_schema WHERE name = '") + table + "'"),
        "1")
        << table;
  }
}

TEST_F(StoreTest, ReopeningAppliesNoMigrationTwice) {
  std::int64_t id = 0;
  {
    Store store(db_path());
    id = store.begin_drive("first", "sim:");
    store.append_cycles(id, TestBatch(0, 3, 2), 0);
  }
  for (int round = 0; round < 3; ++round) {
    Store store(db_path());
    EXPECT_EQ(store.schema_version(), Store::kSchemaVersion);
    ASSERT_EQ(store.drives().size(), 1U);
    EXPECT_EQ(store.load_cycles(id).size(), 3U);
  }
  RawDatabase raw(db_path());
  EXPECT_EQ(raw.Query("SELECT count(*) FROM daemon_state"), "1");
}

TEST_F(StoreTest, RefusesADatabaseNewerThanThisProgram) {
  { Store store(db_path()); }
  {
    RawDatabase raw(db_path());
    raw.Exec("PRAGMA user_version = " + std::to_string(Store::kSchemaVersion + 1));
  }
  const std::string message = StoreErrorOf([&] { Store store(db_path()); });
  EXPECT_EQ(message, db_path() + ": database schema version " +
                         std::to_string(Store::kSchemaVersion + 1) +
                         " is newer than this program's " + std::to_string(Store::kSchemaVersion) +
                         "; use a newer lprcal");
  RawDatabase raw(db_path());
  EXPECT_EQ(raw.Query("PRAGMA user_version"), std::to_string(Store::kSchemaVersion + 1));
}

TEST_F(StoreTest, AFailedMigrationLeavesTheDatabaseAsItWas) {
  // A version-0 database that already has a table the first migration
  // creates: the migration fails halfway, and its transaction takes back
  // what it had done.
  {
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(db_path().c_str(), &db), SQLITE_OK);
    ASSERT_EQ(sqlite3_exec(db, "CREATE TABLE calibrations (x)", nullptr, nullptr, nullptr),
              SQLITE_OK);
    sqlite3_close(db);
  }
  const std::string message = StoreErrorOf([&] { Store store(db_path()); });
  EXPECT_EQ(message,
            db_path() + ": migrate to schema version 1: table calibrations already exists");
  RawDatabase raw(db_path());
  EXPECT_EQ(raw.Query("PRAGMA user_version"), "0");
  EXPECT_EQ(raw.Query("SELECT count(*) FROM sqlite_schema WHERE name = 'drives'"), "0");
}

TEST_F(StoreTest, DriveLifecycle) {
  Store store(db_path());
  const double before = realtime_now_s();
  const std::int64_t id = store.begin_drive("bay 3 morning", "can:vcan0");
  const std::int64_t other = store.begin_drive("second", "modbus-tcp:10.0.0.2:502");
  EXPECT_NE(id, other);

  std::optional<DriveInfo> info = store.drive(id);
  ASSERT_TRUE(info.has_value());
  EXPECT_EQ(info->id, id);
  EXPECT_EQ(info->name, "bay 3 morning");
  EXPECT_EQ(info->origin, "recorded");
  EXPECT_EQ(info->state, "recording");
  EXPECT_EQ(info->source, "can:vcan0");
  EXPECT_GE(info->started_at, before - 1.0);
  EXPECT_LE(info->started_at, realtime_now_s() + 1.0);
  EXPECT_EQ(info->ended_at, 0.0);
  EXPECT_EQ(info->cycles, 0);
  EXPECT_EQ(info->ranges, 0);
  EXPECT_FALSE(store.last_unit_cycle(id).has_value());

  std::vector<CycleRecord> appended;
  std::int64_t lost = 0;
  std::int64_t ranges = 0;
  const std::vector<std::pair<int, std::uint64_t>> batches = {{10, 0}, {1, 3}, {0, 2}, {25, 0}};
  for (std::size_t b = 0; b < batches.size(); ++b) {
    const std::vector<CycleRecord> batch =
        TestBatch(static_cast<std::int64_t>(b), batches[b].first, 5);
    store.append_cycles(id, batch, batches[b].second);
    for (const CycleRecord& cycle : batch) {
      lost += cycle.lost_ranges;
      ranges += static_cast<std::int64_t>(cycle.ranges.size());
      appended.push_back(cycle);
    }
  }
  info = store.drive(id);
  ASSERT_TRUE(info.has_value());
  EXPECT_EQ(info->cycles, 36);
  EXPECT_EQ(info->ranges, ranges);
  EXPECT_EQ(info->missed_cycles, 5);
  EXPECT_EQ(info->lost_ranges, lost);
  EXPECT_GT(lost, 0);
  ASSERT_TRUE(store.last_unit_cycle(id).has_value());
  EXPECT_EQ(*store.last_unit_cycle(id), appended.back().cycle);
  ExpectSameCycles(store.load_cycles(id), appended);
  EXPECT_TRUE(store.load_cycles(other).empty());

  store.finish_drive(id, "complete");
  info = store.drive(id);
  EXPECT_EQ(info->state, "complete");
  EXPECT_GE(info->ended_at, info->started_at);
  EXPECT_EQ(info->cycles, 36);

  const std::vector<DriveInfo> all = store.drives();
  ASSERT_EQ(all.size(), 2U);
  EXPECT_EQ(all[0].id, id);
  EXPECT_EQ(all[0].state, "complete");
  EXPECT_EQ(all[1].id, other);
  EXPECT_EQ(all[1].state, "recording");
  EXPECT_FALSE(store.drive(other + 100).has_value());

  // What a finished drive refuses, and nothing of it is stored.
  EXPECT_EQ(StoreErrorOf([&] { store.append_cycles(id, TestBatch(9, 2, 2), 0); }),
            db_path() + ": append cycles to drive " + std::to_string(id) + ": drive " +
                std::to_string(id) + " is recorded and complete, not recording");
  EXPECT_EQ(StoreErrorOf([&] { store.finish_drive(id, "complete"); }),
            db_path() + ": finish drive " + std::to_string(id) + ": drive " + std::to_string(id) +
                " is complete, not recording");
  EXPECT_EQ(StoreErrorOf([&] { store.append_cycles(999, TestBatch(9, 2, 2), 0); }),
            db_path() + ": append cycles to drive 999: no such drive 999");
  EXPECT_THROW(store.finish_drive(other, "done"), std::invalid_argument);
  EXPECT_EQ(store.drive(id)->cycles, 36);
  ExpectSameCycles(store.load_cycles(id), appended);
  EXPECT_EQ(StoreErrorOf([&] { store.load_cycles(999); }),
            db_path() + ": load cycles of drive 999: no such drive 999");

  store.finish_drive(other, "interrupted");
  EXPECT_EQ(store.drive(other)->state, "interrupted");
}

TEST_F(StoreTest, LoadCyclesReturnsExactlyWhatWasAppended) {
  Store store(db_path());
  const std::int64_t id = store.begin_drive("edge values", "test");
  std::vector<CycleRecord> cycles = TestBatch(0, 20, 30);
  // The corners of every field, doubles that no decimal writes exactly, and
  // the sign of zero.
  cycles[0].rx_realtime_s = -0.0;
  cycles[0].rx_monotonic_s = 0.0;
  cycles[1].rx_realtime_s = std::numeric_limits<double>::denorm_min();
  cycles[1].rx_monotonic_s = std::numeric_limits<double>::max();
  cycles[2].rx_realtime_s = 0.1 + 0.2;
  cycles[2].rx_monotonic_s = std::nextafter(1.7e9, 2e9);
  cycles[3].cycle = 0xFFFFFFFFU;
  cycles[3].lost_ranges = 0xFFFFFFFFU;
  cycles[3].ranges = {{65535, 0xFFFFFF, -128, 255}, {0, 0, 127, 0}, {1, 1, -127, 5}};
  cycles[4].ranges.clear();
  cycles[4].complete = false;
  cycles[5].cycle = 0;
  store.append_cycles(id, cycles, 0);
  ExpectSameCycles(store.load_cycles(id), cycles);
  ASSERT_TRUE(store.last_unit_cycle(id).has_value());
  EXPECT_EQ(*store.last_unit_cycle(id), cycles.back().cycle);
}

TEST_F(StoreTest, LastUnitCycleIsTheLastArrivedNotTheLargest) {
  Store store(db_path());
  const std::int64_t id = store.begin_drive("wrap", "test");
  std::vector<CycleRecord> cycles = TestBatch(0, 3, 1);
  cycles[0].cycle = 0xFFFFFFFEU;
  cycles[1].cycle = 0xFFFFFFFFU;
  cycles[2].cycle = 0;  // the counter wrapped
  store.append_cycles(id, cycles, 0);
  EXPECT_EQ(store.last_unit_cycle(id), std::optional<std::uint32_t>(0));
  EXPECT_FALSE(store.last_unit_cycle(id + 1).has_value());
}

TEST_F(StoreTest, AppendingNothingChangesNothingButTheMissedCount) {
  Store store(db_path());
  const std::int64_t id = store.begin_drive("quiet", "test");
  store.append_cycles(id, {}, 4);
  const DriveInfo info = *store.drive(id);
  EXPECT_EQ(info.cycles, 0);
  EXPECT_EQ(info.missed_cycles, 4);
  EXPECT_TRUE(store.load_cycles(id).empty());
}

TEST_F(StoreTest, LoadDriveOfARecordedDriveIsDriveFromCycles) {
  Store store(db_path());
  const std::int64_t id = store.begin_drive("recorded", "can:vcan0");
  std::vector<CycleRecord> all;
  for (int batch = 0; batch < 3; ++batch) {
    const std::vector<CycleRecord> cycles = TestBatch(batch, 40, 6);
    store.append_cycles(id, cycles, 0);
    all.insert(all.end(), cycles.begin(), cycles.end());
  }
  const std::string source = "store:" + db_path() + "#drive=" + std::to_string(id);
  const Drive drive = store.load_drive(id);
  EXPECT_EQ(drive.source, source);
  ExpectSameDrive(drive, drive_from_cycles(all, source));
  EXPECT_EQ(drive.ranges.size(), 3U * 40U * 6U);
  EXPECT_EQ(StoreErrorOf([&] { store.load_drive(777); }),
            db_path() + ": load drive 777: no such drive 777");
}

TEST_F(StoreTest, ImportedDriveRoundTripsExactly) {
  Drive drive;
  drive.source = "/home/op/bay3/drive.csv";
  drive.has_time = true;
  drive.has_level = true;
  drive.has_error_code = true;
  const double values[] = {12.3456,
                           0.1 + 0.2,
                           -0.0,
                           0.0,
                           std::numeric_limits<double>::denorm_min(),
                           std::numeric_limits<double>::max(),
                           std::nextafter(30.0, 31.0),
                           16777.214};
  int line = 2;
  std::int64_t cycle = -5;
  for (const double value : values) {
    RangeMeasurement m;
    m.transponder = line % 3 == 0 ? 2147483647 : line;
    m.range_m = value;
    m.cycle = cycle;
    m.time_s = line % 4 == 0 ? kNotGiven : value / 3.0;
    m.level_db = line % 3 == 0 ? kNotGiven : -61.5 - line;
    m.error_code = line % 2 == 0 ? 0 : 2147483647;
    m.source_line = line;
    drive.ranges.push_back(m);
    line += 3;
    if (line % 2 == 0) {
      ++cycle;
    }
  }
  drive.ranges[3].cycle = std::numeric_limits<std::int64_t>::min();
  drive.ranges[4].cycle = std::numeric_limits<std::int64_t>::max();
  drive.ranges[5].time_s = -0.0;
  drive.ranges[6].level_db = -0.0;

  Store store(db_path());
  const std::int64_t id = store.import_drive("bay 3 import", drive);
  ExpectSameDrive(store.load_drive(id), drive);

  const DriveInfo info = *store.drive(id);
  EXPECT_EQ(info.name, "bay 3 import");
  EXPECT_EQ(info.origin, "imported");
  EXPECT_EQ(info.state, "complete");
  EXPECT_EQ(info.source, drive.source);
  EXPECT_EQ(info.ranges, 8);
  EXPECT_EQ(info.cycles, 6);  // distinct: -5, -4, min, max, -3, -2
  EXPECT_GT(info.ended_at, 0.0);
  EXPECT_TRUE(store.load_cycles(id).empty());
  EXPECT_THROW(store.append_cycles(id, TestBatch(0, 1, 1), 0), StoreError);
  EXPECT_THROW(store.finish_drive(id, "complete"), StoreError);

  // Flags as the file had them, and a drive without optional columns.
  Drive bare;
  bare.source = "bare.csv";
  bare.ranges.push_back(RangeMeasurement{7, 1.5, 1, kNotGiven, kNotGiven, 0, 2});
  const std::int64_t bare_id = store.import_drive("bare", bare);
  ExpectSameDrive(store.load_drive(bare_id), bare);
}

TEST_F(StoreTest, ImportedSimulatedDriveRoundTrips) {
  SimulationOptions options;
  options.kind = SiteKind::kSeed;
  options.seed = 3;
  const Simulation simulation = simulate(options);
  Store store(db_path());
  const std::int64_t id = store.import_drive("simulated", simulation.drive);
  ExpectSameDrive(store.load_drive(id), simulation.drive);
}

TEST_F(StoreTest, CalibrationLifecycle) {
  Store store(db_path());
  const std::int64_t drive = store.begin_drive("d", "test");
  store.finish_drive(drive, "complete");
  const double before = realtime_now_s();
  const std::int64_t id =
      store.begin_calibration(drive, "/etc/lprcal/site.toml", "[site]\nname = \"bay 3\"\n",
                              R"({"loss":"cauchy"})", "0.1.0");
  std::optional<CalibrationRecord> record = store.calibration(id);
  ASSERT_TRUE(record.has_value());
  EXPECT_EQ(record->id, id);
  EXPECT_EQ(record->drive_id, drive);
  EXPECT_EQ(record->state, "running");
  EXPECT_GE(record->started_at, before - 1.0);
  EXPECT_EQ(record->finished_at, 0.0);
  EXPECT_EQ(record->program_version, "0.1.0");
  EXPECT_EQ(record->site_source, "/etc/lprcal/site.toml");
  EXPECT_EQ(record->site_text, "[site]\nname = \"bay 3\"\n");
  EXPECT_EQ(record->options_json, R"({"loss":"cauchy"})");
  EXPECT_EQ(record->survey_json, "");
  EXPECT_FALSE(record->usable);

  const std::string survey_json(100000, 'x');  // the size of a real survey
  store.finish_calibration(id, "done", "converged after 12 iterations", survey_json, true, false);
  record = store.calibration(id);
  EXPECT_EQ(record->state, "done");
  EXPECT_GE(record->finished_at, record->started_at);
  EXPECT_EQ(record->summary_line, "converged after 12 iterations");
  EXPECT_EQ(record->survey_json, survey_json);
  EXPECT_TRUE(record->usable);
  EXPECT_FALSE(record->all_ok);

  const std::int64_t failed = store.begin_calibration(drive, "site.toml", "text", "{}", "0.1.0");
  store.finish_calibration(failed, "failed", "site.toml:3: field 'x': bad", "", false, false);

  const std::vector<CalibrationRecord> all = store.calibrations();
  ASSERT_EQ(all.size(), 2U);
  EXPECT_EQ(all[0].id, id);
  EXPECT_EQ(all[0].summary_line, "converged after 12 iterations");
  EXPECT_EQ(all[0].survey_json, "") << "the list leaves the survey out";
  EXPECT_EQ(all[0].site_text, "") << "the list leaves the site text out";
  EXPECT_EQ(all[0].options_json, R"({"loss":"cauchy"})");
  EXPECT_EQ(all[1].id, failed);
  EXPECT_EQ(all[1].state, "failed");
  EXPECT_FALSE(store.calibration(failed + 10).has_value());

  EXPECT_EQ(StoreErrorOf([&] { store.finish_calibration(id, "done", "", "", true, true); }),
            db_path() + ": finish calibration " + std::to_string(id) + ": calibration " +
                std::to_string(id) + " is done, not running");
  EXPECT_EQ(StoreErrorOf([&] { store.begin_calibration(99, "s", "t", "{}", "v"); }),
            db_path() + ": begin calibration of drive 99: no such drive 99");
  EXPECT_THROW(store.finish_calibration(id, "ok", "", "", true, true), std::invalid_argument);
  EXPECT_EQ(store.calibrations().size(), 2U);
}

TEST_F(StoreTest, TableWritesKeepBothTables) {
  Store store(db_path());
  const std::int64_t drive = store.begin_drive("d", "test");
  const std::int64_t calibration = store.begin_calibration(drive, "s", "t", "{}", "v");
  store.finish_calibration(calibration, "done", "ok", "{}", true, true);

  const TransponderTable previous = {{1, 0, 0, 11000}, {2, -2147483647 - 1, 2147483647, -5}};
  TransponderTable written;
  for (std::uint16_t id = 1; id <= 40; ++id) {
    written.push_back({id, id * 1000 - 7, -id * 333, 11000 + id});
  }
  const std::int64_t write = store.begin_table_write(calibration, "write", previous, written);
  std::optional<TableWriteRecord> record = store.table_write(write);
  ASSERT_TRUE(record.has_value());
  EXPECT_EQ(record->calibration_id, calibration);
  EXPECT_EQ(record->kind, "write");
  EXPECT_EQ(record->state, "writing");
  EXPECT_GT(record->started_at, 0.0);
  EXPECT_EQ(record->finished_at, 0.0);
  EXPECT_EQ(record->previous, previous);
  EXPECT_EQ(record->written, written);
  EXPECT_EQ(record->previous_crc, table_crc(previous));
  EXPECT_EQ(record->written_crc, table_crc(written));
  EXPECT_NE(record->written_crc, 0U);

  store.finish_table_write(write, "verified", "40 entries written, CRC 0x1234abcd read back");
  record = store.table_write(write);
  EXPECT_EQ(record->state, "verified");
  EXPECT_EQ(record->message, "40 entries written, CRC 0x1234abcd read back");
  EXPECT_GE(record->finished_at, record->started_at);

  // A rollback to an empty table, which belongs to no calibration.
  const std::int64_t rollback = store.begin_table_write(0, "rollback", written, {});
  record = store.table_write(rollback);
  EXPECT_EQ(record->calibration_id, 0);
  EXPECT_EQ(record->kind, "rollback");
  EXPECT_EQ(record->previous, written);
  EXPECT_TRUE(record->written.empty());
  EXPECT_EQ(record->written_crc, 0U);
  store.finish_table_write(rollback, "failed", "unit did not answer");

  const std::vector<TableWriteRecord> all = store.table_writes();
  ASSERT_EQ(all.size(), 2U);
  EXPECT_EQ(all[0].id, write);
  EXPECT_EQ(all[0].written, written);
  EXPECT_EQ(all[1].id, rollback);
  EXPECT_EQ(all[1].state, "failed");
  EXPECT_FALSE(store.table_write(rollback + 1).has_value());

  EXPECT_THROW(store.begin_table_write(0, "write", previous, written), std::invalid_argument);
  EXPECT_THROW(store.begin_table_write(calibration, "erase", previous, written),
               std::invalid_argument);
  EXPECT_EQ(StoreErrorOf([&] { store.begin_table_write(55, "write", previous, written); }),
            db_path() + ": begin table write: no such calibration 55");
  EXPECT_EQ(StoreErrorOf([&] { store.finish_table_write(write, "failed", "again"); }),
            db_path() + ": finish table write " + std::to_string(write) + ": table write " +
                std::to_string(write) + " is verified, not writing");
  EXPECT_EQ(store.table_writes().size(), 2U);
}

TEST_F(StoreTest, DaemonStateSurvivesReopening) {
  DaemonState saved;
  saved.state = "failed";
  saved.detail = "write of calibration 4 failed: CRC mismatch";
  saved.drive_id = 3;
  saved.calibration_id = 4;
  saved.updated_at = 1.7e9 + 0.125;
  {
    Store store(db_path());
    store.save_state(saved);
  }
  {
    Store store(db_path());
    const DaemonState loaded = store.load_state();
    EXPECT_EQ(loaded.state, saved.state);
    EXPECT_EQ(loaded.detail, saved.detail);
    EXPECT_EQ(loaded.drive_id, saved.drive_id);
    EXPECT_EQ(loaded.calibration_id, saved.calibration_id);
    EXPECT_EQ(loaded.updated_at, saved.updated_at);

    DaemonState idle;
    const double before = realtime_now_s();
    store.save_state(idle);  // updated_at 0: stamped now
    EXPECT_GE(store.load_state().updated_at, before - 1.0);
    EXPECT_EQ(store.load_state().state, "idle");
  }
  RawDatabase raw(db_path());
  EXPECT_EQ(raw.Query("SELECT count(*) FROM daemon_state"), "1");
}

TEST_F(StoreTest, RecoverAfterRestartMarksWhatWasRunning) {
  std::int64_t old_drive = 0;
  std::int64_t current = 0;
  std::int64_t done_drive = 0;
  std::int64_t calibration = 0;
  std::int64_t write = 0;
  std::vector<CycleRecord> cycles = TestBatch(0, 5, 2);
  {
    Store store(db_path());
    EXPECT_EQ(store.recover_after_restart(false), "");
    done_drive = store.begin_drive("done", "test");
    store.finish_drive(done_drive, "complete");
    old_drive = store.begin_drive("old", "test");
    store.append_cycles(old_drive, cycles, 0);
    current = store.begin_drive("current", "test");
    store.append_cycles(current, TestBatch(1, 2, 2), 0);
    calibration = store.begin_calibration(done_drive, "s", "t", "{}", "v");
    const std::int64_t finished = store.begin_calibration(done_drive, "s", "t", "{}", "v");
    store.finish_calibration(finished, "cancelled", "cancelled by the operator", "", false, false);
    write = store.begin_table_write(0, "rollback", {{1, 2, 3, 4}}, {});
    DaemonState state;
    state.state = "recording";
    state.drive_id = current;
    store.save_state(state);
    // The daemon is killed here: nothing is finished.
  }
  Store store(db_path());
  EXPECT_EQ(store.recover_after_restart(true),
            "recovered: drive " + std::to_string(old_drive) + " interrupted, calibration " +
                std::to_string(calibration) + " interrupted, table write " + std::to_string(write) +
                " interrupted");
  const DriveInfo old_info = *store.drive(old_drive);
  EXPECT_EQ(old_info.state, "interrupted");
  // It ended when its last cycle came in, not at the restart.
  EXPECT_EQ(old_info.ended_at, cycles.back().rx_realtime_s);
  EXPECT_EQ(store.drive(current)->state, "recording");
  EXPECT_EQ(store.drive(done_drive)->state, "complete");
  const CalibrationRecord record = *store.calibration(calibration);
  EXPECT_EQ(record.state, "interrupted");
  EXPECT_GT(record.finished_at, 0.0);
  EXPECT_EQ(record.summary_line, "interrupted: the daemon stopped before the calibration finished");
  EXPECT_EQ(store.calibrations()[1].state, "cancelled");
  const TableWriteRecord write_record = *store.table_write(write);
  EXPECT_EQ(write_record.state, "interrupted");
  EXPECT_EQ(write_record.message,
            "interrupted: the daemon stopped during the write; the unit's table is unknown until "
            "read back");
  EXPECT_EQ(store.load_state().state, "recording") << "the daemon's state is the daemon's";

  // The kept drive goes on where it stopped.
  store.append_cycles(current, TestBatch(2, 2, 2), 0);
  EXPECT_EQ(store.drive(current)->cycles, 4);
  EXPECT_EQ(store.recover_after_restart(true), "");

  // Without keeping, the current drive is interrupted too; with no cycles it
  // ends where it started.
  const std::int64_t empty = store.begin_drive("empty", "test");
  EXPECT_EQ(store.recover_after_restart(false), "recovered: drive " + std::to_string(current) +
                                                    " interrupted, drive " + std::to_string(empty) +
                                                    " interrupted");
  EXPECT_EQ(store.drive(empty)->ended_at, store.drive(empty)->started_at);
  EXPECT_EQ(store.recover_after_restart(false), "");
}

TEST_F(StoreTest, OpenErrorsNameThePathAndTheCause) {
  const std::string missing_dir = (dir_ / "no" / "such" / "dir" / "lprcal.db").string();
  EXPECT_EQ(StoreErrorOf([&] { Store store(missing_dir); }),
            missing_dir + ": open: unable to open database file (No such file or directory)");

  const std::string garbage = db_path();
  std::ofstream(garbage) << std::string(8192, 'g');
  EXPECT_EQ(StoreErrorOf([&] { Store store(garbage); }),
            garbage + ": open: file is not a database");

  EXPECT_EQ(StoreErrorOf([&] { Store store(dir_.string()); }),
            dir_.string() + ": open: unable to open database file (Is a directory)");
}

TEST_F(StoreTest, IntegrityCheckSeesADamagedFile) {
  std::int64_t id = 0;
  {
    Store store(db_path());
    id = store.begin_drive("d", "test");
    for (int batch = 0; batch < 5; ++batch) {
      store.append_cycles(id, TestBatch(batch), 0);
    }
    EXPECT_TRUE(store.integrity_ok());
  }
  // Overwrites a page in the middle of the ranges table (the header and the
  // schema stay readable, so the file still opens).
  const auto size = fs::file_size(db_path());
  ASSERT_GT(size, 200000U);
  {
    std::fstream file(db_path(), std::ios::in | std::ios::out | std::ios::binary);
    file.seekp(static_cast<std::streamoff>(size / 2 / 4096 * 4096 + 100));
    const std::string junk(2000, '\x5a');
    file.write(junk.data(), static_cast<std::streamsize>(junk.size()));
  }
  Store store(db_path());
  EXPECT_FALSE(store.integrity_ok());
}

TEST_F(StoreTest, ReadOnlyFileSystemIsRefusedAtOpen) {
  const std::string reason = MountTmpfs(1024);
  if (!reason.empty()) {
    GTEST_SKIP() << "cannot mount a tmpfs to make read-only (" << reason
                 << "); chmod does not stop root";
  }
  {
    Store store(db_path());
    store.begin_drive("d", "test");
  }
  const std::string remount = RemountReadOnly();
  ASSERT_EQ(remount, "");
  EXPECT_EQ(StoreErrorOf([&] { Store store(db_path()); }),
            db_path() + ": open: database file is not writable (Read-only file system)");
  // A new database there: the directory is what cannot be written.
  const std::string fresh = (dir_ / "fresh.db").string();
  EXPECT_EQ(StoreErrorOf([&] { Store store(fresh); }),
            fresh + ": open: directory '" + dir_.string() +
                "' is not writable (Read-only file system); the journal files are created "
                "beside the database");
  EXPECT_FALSE(fs::exists(fresh));
}

TEST_F(StoreTest, FullDiskFailsTheBatchAndKeepsEverythingCommitted) {
  const std::string reason = MountTmpfs(512);
  if (!reason.empty()) {
    GTEST_SKIP() << "cannot mount a small tmpfs to fill (" << reason << ")";
  }
  std::int64_t id = 0;
  std::int64_t committed = 0;
  std::string message;
  {
    Store store(db_path());
    id = store.begin_drive("filling", "test");
    for (std::int64_t batch = 0; batch < 1000; ++batch) {
      try {
        store.append_cycles(id, TestBatch(batch, 20, 30), 0);
        ++committed;
      } catch (const StoreError& error) {
        message = error.what();
        break;
      }
    }
    ASSERT_FALSE(message.empty()) << "the disk never filled";
    ASSERT_GT(committed, 0);
    EXPECT_EQ(message.rfind(db_path() + ": append cycles to drive " + std::to_string(id) + ": ", 0),
              0U)
        << message;
    EXPECT_NE(message.find("database or disk is full"), std::string::npos) << message;
    EXPECT_NE(message.find("(No space left on device)"), std::string::npos) << message;
    // The same connection sees the committed batches and no part of the failed one.
    EXPECT_EQ(static_cast<std::int64_t>(store.load_cycles(id).size()), committed * 20);
    EXPECT_EQ(store.drive(id)->cycles, committed * 20);
    // It stays full: the next batch fails the same way and changes nothing.
    EXPECT_THROW(store.append_cycles(id, TestBatch(committed, 20, 30), 0), StoreError);
    EXPECT_EQ(store.drive(id)->cycles, committed * 20);
  }
  Store store(db_path());
  EXPECT_TRUE(store.integrity_ok());
  std::vector<CycleRecord> expected;
  for (std::int64_t batch = 0; batch < committed; ++batch) {
    const std::vector<CycleRecord> cycles = TestBatch(batch, 20, 30);
    expected.insert(expected.end(), cycles.begin(), cycles.end());
  }
  ExpectSameCycles(store.load_cycles(id), expected);
  EXPECT_EQ(store.drive(id)->cycles, committed * 20);
  EXPECT_EQ(store.drive(id)->ranges, committed * 20 * 30);
}

// A recorder killed with SIGKILL at a random moment, five times over, on one
// drive: after each kill the database is intact, every batch is there
// completely or not at all, and the arrival numbers run on without a gap.
TEST_F(StoreTest, SigkillAtAnyMomentLosesNoCommittedBatchAndTearsNone) {
  constexpr int kCycles = 100;
  constexpr int kRanges = 30;
  std::int64_t id = 0;
  {
    Store store(db_path());
    id = store.begin_drive("crashing", "test");
  }
  const unsigned seed = std::random_device{}();
  SCOPED_TRACE("seed " + std::to_string(seed));
  std::mt19937 random(seed);
  std::int64_t previous_batches = 0;
  int kills_after_a_commit = 0;
  for (int round = 0; round < 5; ++round) {
    SCOPED_TRACE("round " + std::to_string(round));
    int ready[2];
    ASSERT_EQ(::pipe(ready), 0);
    const pid_t child = ::fork();
    ASSERT_GE(child, 0);
    if (child == 0) {
      // The recorder: resumes after the last stored batch and appends until killed.
      ::close(ready[0]);
      try {
        Store store(db_path());
        const std::optional<std::uint32_t> last = store.last_unit_cycle(id);
        std::int64_t batch = last ? *last / kCycles + 1 : 0;
        const char byte = 'r';
        if (::write(ready[1], &byte, 1) != 1) {
          ::_exit(3);
        }
        for (int i = 0; i < 100000; ++i, ++batch) {
          store.append_cycles(id, TestBatch(batch, kCycles, kRanges), 1);
        }
      } catch (const std::exception& error) {
        std::cerr << "child: " << error.what() << "\n";
        ::_exit(2);
      }
      ::_exit(0);
    }
    ::close(ready[1]);
    char byte = 0;
    ASSERT_EQ(::read(ready[0], &byte, 1), 1) << "the recorder did not start";
    ::close(ready[0]);
    // Up to a few batches' time. Sanitized builds (scripts/sanitizer-tests.sh)
    // append several times slower, so their window is wider, or no kill
    // would come after a commit.
#ifdef __SANITIZE_ADDRESS__
    constexpr int kLongestPauseUs = 600000;
#else
    constexpr int kLongestPauseUs = 150000;
#endif
    std::this_thread::sleep_for(std::chrono::microseconds(
        std::uniform_int_distribution<int>(2000, kLongestPauseUs)(random)));
    ASSERT_EQ(::kill(child, SIGKILL), 0);
    int status = 0;
    ASSERT_EQ(::waitpid(child, &status, 0), child);
    ASSERT_TRUE(WIFSIGNALED(status)) << "the recorder ended by itself, status " << status;

    Store store(db_path());
    ASSERT_TRUE(store.integrity_ok());
    const std::vector<CycleRecord> cycles = store.load_cycles(id);
    ASSERT_EQ(cycles.size() % kCycles, 0U) << "a torn batch";
    const auto batches = static_cast<std::int64_t>(cycles.size() / kCycles);
    EXPECT_GE(batches, previous_batches) << "committed batches were lost";
    kills_after_a_commit += batches > previous_batches ? 1 : 0;
    previous_batches = batches;
    for (std::size_t i = 0; i < cycles.size(); ++i) {
      const CycleRecord expected =
          TestCycle(static_cast<std::int64_t>(i / kCycles), static_cast<int>(i % kCycles), kRanges);
      ExpectSameCycle(cycles[i], expected, i);
      if (::testing::Test::HasFailure()) {
        FAIL() << "stored cycle " << i << " is not what was appended";
      }
    }
    const DriveInfo info = *store.drive(id);
    EXPECT_EQ(info.state, "recording");
    EXPECT_EQ(info.cycles, batches * kCycles) << "counters and rows disagree";
    EXPECT_EQ(info.ranges, batches * kCycles * kRanges);
    EXPECT_EQ(info.missed_cycles, batches);
    RawDatabase raw(db_path());
    const std::string where = " FROM cycles WHERE drive_id = " + std::to_string(id);
    EXPECT_EQ(raw.Query("SELECT count(*)" + where), std::to_string(batches * kCycles));
    if (batches > 0) {
      EXPECT_EQ(raw.Query("SELECT min(seq)" + where), "1");
      EXPECT_EQ(raw.Query("SELECT max(seq)" + where), std::to_string(batches * kCycles));
    }
    EXPECT_EQ(raw.Query("SELECT count(*) FROM ranges WHERE drive_id = " + std::to_string(id)),
              std::to_string(batches * kCycles * kRanges));
  }
  std::cout << "[          ] " << previous_batches << " batches survived 5 kills ("
            << kills_after_a_commit << " rounds committed before the kill)\n";
  EXPECT_GT(previous_batches, 0) << "no kill came after a commit: the test proved little";
}

// The recorder's budget is one batch per second; this measures a batch of
// 100 cycles x 30 ranges (one second of a 100 Hz unit) with synchronous=FULL.
// LPRCAL_APPEND_BATCHES=1000 measures a whole 1e5-cycle drive.
TEST_F(StoreTest, AppendIsFastEnoughForTheRecorder) {
  const char* batches_env = std::getenv("LPRCAL_APPEND_BATCHES");
  const int batch_count = batches_env != nullptr ? std::max(1, std::atoi(batches_env)) : 200;
  Store store(db_path());
  const std::int64_t id = store.begin_drive("timing", "test");
  std::vector<std::vector<CycleRecord>> batches;
  for (int b = 0; b < batch_count; ++b) {
    batches.push_back(TestBatch(b));
  }
  std::vector<double> seconds;
  for (const std::vector<CycleRecord>& batch : batches) {
    const auto start = std::chrono::steady_clock::now();
    store.append_cycles(id, batch, 0);
    seconds.push_back(
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  }
  double total = 0.0;
  double worst = 0.0;
  for (const double s : seconds) {
    total += s;
    worst = std::max(worst, s);
  }
  const double mean = total / batch_count;
  std::cout << "[          ] append_cycles, " << batch_count
            << " batches of 100 cycles x 30 ranges: mean " << mean * 1e3 << " ms, worst "
            << worst * 1e3 << " ms, total " << total << " s (1e5 cycles: ~" << mean * 1000.0
            << " s)\n";
  RecordProperty("append_batch_mean_ms", std::to_string(mean * 1e3));
  // Generous: a loaded CI box with a slow fsync still has to keep up.
  EXPECT_LT(mean, 0.25);

  const auto start = std::chrono::steady_clock::now();
  const std::vector<CycleRecord> loaded = store.load_cycles(id);
  const double load_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::cout << "[          ] load_cycles of " << loaded.size() << " cycles: " << load_s * 1e3
            << " ms\n";
  EXPECT_EQ(loaded.size(), static_cast<std::size_t>(batch_count) * 100U);
}

// --- the recorder's writer thread (cycle_writer.h)

TEST_F(StoreTest, CycleWriterCommitsEverythingHandedOverInOrderInBoundedTransactions) {
  std::int64_t id = 0;
  {
    Store store(db_path());
    id = store.begin_drive("written", "test");
  }
  std::vector<CycleRecord> expected;
  {
    CycleWriter writer(db_path(), std::chrono::milliseconds(50));
    writer.begin(id);
    // 25 hand-overs of 100 cycles, the way the loop hands them over, and 7
    // missed cycles counted along the way.
    for (std::int64_t batch = 0; batch < 25; ++batch) {
      std::vector<CycleRecord> cycles = TestBatch(batch, 100, 6);
      expected.insert(expected.end(), cycles.begin(), cycles.end());
      writer.hand_over(std::move(cycles), batch == 3 ? 7 : 0);
    }
    EXPECT_EQ(writer.flush(), 0U);
    const CycleWriter::Status status = writer.status();
    EXPECT_EQ(status.pending_cycles, 0U);
    EXPECT_EQ(status.committed_cycles, 2500U);
    EXPECT_TRUE(status.store_error.empty()) << status.store_error;
    // However the hand-overs and the writer interleaved, no transaction is larger than the bound.
    EXPECT_GE(status.transactions, (2500 + CycleWriter::kMaxCyclesPerTransaction - 1) /
                                       CycleWriter::kMaxCyclesPerTransaction);
  }
  Store store(db_path());
  ExpectSameCycles(store.load_cycles(id), expected);
  EXPECT_EQ(store.drive(id)->missed_cycles, 7);
}

TEST_F(StoreTest, CycleWriterKeepsWhatTheFullDiskRefusesAndCommitsItWhenSpaceReturns) {
  const std::string reason = MountTmpfs(512);
  if (!reason.empty()) {
    GTEST_SKIP() << "cannot mount a small tmpfs to fill (" << reason << ")";
  }
  std::int64_t id = 0;
  {
    Store store(db_path());
    id = store.begin_drive("filling", "test");
  }
  const fs::path filler = dir_ / "filler";
  std::vector<CycleRecord> expected;
  {
    CycleWriter writer(db_path(), std::chrono::milliseconds(20));
    writer.begin(id);
    {
      // Fill the tmpfs to the last byte.
      std::ofstream out(filler, std::ios::binary);
      const std::string block(4096, 'x');
      while (out.write(block.data(), static_cast<std::streamsize>(block.size()))) {
      }
    }
    std::size_t left = 0;
    for (std::int64_t batch = 0; batch < 200 && left == 0; ++batch) {
      std::vector<CycleRecord> cycles = TestBatch(batch, 20, 30);
      expected.insert(expected.end(), cycles.begin(), cycles.end());
      writer.hand_over(std::move(cycles), 0);
      left = writer.flush();
    }
    ASSERT_GT(left, 0U) << "the disk never filled";
    CycleWriter::Status status = writer.status();
    EXPECT_NE(status.store_error.find("(No space left on device)"), std::string::npos)
        << status.store_error;
    EXPECT_EQ(status.pending_cycles, left);
    // Still refused on the next attempt, still kept.
    std::vector<CycleRecord> more = TestBatch(500, 20, 30);
    expected.insert(expected.end(), more.begin(), more.end());
    writer.hand_over(std::move(more), 2);
    EXPECT_EQ(writer.flush(), left + 20);
    fs::remove(filler);
    // The writer retries on its own, without another hand-over.
    for (int i = 0; i < 500 && writer.status().pending_cycles > 0; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    status = writer.status();
    EXPECT_EQ(status.pending_cycles, 0U);
    EXPECT_TRUE(status.store_error.empty()) << status.store_error;
  }
  Store store(db_path());
  EXPECT_TRUE(store.integrity_ok());
  ExpectSameCycles(store.load_cycles(id), expected);
  EXPECT_EQ(store.drive(id)->missed_cycles, 2);
}

TEST_F(StoreTest, CycleWriterDiscardDropsThePendingCyclesAndANewDriveStartsClean) {
  std::int64_t finished = 0;
  std::int64_t next = 0;
  {
    Store store(db_path());
    finished = store.begin_drive("finished", "test");
    store.finish_drive(finished, "complete");
    next = store.begin_drive("next", "test");
  }
  CycleWriter writer(db_path(), std::chrono::milliseconds(20));
  writer.begin(finished);
  writer.hand_over(TestBatch(0, 10, 3), 0);
  // A finished drive takes no cycles: refused, named, kept.
  EXPECT_EQ(writer.flush(), 10U);
  EXPECT_NE(writer.status().store_error.find("drive " + std::to_string(finished)),
            std::string::npos)
      << writer.status().store_error;
  EXPECT_THROW(writer.begin(next), std::logic_error);
  writer.discard();
  EXPECT_EQ(writer.status().pending_cycles, 0U);
  writer.begin(next);
  EXPECT_TRUE(writer.status().store_error.empty());
  const std::vector<CycleRecord> cycles = TestBatch(1, 10, 3);
  writer.hand_over(cycles, 0);
  EXPECT_EQ(writer.flush(), 0U);
  Store store(db_path());
  ExpectSameCycles(store.load_cycles(next), cycles);
  EXPECT_TRUE(store.load_cycles(finished).empty());
}

}  // namespace
}  // namespace lprcal

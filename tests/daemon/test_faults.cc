// Faults around a running lprcald, with the real programs (docs/reliability.md):
// the disk filling up during a recording, read-only storage at start, the bus
// vanishing and coming back, a Modbus peer answering garbage or nothing, the
// wall clock jumping, and a solver fed NaN or huge ranges. Each time the
// daemon must say clearly what is wrong, keep going where it can, and lose
// nothing it had committed.

#include <fcntl.h>
#include <signal.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <map>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "daemon_harness.h"
#include "lprcal/drive_cycles.h"
#include "lprcal/io.h"
#include "store.h"

namespace lprcal {
namespace {

namespace fs = std::filesystem;
using harness::kBin;
using std::chrono::milliseconds;
using std::chrono::seconds;

// The drive's lines whose cycle (the first column, as the simulator writes
// it) passes `keep`, under the header.
std::string drive_subset(const std::string& text, const std::function<bool(long)>& keep) {
  std::istringstream in(text);
  std::string line;
  std::getline(in, line);
  std::string out = line + "\n";
  while (std::getline(in, line)) {
    if (keep(std::stol(line.substr(0, line.find(','))))) {
      out += line + "\n";
    }
  }
  return out;
}

// Stored cycles are the played ones, bit for bit, in order, none twice; the
// ones missing are exactly the drive's `missed_cycles`.
void expect_stored_as_played(const std::string& database, const std::vector<CycleRecord>& played,
                             std::int64_t expected_missed = -1) {
  Store store(database);
  EXPECT_TRUE(store.integrity_ok());
  const std::vector<CycleRecord> stored = store.load_cycles(1);
  ASSERT_FALSE(stored.empty());
  std::map<std::uint32_t, const CycleRecord*> by_counter;
  for (const CycleRecord& c : played) {
    by_counter[c.cycle] = &c;
  }
  for (std::size_t i = 0; i < stored.size(); ++i) {
    if (i > 0) {
      ASSERT_GT(stored[i].cycle, stored[i - 1].cycle) << "duplicate or reordered at " << i;
      ASSERT_GE(stored[i].rx_monotonic_s, stored[i - 1].rx_monotonic_s) << "at " << i;
    }
    ASSERT_EQ(by_counter.count(stored[i].cycle), 1u) << "cycle " << stored[i].cycle;
    ASSERT_EQ(stored[i].ranges, by_counter.at(stored[i].cycle)->ranges)
        << "cycle " << stored[i].cycle;
  }
  const std::int64_t missed = store.drive(1)->missed_cycles;
  // Between the first and the last stored cycle, every played one is stored
  // or counted as missed.
  const auto first = by_counter.find(stored.front().cycle);
  const auto last = by_counter.find(stored.back().cycle);
  const auto span = static_cast<std::int64_t>(std::distance(first, last)) + 1;
  EXPECT_EQ(static_cast<std::int64_t>(stored.size()) + missed,
            static_cast<std::int64_t>(stored.back().cycle - stored.front().cycle) + 1)
      << "the counter gaps are the missed cycles";
  EXPECT_LE(static_cast<std::int64_t>(stored.size()), span);
  if (expected_missed >= 0) {
    EXPECT_EQ(missed, expected_missed);
  }
}

class Faults : public harness::DaemonHarness {
 protected:
  std::vector<CycleRecord> played_cycles(const std::string& drive) {
    return cycles_from_drive(read_drive_csv(drive));
  }

  // Waits until the daemon has committed every cycle it received: lpr-unit
  // is done, and the drive holds what the bus delivered (a cycle the poll
  // did not see on a busy machine is counted as missed, not lost).
  void wait_for_all_committed(milliseconds timeout = seconds(60)) {
    nlohmann::json s;
    EXPECT_TRUE(testing::wait_until(
        [&] {
          if (!unit_done()) {
            return false;
          }
          s = status();
          const std::int64_t received = s["bus"].value("cycles", std::int64_t{0});
          return s["recording"].value("pending_cycles", 1) == 0 &&
                 s["recording"]["drive"].value("cycles", std::int64_t{-1}) == received &&
                 received + s["bus"].value("missed_cycles", std::int64_t{0}) >=
                     static_cast<std::int64_t>(unit_played());
        },
        timeout))
        << s.dump();
  }
};

// --- storage --------------------------------------------------------------

// Writes `path` until its file system is full, to the last byte.
void fill_to_the_last_byte(const std::string& path) {
  const int fd = open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
  ASSERT_GE(fd, 0);
  const std::string block(4096, 'x');
  while (write(fd, block.data(), block.size()) > 0) {
  }
  ASSERT_EQ(errno, ENOSPC);
  // Leave not even a partial block.
  while (write(fd, block.data(), 1) > 0) {
  }
  close(fd);
}

TEST_F(Faults, DiskFullDuringRecordingKeepsCyclesInMemoryAndCommitsThemWhenSpaceReturns) {
  const std::string store_dir = dir_.file("store");
  fs::create_directories(store_dir);
  const std::string reason = harness::mount_tmpfs(store_dir, "size=4m");
  if (!reason.empty()) {
    GTEST_SKIP() << "cannot mount a small tmpfs to fill (" << reason << ")";
  }
  database_ = store_dir + "/lprcal.db";
  write_config();
  testing::ChildProcess daemon = start_daemon();
  ASSERT_EQ(client({"record", "start", "--name", "full disk"}).exit_code, 0);
  testing::ChildProcess unit = start_unit({"--wait-for-client"}, 10);
  ASSERT_TRUE(testing::wait_until([&] { return recorded_cycles() >= 20; }, seconds(20)));

  // Fill the file system to the last byte.
  const std::string filler = store_dir + "/filler";
  ASSERT_NO_FATAL_FAILURE(fill_to_the_last_byte(filler));
  const std::int64_t committed_when_full = recorded_cycles();
  nlohmann::json s;
  ASSERT_TRUE(testing::wait_until(
      [&] {
        s = status();
        return !s["recording"].value("store_error", "").empty() &&
               s["recording"].value("pending_cycles", 0) >= 5;
      },
      seconds(10)))
      << s.dump();
  EXPECT_NE(s["recording"].value("store_error", "").find("(No space left on device)"),
            std::string::npos)
      << s.dump();
  EXPECT_EQ(s.value("state", ""), "recording");
  // The engineer sees it in `lprcal status`, and cannot stop the drive yet.
  const testing::CommandResult shown = client({"status"});
  EXPECT_EQ(shown.exit_code, 0) << shown.err;
  EXPECT_NE(shown.out.find("STORE:"), std::string::npos) << shown.out;
  EXPECT_NE(shown.out.find("held in memory"), std::string::npos) << shown.out;
  const testing::CommandResult stop_refused = client({"record", "stop"});
  EXPECT_EQ(stop_refused.exit_code, 1);
  EXPECT_NE(stop_refused.err.find("cycles are not yet committed"), std::string::npos)
      << stop_refused.err;
  // Still receiving: the pending count grows while nothing more is committed.
  const std::uint64_t pending_before = s["recording"].value("pending_cycles", 0ULL);
  ASSERT_TRUE(testing::wait_until(
      [&] { return status()["recording"].value("pending_cycles", 0ULL) > pending_before + 10; },
      seconds(10)));
  EXPECT_LE(recorded_cycles(), committed_when_full + 5);

  // Space returns: everything held is committed, nothing is lost.
  ASSERT_EQ(unlink(filler.c_str()), 0);
  ASSERT_TRUE(testing::wait_until(
      [&] {
        s = status();
        return s["recording"].value("store_error", "x").empty() &&
               s["recording"].value("pending_cycles", 1) == 0;
      },
      seconds(10)))
      << s.dump();
  ASSERT_TRUE(testing::wait_until([&] { return unit_done(); }, seconds(120))) << unit.log();
  wait_for_all_committed();
  const auto received = status()["bus"].value("cycles", std::int64_t{0});
  const testing::CommandResult stop = client({"record", "stop"});
  ASSERT_EQ(stop.exit_code, 0) << stop.err;
  EXPECT_EQ(daemon.stop(), 0) << daemon_log();
  EXPECT_NE(daemon_log().find("store accepts cycles again"), std::string::npos) << daemon_log();
  // Every cycle received is stored, the ones held in memory included.
  expect_stored_as_played(database_, played_cycles(dir_.file("sim/drive.csv")));
  Store store(database_);
  EXPECT_EQ(static_cast<std::int64_t>(store.load_cycles(1).size()), received);
}

TEST_F(Faults, ReadOnlyStorageAtStartIsOneClearLineAndExitOne) {
  const std::string store_dir = dir_.file("store");
  fs::create_directories(store_dir);
  const std::string reason = harness::mount_tmpfs(store_dir, "size=4m");
  if (!reason.empty()) {
    GTEST_SKIP() << "cannot mount a tmpfs to make read-only (" << reason
                 << "); chmod does not stop root";
  }
  database_ = store_dir + "/lprcal.db";
  write_config();
  {
    // A database with a recorded drive in it, then the file system goes read-only.
    testing::ChildProcess daemon = start_daemon();
    ASSERT_EQ(client({"import", dir_.file("sim/drive.csv")}).exit_code, 0);
    ASSERT_EQ(daemon.stop(), 0) << daemon_log();
  }
  ASSERT_EQ(harness::remount_tmpfs(store_dir, MS_RDONLY, "ro"), "");
  for (const std::string& db : {database_, store_dir + "/fresh.db"}) {
    SCOPED_TRACE(db);
    database_ = db;
    write_config();
    unlink(dir_.file("daemon.log").c_str());
    testing::ChildProcess daemon({kBin + "/lprcald", "--config", dir_.file("lprcald.toml")},
                                 dir_.file("daemon.log"));
    EXPECT_EQ(daemon.wait(seconds(20)), 1) << daemon_log();
    const std::string log = daemon_log();
    EXPECT_EQ(std::count(log.begin(), log.end(), '\n'), 1) << log;
    EXPECT_EQ(log.rfind("<3>lprcald: " + db + ": open: ", 0), 0u) << log;
    EXPECT_NE(log.find("(Read-only file system)"), std::string::npos) << log;
    EXPECT_FALSE(fs::exists(socket_)) << "no control socket for a daemon that cannot store";
  }
  // What was committed before is intact.
  ASSERT_EQ(harness::remount_tmpfs(store_dir, 0, "rw"), "");
  Store store(store_dir + "/lprcal.db");
  EXPECT_TRUE(store.integrity_ok());
  EXPECT_EQ(store.drive(1)->ranges,
            static_cast<std::int64_t>(read_drive_csv(dir_.file("sim/drive.csv")).ranges.size()));
}

// A disk that stays full: the cycles held in memory reach
// storage.max_held_cycles and the recording stops failed, by name, instead of
// eating the machine's memory. What was committed before stays; the daemon
// serves on, and records again once space returns.
TEST_F(Faults, DiskFullForTooLongStopsTheRecordingFailedKeepingWhatWasCommitted) {
  const std::string store_dir = dir_.file("store");
  fs::create_directories(store_dir);
  const std::string reason = harness::mount_tmpfs(store_dir, "size=4m");
  if (!reason.empty()) {
    GTEST_SKIP() << "cannot mount a small tmpfs to fill (" << reason << ")";
  }
  database_ = store_dir + "/lprcal.db";
  write_config({{"storage", "max_held_cycles = 100"}});
  testing::ChildProcess daemon = start_daemon();
  ASSERT_EQ(client({"record", "start", "--name", "full for good"}).exit_code, 0);
  testing::ChildProcess unit = start_unit({"--wait-for-client"}, 10);
  ASSERT_TRUE(testing::wait_until([&] { return recorded_cycles() >= 20; }, seconds(20)));
  // Fill the file system to the last byte.
  const std::string filler = store_dir + "/filler";
  ASSERT_NO_FATAL_FAILURE(fill_to_the_last_byte(filler));
  const std::int64_t committed_when_full = recorded_cycles();
  nlohmann::json s;
  ASSERT_TRUE(testing::wait_until(
      [&] {
        try {
          s = status();
        } catch (const std::exception&) {
          return !daemon.running();
        }
        return s.value("state", "") == "failed";
      },
      seconds(60)))
      << s.dump();
  ASSERT_TRUE(daemon.running()) << daemon_log();
  EXPECT_NE(s.value("detail", "").find("stopped: the store refused cycles for too long"),
            std::string::npos)
      << s.dump();
  EXPECT_NE(s.value("detail", "").find("No space left on device"), std::string::npos) << s.dump();
  EXPECT_NE(daemon_log().find("refused cycles for too long"), std::string::npos) << daemon_log();
  // The full disk cannot take the failed state either: said, not fatal.
  EXPECT_NE(s.value("state_save_error", "").find("No space left on device"), std::string::npos)
      << s.dump();
  // Served on; what was committed before the disk filled is still there.
  const testing::CommandResult drives = client({"drives"});
  EXPECT_EQ(drives.exit_code, 0) << drives.err;
  ASSERT_EQ(unlink(filler.c_str()), 0);
  {
    Store store(database_);
    EXPECT_GE(static_cast<std::int64_t>(store.load_cycles(1).size()), committed_when_full);
    EXPECT_TRUE(store.integrity_ok());
  }
  const testing::CommandResult again = client({"record", "start", "--name", "space again"});
  EXPECT_EQ(again.exit_code, 0) << again.err;
  s = status();
  EXPECT_EQ(s.value("state", ""), "recording");
  EXPECT_FALSE(s.contains("state_save_error")) << s.dump();
  EXPECT_EQ(daemon.stop(), 0) << daemon_log();
}

// Found by these tests: `record stop` while the live-coverage solve ran
// joined the worker twice and failed with "Invalid argument", leaving the
// drive recording and the daemon busy for good.
TEST_F(Faults, RecordStopWhileTheCoverageSolveRunsStopsTheDrive) {
  write_config();
  testing::ChildProcess daemon = start_daemon();
  ASSERT_EQ(client({"record", "start"}).exit_code, 0);
  testing::ChildProcess unit = start_unit({"--wait-for-client"}, 50);
  ASSERT_TRUE(testing::wait_until([&] { return recorded_cycles() >= 200; }, seconds(20)));
  bool caught_running = false;
  ASSERT_TRUE(testing::wait_until(
      [&] {
        const nlohmann::json s = status();
        caught_running = s.contains("job") && s["job"].value("kind", "") == "coverage" &&
                         s["job"].value("running", false);
        return caught_running;
      },
      seconds(20)));
  const testing::CommandResult stop = client({"record", "stop"});
  EXPECT_EQ(stop.exit_code, 0) << stop.err;
  EXPECT_EQ(status().value("state", ""), "idle");
  // Not busy: the next command is served.
  const testing::CommandResult drives = client({"drives"});
  EXPECT_EQ(drives.exit_code, 0) << drives.err;
  EXPECT_EQ(daemon.stop(), 0) << daemon_log();
}

// --- the bus ----------------------------------------------------------------

TEST_F(Faults, BusVanishingAndReturningIsReportedAndTheRecordingGoesOn) {
  // The unit is killed after the first half of the drive; while it is away
  // the site goes on measuring (20 cycles nobody receives), then a unit comes
  // back on the same address with the rest of the drive.
  const std::string text = testing::read_text(dir_.file("sim/drive.csv"));
  testing::write_text(dir_.file("first.csv"), drive_subset(text, [](long c) { return c <= 250; }));
  testing::write_text(dir_.file("second.csv"), drive_subset(text, [](long c) { return c > 270; }));
  write_config();
  testing::ChildProcess daemon = start_daemon();
  ASSERT_EQ(client({"record", "start"}).exit_code, 0);
  testing::ChildProcess unit = start_unit({"--wait-for-client"}, 25, dir_.file("first.csv"));
  wait_for_all_committed();
  const std::int64_t missed_before = status()["bus"].value("missed_cycles", std::int64_t{0});

  unit.signal(SIGKILL);
  ASSERT_EQ(unit.wait(seconds(5)), 128 + SIGKILL);
  nlohmann::json s;
  ASSERT_TRUE(testing::wait_until(
      [&] {
        s = status();
        return !s["bus"].value("link_up", true) && !s["bus"].value("last_error", "").empty();
      },
      seconds(10)))
      << s.dump();
  const testing::CommandResult shown = client({"status"});
  EXPECT_NE(shown.out.find("link DOWN"), std::string::npos) << shown.out;
  EXPECT_EQ(s.value("state", ""), "recording");
  std::this_thread::sleep_for(milliseconds(500));  // a few failed reconnects

  unit = start_unit({"--wait-for-client"}, 25, dir_.file("second.csv"));
  ASSERT_TRUE(testing::wait_until(
      [&] {
        s = status();
        return s["bus"].value("link_up", false) && s["bus"].value("reopens", 0) >= 1;
      },
      seconds(10)))
      << s.dump();
  wait_for_all_committed();
  // The cycles sent while nobody listened are counted as missed, not lost
  // silently (with any the poll did not see on a busy machine).
  EXPECT_GE(status()["bus"].value("missed_cycles", std::int64_t{0}), missed_before + 20);
  const testing::CommandResult stop = client({"record", "stop"});
  ASSERT_EQ(stop.exit_code, 0) << stop.err << stop.out;
  EXPECT_EQ(daemon.stop(), 0) << daemon_log();
  std::vector<CycleRecord> played = played_cycles(dir_.file("first.csv"));
  const std::vector<CycleRecord> second = played_cycles(dir_.file("second.csv"));
  played.insert(played.end(), second.begin(), second.end());
  expect_stored_as_played(database_, played);
}

TEST_F(Faults, ModbusPeerAnsweringGarbageOrNothingIsCountedAndSurvived) {
  write_config();
  testing::ChildProcess daemon = start_daemon();
  ASSERT_EQ(client({"record", "start"}).exit_code, 0);
  testing::ChildProcess unit = start_unit({"--wait-for-client"}, 20);
  ASSERT_TRUE(testing::wait_until([&] { return recorded_cycles() >= 20; }, seconds(20)));

  // Garbage: malformed replies, counted; three in a row reconnect.
  ASSERT_EQ(harness::unit_request(dir_.file("unit.sock"), "fault garbage=12"), "ok");
  nlohmann::json s;
  ASSERT_TRUE(testing::wait_until(
      [&] {
        s = status();
        // Random bytes break the framing (malformed) or promise more than
        // comes (a timeout, a bus error).
        return s["bus"].value("malformed", 0) + s["bus"].value("bus_errors", 0) >= 3 &&
               s["bus"].value("reopens", 0) >= 1 && s["bus"].value("link_up", false);
      },
      seconds(20)))
      << s.dump();
  EXPECT_GE(s["bus"].value("malformed", 0), 1) << s.dump();
  const std::int64_t after_garbage = recorded_cycles();
  const std::uint64_t errors_before = s["bus"].value("bus_errors", 0ULL);
  const std::uint64_t reopens_before = s["bus"].value("reopens", 0ULL);
  // Silence: timeouts, counted as bus errors; the link is reopened.
  ASSERT_EQ(harness::unit_request(dir_.file("unit.sock"), "fault no-reply=6"), "ok");
  ASSERT_TRUE(testing::wait_until(
      [&] {
        s = status();
        return s["bus"].value("bus_errors", 0ULL) >= errors_before + 3 &&
               s["bus"].value("reopens", 0ULL) >= reopens_before + 1 &&
               s["bus"].value("link_up", false);
      },
      seconds(20)))
      << s.dump();
  EXPECT_NE(s["bus"].value("last_error", "").find("no reply within 100 ms"), std::string::npos)
      << s.dump();
  // The recording went on through both.
  ASSERT_TRUE(
      testing::wait_until([&] { return recorded_cycles() > after_garbage + 20; }, seconds(20)));
  wait_for_all_committed(seconds(120));
  const nlohmann::json bus = status()["bus"];
  const testing::CommandResult stop = client({"record", "stop"});
  ASSERT_EQ(stop.exit_code, 0) << stop.err << stop.out;
  EXPECT_EQ(daemon.stop(), 0) << daemon_log();
  EXPECT_GE(unit_status().value("faults_fired", 0), 18);
  // Not one cycle missed: what the failed polls did not see was read from
  // the unit's cycle history once the link answered again.
  EXPECT_GT(bus.value("late_cycles", 0), 0) << bus.dump();
  EXPECT_EQ(bus.value("missed_cycles", -1), 0) << bus.dump();
  expect_stored_as_played(database_, played_cycles(dir_.file("sim/drive.csv")), 0);
}

// --- the clocks ---------------------------------------------------------------

// The daemon times everything (commits, polls, idle clients, the watchdog)
// on CLOCK_MONOTONIC; CLOCK_REALTIME only stamps records. This runs lprcald
// under a small LD_PRELOAD shim (tests/support/clock_shift.c) that moves
// CLOCK_REALTIME by an offset the test changes at run time, as an NTP step
// or an operator's `date -s` would, without touching the machine's clock.
TEST_F(Faults, WallClockJumpsChangeNothingButTheStampedTimes) {
  const std::string shim = std::string(LPRCAL_CLOCK_SHIFT_LIBRARY);
  if (!fs::exists(shim)) {
    GTEST_SKIP() << "the clock shift shim was not built (" << shim << ")";
  }
  // The offset lives in a file the shim maps shared: a store here is seen
  // by the daemon's next clock_gettime.
  const std::string offset_file = dir_.file("clock-offset");
  const int fd = open(offset_file.c_str(), O_RDWR | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
  ASSERT_GE(fd, 0);
  ASSERT_EQ(ftruncate(fd, sizeof(double)), 0);
  auto* offset = static_cast<volatile double*>(
      mmap(nullptr, sizeof(double), PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0));
  close(fd);
  ASSERT_NE(offset, MAP_FAILED);
  *offset = 0.0;

  write_config();
  setenv("LPRCAL_CLOCK_SHIFT_FILE", offset_file.c_str(), 1);
  setenv("LD_PRELOAD", shim.c_str(), 1);
  // ASan wants to come first among the preloads; the shim needs none of it.
  const char* asan = getenv("ASAN_OPTIONS");
  const std::string asan_before = asan != nullptr ? asan : "";
  setenv("ASAN_OPTIONS",
         (asan_before + (asan_before.empty() ? "" : ":") + "verify_asan_link_order=0").c_str(), 1);
  testing::ChildProcess daemon = start_daemon();
  unsetenv("LD_PRELOAD");
  unsetenv("LPRCAL_CLOCK_SHIFT_FILE");
  setenv("ASAN_OPTIONS", asan_before.c_str(), 1);

  ASSERT_EQ(client({"record", "start"}).exit_code, 0);
  testing::ChildProcess unit = start_unit({"--wait-for-client"}, 10);
  ASSERT_TRUE(testing::wait_until([&] { return recorded_cycles() >= 20; }, seconds(20)));
  // Back one hour, then forward one day, a second apart.
  *offset = -3600.0;
  std::this_thread::sleep_for(seconds(1));
  const std::int64_t after_back = recorded_cycles();
  *offset = 86400.0;
  // Commits keep their 200 ms pace across both jumps.
  ASSERT_TRUE(testing::wait_until([&] { return recorded_cycles() > after_back + 10; }, seconds(3)))
      << "commits stalled after the wall clock jumped";
  std::this_thread::sleep_for(seconds(1));
  *offset = 0.0;
  wait_for_all_committed(seconds(120));
  const testing::CommandResult stop = client({"record", "stop"});
  ASSERT_EQ(stop.exit_code, 0) << stop.err << stop.out;
  EXPECT_EQ(daemon.stop(), 0) << daemon_log();
  munmap(const_cast<double*>(offset), sizeof(double));

  expect_stored_as_played(database_, played_cycles(dir_.file("sim/drive.csv")));
  // The shim did move the wall clock: the stamps jump back and forward,
  // while the monotonic stamps run on (checked above) at the unit's pace.
  Store store(database_);
  const std::vector<CycleRecord> stored = store.load_cycles(1);
  double biggest_back = 0.0;
  double biggest_forward = 0.0;
  double longest_monotonic_step = 0.0;
  for (std::size_t i = 1; i < stored.size(); ++i) {
    const double step = stored[i].rx_realtime_s - stored[i - 1].rx_realtime_s;
    biggest_back = std::min(biggest_back, step);
    biggest_forward = std::max(biggest_forward, step);
    longest_monotonic_step =
        std::max(longest_monotonic_step, stored[i].rx_monotonic_s - stored[i - 1].rx_monotonic_s);
  }
  EXPECT_LT(biggest_back, -3000.0) << "the shim did not move CLOCK_REALTIME";
  EXPECT_GT(biggest_forward, 80000.0);
  EXPECT_LT(longest_monotonic_step, 1.0) << "a cycle period is 50 ms at this speed";
}

// --- the solver ---------------------------------------------------------------

// A drive with one range replaced by `value` on the row of the 10th line.
std::string with_range(const std::string& drive, int line_number, const std::string& value) {
  std::istringstream in(drive);
  std::string out;
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    if (n == line_number) {
      // cycle,transponder,range_m,...
      const std::size_t a = line.find(',', line.find(',') + 1);
      const std::size_t b = line.find(',', a + 1);
      line = line.substr(0, a + 1) + value + line.substr(b);
    }
    out += line + "\n";
  }
  return out;
}

// Every range multiplied by `factor`.
std::string scaled(const std::string& drive, double factor) {
  std::istringstream in(drive);
  std::string out;
  std::string line;
  std::getline(in, line);
  out = line + "\n";
  while (std::getline(in, line)) {
    const std::size_t a = line.find(',', line.find(',') + 1);
    const std::size_t b = line.find(',', a + 1);
    char value[64];
    std::snprintf(value, sizeof value, "%.17g", std::stod(line.substr(a + 1, b - a - 1)) * factor);
    out += line.substr(0, a + 1) + value + line.substr(b) + "\n";
  }
  return out;
}

TEST_F(Faults, NanAndInfiniteRangesAreRefusedWithTheirLine) {
  write_config();
  testing::ChildProcess daemon = start_daemon();
  ASSERT_EQ(client({"import", dir_.file("sim/drive.csv"), "--name", "good"}).exit_code, 0);
  const std::string drive = testing::read_text(dir_.file("sim/drive.csv"));
  const std::map<std::string, std::string> refusals = {
      {"nan", "field 'range_m': expected a finite number, got 'nan'"},
      {"-nan", "field 'range_m': expected a finite number, got '-nan'"},
      {"inf", "field 'range_m': expected a finite number, got 'inf'"},
      {"infinity", "field 'range_m': expected a finite number, got 'infinity'"},
      {"1e999", "field 'range_m': number out of range, got '1e999'"},
  };
  for (const auto& [value, message] : refusals) {
    SCOPED_TRACE(value);
    const std::string path = dir_.file("bad-" + value + ".csv");
    testing::write_text(path, with_range(drive, 10, value));
    const testing::CommandResult imported = client({"import", path});
    EXPECT_EQ(imported.exit_code, 1);
    EXPECT_EQ(imported.err, "lprcal: " + path + ":10: " + message + "\n");
    const testing::CommandResult solved = testing::run_command(
        {kBin + "/lprcal", "solve", "--drive", path, "--site", dir_.file("sim/site.toml"), "--out",
         dir_.file("table.csv"), "--quiet"});
    EXPECT_EQ(solved.exit_code, 2);
    EXPECT_EQ(solved.err, "lprcal: " + path + ":10: " + message + "\n");
  }
  // Nothing of that reached the store; the good drive is there as it was.
  const nlohmann::json drives = control_request(socket_, {{"cmd", "drives"}});
  ASSERT_EQ(drives["drives"].size(), 1u) << drives.dump();
  EXPECT_EQ(drives["drives"][0].value("ranges", 0),
            static_cast<int>(read_drive_csv(dir_.file("sim/drive.csv")).ranges.size()));
  EXPECT_EQ(daemon.stop(), 0) << daemon_log();
}

TEST_F(Faults, HugeFiniteRangesGiveACleanRefusalOrResult) {
  write_config();
  testing::ChildProcess daemon = start_daemon();
  ASSERT_EQ(client({"import", dir_.file("sim/drive.csv"), "--name", "good"}).exit_code, 0);
  const std::string drive = testing::read_text(dir_.file("sim/drive.csv"));
  const std::map<std::string, std::string> variants = {
      {"one-outlier-1e300", with_range(drive, 10, "1e300")},
      {"one-outlier-1e15", with_range(drive, 10, "1e15")},
      {"tiny-1e-300", with_range(drive, 10, "1e-300")},
      {"all-times-1e9", scaled(drive, 1e9)},
      {"all-times-1e300", scaled(drive, 1e300)},
  };
  int drive_id = 1;
  for (const auto& [name, text] : variants) {
    SCOPED_TRACE(name);
    const std::string path = dir_.file(name + ".csv");
    testing::write_text(path, text);
    // Offline: a table, or a one-line reason (exit 1); never a crash or a hang.
    const testing::CommandResult solved = testing::run_command(
        {kBin + "/lprcal", "solve", "--drive", path, "--site", dir_.file("sim/site.toml"), "--out",
         dir_.file(name + "-table.csv"), "--quiet"},
        seconds(240));
    EXPECT_TRUE(solved.exit_code == 0 || solved.exit_code == 1)
        << "exit " << solved.exit_code << ": " << solved.err;
    EXPECT_LE(std::count(solved.err.begin(), solved.err.end(), '\n'), 1) << solved.err;
    // Through the daemon: imported, calibrated to done or failed, daemon alive.
    const testing::CommandResult imported = client({"import", path, "--name", name});
    ASSERT_EQ(imported.exit_code, 0) << imported.err;
    ++drive_id;
    const testing::CommandResult calibrated =
        client({"calibrate", "--drive", std::to_string(drive_id)}, seconds(240));
    EXPECT_TRUE(calibrated.exit_code == 0 || calibrated.exit_code == 1)
        << "exit " << calibrated.exit_code << ": " << calibrated.out << calibrated.err;
    const nlohmann::json s = status();
    EXPECT_TRUE(s.value("state", "") == "calibrated" || s.value("state", "") == "failed")
        << s.dump();
    EXPECT_EQ(s.value("detail", "").find('\n'), std::string::npos);
  }
  // The daemon survived them all, and the good drive still calibrates.
  const testing::CommandResult good = client({"calibrate", "--drive", "1"}, seconds(240));
  EXPECT_EQ(good.exit_code, 0) << good.out << good.err;
  EXPECT_NE(good.out.find("converged"), std::string::npos) << good.out;
  EXPECT_EQ(daemon.stop(), 0) << daemon_log();
}

}  // namespace
}  // namespace lprcal

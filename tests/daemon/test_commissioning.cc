// The commissioning flow as the site engineer runs it, with the real
// programs: lpr-unit plays a simulated drive over Modbus TCP on loopback,
// lprcald records it, `lprcal calibrate` solves it, `lprcal write` puts the
// table into lpr-unit. Then the failures: refusals, kill -9 while recording,
// power loss during a write, rollback.

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "control_server.h"
#include "daemon_harness.h"
#include "lprcal/drive_cycles.h"
#include "lprcal/io.h"
#include "store.h"
#include "support/process.h"

namespace lprcal {
namespace {

using std::chrono::milliseconds;
using std::chrono::seconds;

using harness::kBin;

// lpr-unit's table store: header, then transponder,x_mm,y_mm,height_mm rows.
TransponderTable parse_table_store(const std::string& text, const std::string&) {
  TransponderTable table;
  std::istringstream in(text);
  std::string line;
  std::getline(in, line);
  while (std::getline(in, line)) {
    if (line.empty()) {
      continue;
    }
    TableEntry e;
    unsigned id = 0;
    if (std::sscanf(line.c_str(), "%u,%d,%d,%d", &id, &e.x_mm, &e.y_mm, &e.height_mm) == 4) {
      e.transponder = static_cast<std::uint16_t>(id);
      table.push_back(e);
    }
  }
  return table;
}

std::map<int, std::pair<double, double>> read_truth(const std::string& path) {
  std::map<int, std::pair<double, double>> truth;
  for (const TruePosition& p : read_truth_csv(path)) {
    truth[static_cast<int>(p.key)] = {p.x_m, p.y_m};
  }
  return truth;
}

class Commissioning : public harness::DaemonHarness {
 protected:
  void SetUp() override {
    DaemonHarness::SetUp();
    if (HasFatalFailure()) {
      return;
    }
    // The commissioning flow runs with the bus's default response timeout.
    response_timeout_ms_ = 500;
    write_config();
  }

  void use_site(const std::string& site) {
    site_file_ = site;
    write_config();
  }

  // A daemon on a simulated site of `kind` with its drive imported.
  testing::ChildProcess start_with_simulated_drive(const std::string& kind) {
    const std::string out = dir_.file(kind);
    EXPECT_EQ(testing::run_command({kBin + "/lprcal", "simulate", "--kind", kind, "--out", out})
                  .exit_code,
              0);
    use_site(out + "/site.toml");
    testing::ChildProcess daemon = start_daemon();
    EXPECT_EQ(client({"import", out + "/drive.csv"}).exit_code, 0);
    return daemon;
  }

  // Records the whole drive: start, play, wait until lpr-unit is done and the
  // daemon has seen as many cycles as were played, stop.
  void record_whole_drive(testing::ChildProcess& unit) {
    ASSERT_TRUE(testing::wait_until([&] { return unit_done(); }, seconds(60))) << unit.log();
    const std::uint64_t played = unit_status().value("cycles_played", 0ULL);
    // Every played cycle either arrived or was counted missed.
    ASSERT_TRUE(testing::wait_until(
        [&] {
          const nlohmann::json bus = status()["bus"];
          return bus.value("cycles", 0ULL) + bus.value("missed_cycles", 0ULL) >= played;
        },
        seconds(10)))
        << status().dump();
    const testing::CommandResult stop = client({"record", "stop"});
    ASSERT_EQ(stop.exit_code, 0) << stop.err;
  }
};

TEST_F(Commissioning, RecordCalibrateWriteOverModbusTcp) {
  testing::ChildProcess daemon = start_daemon();
  const testing::CommandResult start = client({"record", "start", "--name", "e2e"});
  ASSERT_EQ(start.exit_code, 0) << start.err;
  testing::ChildProcess unit = start_unit({"--wait-for-client"}, 20);
  // Live coverage while the drive goes on: transponders determined so far,
  // with their range counts, before the recording ends.
  ASSERT_TRUE(testing::wait_until(
      [&] {
        const nlohmann::json s = status();
        if (!s.contains("coverage") || !s["coverage"].contains("transponders")) {
          return false;
        }
        for (const auto& [id, t] : s["coverage"]["transponders"].items()) {
          if (t.value("status", "") == "ok" && t.value("ranges", 0) > 0) {
            return true;
          }
        }
        return false;
      },
      seconds(30)))
      << status().dump();
  EXPECT_FALSE(unit_done()) << "coverage came only after the drive";
  record_whole_drive(unit);

  // Every cycle stored is bit-identical to what the unit derived from the
  // drive, and every cycle played is either stored or counted as missed (a
  // poll that a loaded machine delays by more than a cycle misses one; the
  // drivers' own tests show none are missed at 10x on their own).
  {
    Store store(dir_.file("lprcal.db"));
    const std::vector<CycleRecord> stored = store.load_cycles(1);
    const std::vector<CycleRecord> played =
        cycles_from_drive(read_drive_csv(dir_.file("sim/drive.csv")));
    std::map<std::uint32_t, const CycleRecord*> by_counter;
    for (const CycleRecord& c : played) {
      by_counter[c.cycle] = &c;
    }
    for (std::size_t i = 0; i < stored.size(); ++i) {
      ASSERT_EQ(by_counter.count(stored[i].cycle), 1u) << "cycle " << stored[i].cycle;
      ASSERT_EQ(stored[i].ranges, by_counter[stored[i].cycle]->ranges)
          << "cycle " << stored[i].cycle;
    }
    ASSERT_FALSE(stored.empty());
    EXPECT_EQ(stored.front().cycle, played.front().cycle);
    EXPECT_EQ(stored.back().cycle, played.back().cycle);
    EXPECT_EQ(stored.size() + static_cast<std::size_t>(store.drive(1)->missed_cycles),
              played.size());
    EXPECT_GT(stored.size(), played.size() * 9 / 10);
  }

  const testing::CommandResult calibrate = client({"calibrate"});
  ASSERT_EQ(calibrate.exit_code, 0) << calibrate.out << calibrate.err;
  EXPECT_NE(calibrate.out.find("converged"), std::string::npos) << calibrate.out;
  const testing::CommandResult write = client({"write"});
  ASSERT_EQ(write.exit_code, 0) << write.out << write.err;
  EXPECT_NE(write.out.find("written and verified"), std::string::npos) << write.out;

  // What the unit holds now: every transponder within the site tolerance of the truth.
  const testing::CommandResult shown = testing::run_command(
      {kBin + "/lpr-unit", "show-table", "--table-store", dir_.file("unit-table.csv")});
  ASSERT_EQ(shown.exit_code, 0) << shown.err;
  const std::map<int, std::pair<double, double>> truth = read_truth(dir_.file("sim/truth.csv"));
  const Site site = read_site_toml(dir_.file("sim/site.toml"));
  std::size_t checked = 0;
  for (const TableEntry& e :
       parse_table_store(testing::read_text(dir_.file("unit-table.csv")), "unit-table.csv")) {
    const auto& [x, y] = truth.at(e.transponder);
    EXPECT_LT(std::hypot(e.x_mm / 1000.0 - x, e.y_mm / 1000.0 - y), site.tolerance_m)
        << "transponder " << e.transponder;
    ++checked;
  }
  EXPECT_EQ(checked, truth.size());

  // The exported drive solves offline to the same table.
  ASSERT_EQ(client({"export", "--drive", "1", "--out", dir_.file("export.csv")}).exit_code, 0);
  const testing::CommandResult offline = testing::run_command(
      {kBin + "/lprcal", "solve", "--drive", dir_.file("export.csv"), "--site",
       dir_.file("sim/site.toml"), "--out", dir_.file("offline.csv"), "--quiet"});
  ASSERT_EQ(offline.exit_code, 0) << offline.err;
  const testing::CommandResult table = client({"table"});
  EXPECT_EQ(table.out, testing::read_text(dir_.file("offline.csv")));

  // The other forms of the table.
  const testing::CommandResult json = client({"table", "--format", "json"});
  ASSERT_EQ(json.exit_code, 0) << json.err;
  EXPECT_EQ(nlohmann::json::parse(json.out)["transponders"].size(), truth.size());
  const testing::CommandResult lpr2db = client({"table", "--format", "lpr2db", "--cell", "12"});
  ASSERT_EQ(lpr2db.exit_code, 0) << lpr2db.err;
  std::istringstream lines(lpr2db.out);
  std::string line;
  std::size_t entries = 0;
  while (std::getline(lines, line)) {
    if (line.empty() || line[0] == ';' || line[0] == '[') {
      continue;
    }
    int cell = 0;
    unsigned id = 0;
    unsigned tid = 0;
    int x = 0;
    int y = 0;
    int h = 0;
    ASSERT_EQ(
        std::sscanf(line.c_str(), "%d %u T%u=(%d, %d, %d, , , )", &cell, &id, &tid, &x, &y, &h), 6)
        << line;
    EXPECT_EQ(cell, 12);
    EXPECT_EQ(id, tid);
    ++entries;
  }
  EXPECT_EQ(entries, truth.size());
  EXPECT_EQ(daemon.stop(), 0) << daemon.log();
}

TEST_F(Commissioning, RefusalsAreClear) {
  testing::ChildProcess daemon = start_daemon();
  const testing::CommandResult no_calibration = client({"write"});
  EXPECT_EQ(no_calibration.exit_code, 1);
  EXPECT_EQ(no_calibration.err, "lprcal: no calibration to write: run lprcal calibrate first\n");
  const testing::CommandResult no_drive = client({"calibrate"});
  EXPECT_EQ(no_drive.exit_code, 1);
  EXPECT_EQ(no_drive.err, "lprcal: no drive recorded yet\n");
  EXPECT_EQ(client({"record", "stop"}).err, "lprcal: not recording (state idle)\n");

  ASSERT_EQ(client({"record", "start"}).exit_code, 0);
  const testing::CommandResult again = client({"record", "start"});
  EXPECT_EQ(again.exit_code, 1);
  EXPECT_EQ(again.err, "lprcal: already recording drive 1 (lprcal record stop ends it)\n");
  const testing::CommandResult while_recording = client({"calibrate"});
  EXPECT_EQ(while_recording.exit_code, 1);
  EXPECT_EQ(while_recording.err,
            "lprcal: cannot calibrate while recording drive 1: stop the recording first (lprcal "
            "record stop)\n");
  ASSERT_EQ(client({"record", "stop"}).exit_code, 0);

  // A drive whose survey is refused cannot be written, forced or not.
  ASSERT_EQ(testing::run_command({kBin + "/lprcal", "simulate", "--kind", "straight", "--out",
                                  dir_.file("straight")})
                .exit_code,
            0);
  ASSERT_EQ(client({"import", dir_.file("straight/drive.csv")}).exit_code, 0);
  const testing::CommandResult bad_import = client({"import", dir_.file("sim/site.toml")});
  EXPECT_EQ(bad_import.exit_code, 1);
  EXPECT_NE(bad_import.err.find("site.toml:1"), std::string::npos) << bad_import.err;
  EXPECT_EQ(client({"import", dir_.file("nothing.csv")}).exit_code, 2);

  const testing::CommandResult unknown =
      testing::run_command({kBin + "/lprcal", "status", "--socket", dir_.file("nobody.sock")});
  EXPECT_EQ(unknown.exit_code, 4);
  EXPECT_NE(unknown.err.find("nobody.sock: cannot reach lprcald"), std::string::npos);

  const nlohmann::json reply = control_request(socket_, {{"cmd", "fly"}});
  EXPECT_FALSE(reply.value("ok", true));
  EXPECT_EQ(reply.value("error", "").rfind("unknown command 'fly'", 0), 0u);
  EXPECT_EQ(daemon.stop(), 0) << daemon.log();
}

TEST_F(Commissioning, WriteNeedsForceWhenTranspondersArePoor) {
  // A tolerance no survey meets: every located transponder is poor.
  std::string site = testing::read_text(dir_.file("sim/site.toml"));
  const std::size_t at = site.find("tolerance_m");
  ASSERT_NE(at, std::string::npos);
  site.replace(at, site.find('\n', at) - at, "tolerance_m = 0.001");
  testing::write_text(dir_.file("strict-site.toml"), site);
  use_site(dir_.file("strict-site.toml"));
  testing::ChildProcess unit = start_unit({}, 0);
  testing::ChildProcess daemon = start_daemon();
  ASSERT_EQ(client({"import", dir_.file("sim/drive.csv")}).exit_code, 0);
  ASSERT_EQ(client({"calibrate"}).exit_code, 0);
  const testing::CommandResult refused = client({"write"});
  EXPECT_EQ(refused.exit_code, 1);
  EXPECT_NE(refused.err.find("has transponders that are not ok or known"), std::string::npos)
      << refused.err;
  const testing::CommandResult forced = client({"write", "--force"});
  EXPECT_EQ(forced.exit_code, 0) << forced.out << forced.err;
  EXPECT_EQ(unit_status().value("table_count", 0), 20);
}

TEST_F(Commissioning, KillNineWhileRecordingLosesNothingCommitted) {
  testing::ChildProcess unit = start_unit({"--wait-for-client"}, 25);
  testing::ChildProcess daemon = start_daemon();
  ASSERT_EQ(client({"record", "start"}).exit_code, 0);
  std::mt19937 random(42);
  std::uniform_int_distribution<int> pause_ms(100, 450);
  for (int kill = 0; kill < 20; ++kill) {
    std::this_thread::sleep_for(milliseconds(pause_ms(random)));
    std::int64_t committed = 0;
    {
      Store store(dir_.file("lprcal.db"));
      committed = store.drive(1)->ranges;
    }
    daemon.signal(SIGKILL);
    ASSERT_EQ(daemon.wait(seconds(5)), 128 + SIGKILL);
    daemon = start_daemon();
    Store store(dir_.file("lprcal.db"));
    ASSERT_GE(store.drive(1)->ranges, committed) << "kill " << kill;
    ASSERT_EQ(status().value("state", ""), "recording") << "kill " << kill;
  }
  ASSERT_TRUE(testing::wait_until([&] { return unit_done(); }, seconds(60)));
  std::this_thread::sleep_for(milliseconds(500));
  const testing::CommandResult stop = client({"record", "stop"});
  ASSERT_EQ(stop.exit_code, 0) << stop.err;
  EXPECT_EQ(daemon.stop(), 0);

  Store store(dir_.file("lprcal.db"));
  EXPECT_TRUE(store.integrity_ok());
  const std::vector<CycleRecord> stored = store.load_cycles(1);
  std::map<std::uint32_t, const CycleRecord*> played;
  const std::vector<CycleRecord> drive =
      cycles_from_drive(read_drive_csv(dir_.file("sim/drive.csv")));
  for (const CycleRecord& c : drive) {
    played[c.cycle] = &c;
  }
  // Nothing duplicated, nothing altered: strictly increasing counters, each
  // cycle exactly as played. (Cycles played while the daemon was down are
  // missing, and counted as missed.)
  for (std::size_t i = 0; i < stored.size(); ++i) {
    if (i > 0) {
      ASSERT_GT(stored[i].cycle, stored[i - 1].cycle) << "duplicate or reordered at " << i;
    }
    ASSERT_EQ(stored[i].ranges, played.at(stored[i].cycle)->ranges);
  }
  // Most of the drive was recorded between the kills. A sanitized daemon
  // (scripts/sanitizer-tests.sh) takes several times longer to restart, so
  // more of the drive passes while it is down.
#ifdef __SANITIZE_ADDRESS__
  EXPECT_GT(stored.size(), drive.size() / 4);
#else
  EXPECT_GT(stored.size(), drive.size() / 2);
#endif
  EXPECT_EQ(stored.size() + static_cast<std::size_t>(store.drive(1)->missed_cycles) +
                (stored.front().cycle - drive.front().cycle),
            drive.size() - (drive.back().cycle - stored.back().cycle));
}

TEST_F(Commissioning, UnitDyingMidWriteKeepsItsOldTable) {
  const std::string old_table =
      "transponder,x_mm,y_mm,height_mm\n1,1000,2000,4000\n2,3000,4000,4000\n";
  testing::write_text(dir_.file("unit-table.csv"), old_table);
  testing::ChildProcess unit = start_unit({"--fault", "die-after-table-frames=2"}, 0);
  testing::ChildProcess daemon = start_daemon();
  ASSERT_EQ(client({"import", dir_.file("sim/drive.csv")}).exit_code, 0);
  ASSERT_EQ(client({"calibrate"}).exit_code, 0);
  const testing::CommandResult write = client({"write"});
  EXPECT_EQ(write.exit_code, 1) << write.out;
  EXPECT_EQ(unit.wait(seconds(10)), 3) << unit.log();
  EXPECT_EQ(testing::read_text(dir_.file("unit-table.csv")), old_table);
  EXPECT_EQ(status().value("state", ""), "failed");

  // The unit comes back: the write goes through, and rollback puts the old table back.
  unit = start_unit({}, 0);
  const testing::CommandResult retry = client({"write"});
  ASSERT_EQ(retry.exit_code, 0) << retry.out << retry.err;
  EXPECT_EQ(unit_status().value("table_count", 0), 20);
  EXPECT_NE(retry.out.find("moved against the unit's old table"), std::string::npos) << retry.out;
  const testing::CommandResult rollback = client({"rollback"});
  ASSERT_EQ(rollback.exit_code, 0) << rollback.out << rollback.err;
  EXPECT_EQ(parse_table_store(testing::read_text(dir_.file("unit-table.csv")), "t"),
            parse_table_store(old_table, "old"));
}

TEST_F(Commissioning, DaemonKilledMidWriteLeavesOneWholeTable) {
  const std::string old_table = "transponder,x_mm,y_mm,height_mm\n1,1000,2000,4000\n";
  testing::write_text(dir_.file("unit-table.csv"), old_table);
  // Slow replies stretch the transfer so the kill lands inside it.
  testing::ChildProcess unit = start_unit({"--fault", "delay=40"}, 0);
  testing::ChildProcess daemon = start_daemon();
  ASSERT_EQ(client({"import", dir_.file("sim/drive.csv")}).exit_code, 0);
  ASSERT_EQ(client({"calibrate"}).exit_code, 0);
  ASSERT_EQ(client({"write", "--no-wait"}).exit_code, 0);
  // The transfer itself, past reading the unit's old table.
  ASSERT_TRUE(testing::wait_until(
      [&] {
        const nlohmann::json s = status();
        return s.value("state", "") == "writing" && s["job"].value("stage", "") == "writing";
      },
      seconds(10)));
  std::this_thread::sleep_for(milliseconds(100));
  daemon.signal(SIGKILL);
  ASSERT_EQ(daemon.wait(seconds(5)), 128 + SIGKILL);
  const std::string held = testing::read_text(dir_.file("unit-table.csv"));
  const TransponderTable table = parse_table_store(held, "unit");
  EXPECT_TRUE(table.size() == 1 || table.size() == 20) << held;

  // After the restart the daemon learns from the unit which table it holds.
  daemon = start_daemon();
  ASSERT_TRUE(testing::wait_until(
      [&] {
        const std::string state = status().value("state", "");
        return state == "written" || state == "failed";
      },
      seconds(20)));
  const nlohmann::json s = status();
  EXPECT_NE(s.value("detail", "").find("was interrupted"), std::string::npos) << s.dump();
}

TEST_F(Commissioning, CalibrationCanBeCancelled) {
  // The loop site takes about a second to solve: time to say cancel.
  testing::ChildProcess daemon = start_with_simulated_drive("loop");
  ASSERT_FALSE(HasFailure());
  const nlohmann::json started = control_request(socket_, {{"cmd", "calibrate"}});
  ASSERT_TRUE(started.value("ok", false)) << started.dump();
  const nlohmann::json cancelled = control_request(socket_, {{"cmd", "cancel"}});
  ASSERT_TRUE(cancelled.value("ok", false)) << cancelled.dump();
  ASSERT_TRUE(
      testing::wait_until([&] { return !status()["job"].value("running", true); }, seconds(30)));
  const nlohmann::json s = status();
  EXPECT_EQ(s["job"].value("message", ""), "cancelled") << s.dump();
  EXPECT_EQ(s.value("state", ""), "idle") << s.dump();
  const nlohmann::json list = control_request(socket_, {{"cmd", "calibrations"}});
  EXPECT_EQ(list["calibrations"][0].value("state", ""), "cancelled") << list.dump();
  const nlohmann::json none = control_request(socket_, {{"cmd", "cancel"}});
  EXPECT_EQ(none.value("error", ""), "no calibration is running");
  // A cancelled calibration leaves nothing to write.
  EXPECT_EQ(client({"write"}).err,
            "lprcal: no finished calibration yet (lprcal calibrate makes one)\n");
}

// A cancel that is acknowledged must cancel. The solve's last progress
// callback comes before the outcome is stored, so a cancel between the two
// used to be answered ok while the calibration still ended done. The cancels
// here are placed by bisection on the moment a calibration stops being
// cancellable, so most of them land close to that moment, where the window was.
TEST_F(Commissioning, CancelIsAcknowledgedOnlyWhenItTakesEffect) {
  testing::ChildProcess daemon = start_with_simulated_drive("seed");
  ASSERT_FALSE(HasFailure());
  const auto finished = [&] {
    return testing::wait_until([&] { return !status()["job"].value("running", true); },
                               seconds(60));
  };
  // One whole calibration first, for the span to search.
  const auto begun = std::chrono::steady_clock::now();
  ASSERT_TRUE(control_request(socket_, {{"cmd", "calibrate"}}).value("ok", false));
  ASSERT_TRUE(finished());
  const double whole_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - begun).count();
  ASSERT_EQ(status()["job"].value("message", "").rfind("cancelled", 0), std::string::npos);

  double early_s = 0.0;
  double late_s = 1.5 * whole_s;
  int acknowledged = 0;
  int refused = 0;
  for (int probe = 0; probe < 14; ++probe) {
    // The first probe cancels at once and the second well after the end:
    // both outcomes are seen before the bisection narrows in.
    const double delay_s = probe == 0 ? 0.0 : probe == 1 ? late_s : 0.5 * (early_s + late_s);
    const nlohmann::json started = control_request(socket_, {{"cmd", "calibrate"}});
    ASSERT_TRUE(started.value("ok", false)) << started.dump();
    const std::int64_t id = started.value("calibration", 0LL);
    std::this_thread::sleep_for(std::chrono::duration<double>(delay_s));
    const nlohmann::json reply = control_request(socket_, {{"cmd", "cancel"}});
    ASSERT_TRUE(finished());
    const nlohmann::json job = status()["job"];
    const nlohmann::json list = control_request(socket_, {{"cmd", "calibrations"}});
    std::string stored;
    for (const nlohmann::json& c : list["calibrations"]) {
      if (c.value("id", 0LL) == id) {
        stored = c.value("state", "");
      }
    }
    const std::string context = "probe " + std::to_string(probe) + " at " +
                                std::to_string(delay_s) + " s: cancel replied " + reply.dump() +
                                ", job " + job.dump() + ", stored " + stored;
    if (reply.value("ok", false)) {
      ++acknowledged;
      EXPECT_EQ(job.value("message", ""), "cancelled") << context;
      EXPECT_EQ(stored, "cancelled") << context;
      early_s = delay_s;
    } else {
      ++refused;
      const std::string error = reply.value("error", "");
      EXPECT_TRUE(error == "calibration " + std::to_string(id) +
                               " has finished solving: too late to cancel" ||
                  error == "no calibration is running")
          << context;
      EXPECT_EQ(stored, "done") << context;
      EXPECT_TRUE(job.value("ok", false)) << context;
      late_s = delay_s;
    }
  }
  EXPECT_GT(acknowledged, 0);
  EXPECT_GT(refused, 0);
}

// A status reply never shows a job finished while the state it ended in is
// not yet taken: the job's thread stores its result before the event loop
// learns of it, and a status in between said "not running" with the state
// still "calibrating" (and a cancel then was neither refused as "no
// calibration is running" nor effective).
TEST_F(Commissioning, StatusNeverShowsAJobHalfFinished) {
  testing::ChildProcess daemon = start_with_simulated_drive("seed");
  ASSERT_FALSE(HasFailure());
  int polls = 0;
  for (int calibration = 0; calibration < 10; ++calibration) {
    ASSERT_TRUE(control_request(socket_, {{"cmd", "calibrate"}}).value("ok", false));
    // A daemon that never finishes fails the test instead of hanging it.
    const auto deadline = std::chrono::steady_clock::now() + seconds(60);
    for (;;) {
      ASSERT_LT(std::chrono::steady_clock::now(), deadline) << "calibration " << calibration;
      nlohmann::json s = status();
      ++polls;
      ASSERT_TRUE(s.contains("job")) << s.dump();
      if (!s["job"].value("running", true)) {
        ASSERT_EQ(s.value("state", ""), "calibrated") << "poll " << polls << ": " << s.dump();
        break;
      }
      ASSERT_EQ(s.value("state", ""), "calibrating") << s.dump();
    }
  }
  RecordProperty("polls", polls);
}

// Type=notify: READY once serving, STATUS with the state, WATCHDOG pings from
// the loop at half WatchdogSec, STOPPING on SIGTERM, through NOTIFY_SOCKET
// as systemd provides it.
TEST_F(Commissioning, TellsSystemdReadyStatusWatchdogAndStopping) {
  const std::string notify_path = dir_.file("notify.sock");
  const int notify = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
  sockaddr_un address{};
  address.sun_family = AF_UNIX;
  std::snprintf(address.sun_path, sizeof address.sun_path, "%s", notify_path.c_str());
  ASSERT_EQ(bind(notify, reinterpret_cast<sockaddr*>(&address), sizeof address), 0);
  setenv("NOTIFY_SOCKET", notify_path.c_str(), 1);
  setenv("WATCHDOG_USEC", "400000", 1);
  testing::ChildProcess daemon = start_daemon();
  unsetenv("NOTIFY_SOCKET");
  unsetenv("WATCHDOG_USEC");
  std::string messages;
  const auto receive = [&] {
    char buffer[4096];
    ssize_t n = 0;
    while ((n = recv(notify, buffer, sizeof buffer, 0)) > 0) {
      messages += std::string(buffer, static_cast<std::size_t>(n)) + "\n";
    }
  };
  ASSERT_TRUE(testing::wait_until(
      [&] {
        receive();
        std::size_t pings = 0;
        for (std::size_t at = messages.find("WATCHDOG=1"); at != std::string::npos;
             at = messages.find("WATCHDOG=1", at + 1)) {
          ++pings;
        }
        return pings >= 3;
      },
      seconds(10)))
      << messages;
  EXPECT_NE(messages.find("READY=1"), std::string::npos) << messages;
  EXPECT_NE(messages.find("STATUS=idle"), std::string::npos) << messages;
  ASSERT_EQ(client({"record", "start"}).exit_code, 0);
  EXPECT_EQ(daemon.stop(), 0);
  receive();
  EXPECT_NE(messages.find("STATUS=recording"), std::string::npos) << messages;
  EXPECT_NE(messages.find("STOPPING=1"), std::string::npos) << messages;
  close(notify);
}

}  // namespace
}  // namespace lprcal

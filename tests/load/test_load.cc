// Load (docs/reliability.md): a drive at 100 cycles/s with 30 transponders in
// every cycle, played at 20x real time for the equivalent of one hour
// (360 000 cycles, 10.8 million ranges, in 3 minutes), recorded by lprcald.
// Measured while it runs: the daemon's memory (VmRSS every second) and the
// control socket's `status` round trip (every 20 ms). Checked at the end:
// every range arrived and was stored, memory stayed flat, and the socket
// answered within 50 ms.
//
// The bus, and why (docs/reliability.md has the figures):
//  - candump (on this machine, in CI): the daemon replays a candump log
//    through the same decoder and cycle assembler as the live CAN driver,
//    paced at 20x by the log's timestamps. Everything behind the bus — the
//    recorder, the store, the control socket, the worker — carries the full
//    load.
//  - Modbus TCP with lpr-unit (here too): the input block carries at most
//    16 ranges, so 100 Hz x 16 transponders, at 10x for half an hour of
//    drive. Modbus needs one request per cycle at least (a cycle is 88
//    registers, a read at most 125), and a loopback round trip on the 2-core
//    machine is about 0.5 ms under load: at 20x (2000 cycles/s) that is no
//    margin at all, and the run measures the scheduler, not lprcald
//    (docs/reliability.md). A poll every 1 ms sees only the newest cycle; the
//    ones in between come from the unit's cycle history (docs/protocol.md),
//    so none is lost.
//  - SocketCAN with lpr-unit on vcan0 runs in the qemu VM (tests/vm), where
//    this machine's lack of KVM makes it an emulated CPU: scripts/load-vm.sh.
//
// Environment: LPRCAL_LOAD_SECONDS (drive length, default 3600),
// LPRCAL_LOAD_SPEED (default 20), LPRCAL_LOAD_MODBUS_SECONDS (default 1800),
// LPRCAL_LOAD_MODBUS_SPEED (default 10), LPRCAL_LOAD_MODBUS_HISTORY (the
// unit's --modbus-history, default 512; 0 shows what a unit without one
// loses), LPRCAL_LOAD_COVERAGE_S (the live
// coverage interval, default 0: off), LPRCAL_LOAD_REPORT (a file the
// figures are appended to, as Markdown table rows), LPRCAL_LOAD_KEEP_LOGS (a
// directory the daemon's log is copied to).

#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "candump.h"
#include "control_server.h"
#include "daemon/daemon_harness.h"
#include "lprcal/frames.h"
#include "store.h"
#include "support/process.h"

namespace lprcal {
namespace {

using std::chrono::milliseconds;
using std::chrono::seconds;

using harness::kBin;
constexpr double kCyclePeriodS = 0.01;  // 100 cycles/s
constexpr int kTransponders = 30;

double env_number(const char* name, double fallback) {
  const char* text = std::getenv(name);
  return text != nullptr && *text != '\0' ? std::atof(text) : fallback;
}

// The site: 30 transponders on a 6 x 5 grid 40 m apart at 11 m; one known
// fully, one by x and one by y (docs/formats.md).
struct Geometry {
  double x[kTransponders];
  double y[kTransponders];
  Geometry() {
    for (int i = 0; i < kTransponders; ++i) {
      x[i] = (i % 6) * 40.0;
      y[i] = (i / 6) * 40.0;
    }
  }
  std::string site_toml() const {
    return "[site]\nname = \"load\"\nantenna_height_m = 17.5\ntransponder_height_m = 11.0\n"
           "tolerance_m = 0.15\n\n[[transponder]]\nid = 1\nx_m = 0.0\ny_m = 0.0\n\n"
           "[[transponder]]\nid = 6\nx_m = 200.0\n\n[[transponder]]\nid = 25\ny_m = 160.0\n";
  }
  // Cycle n: the antenna drives around the grid's edge at 2 m/s; ranges to
  // every transponder, in mm, with a deterministic wobble of a few mm.
  CycleRecord cycle(std::uint32_t n, int transponders) const {
    const double perimeter = 2 * (200.0 + 160.0);
    double s = std::fmod(n * kCyclePeriodS * 2.0, perimeter);
    double ax = 0.0;
    double ay = 0.0;
    if (s < 200.0) {
      ax = s;
    } else if ((s -= 200.0) < 160.0) {
      ax = 200.0;
      ay = s;
    } else if ((s -= 160.0) < 200.0) {
      ax = 200.0 - s;
      ay = 160.0;
    } else {
      ay = 160.0 - (s - 200.0);
    }
    CycleRecord c;
    c.cycle = n;
    c.rx_realtime_s = 1.7e9 + n * kCyclePeriodS;
    c.rx_monotonic_s = c.rx_realtime_s;
    for (int i = 0; i < transponders; ++i) {
      const double d = std::sqrt((ax - x[i]) * (ax - x[i]) + (ay - y[i]) * (ay - y[i]) + 6.5 * 6.5);
      RangeRecord r;
      r.transponder = static_cast<std::uint16_t>(i + 1);
      r.distance_mm = static_cast<std::uint32_t>(std::lround(d * 1000.0 + ((n * 7 + i) % 11) - 5));
      r.level_db = static_cast<std::int8_t>(-40 - static_cast<int>(d / 10.0) % 60);
      c.ranges.push_back(r);
    }
    return c;
  }
};

// Percentile of sorted values.
double percentile(const std::vector<double>& sorted, double p) {
  if (sorted.empty()) {
    return NAN;
  }
  const auto index = static_cast<std::size_t>(std::ceil(p * static_cast<double>(sorted.size())));
  return sorted[std::min(sorted.size() - 1, index == 0 ? 0 : index - 1)];
}

long status_kib(pid_t pid, const char* field) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  const std::string key = std::string(field) + ":";
  while (std::getline(in, line)) {
    if (line.rfind(key, 0) == 0) {
      return std::stol(line.substr(key.size()));
    }
  }
  return -1;
}

// Samples the daemon's memory and the control socket's latency while a run lasts.
class Probe {
 public:
  Probe(pid_t pid, std::string socket) : pid_(pid), socket_(std::move(socket)) {
    memory_ = std::thread([this] {
      while (!stop_) {
        const long rss = status_kib(pid_, "VmRSS");
        if (rss > 0) {
          const std::lock_guard<std::mutex> lock(mutex_);
          rss_kib_.push_back(rss);
        }
        for (int i = 0; i < 10 && !stop_; ++i) {
          std::this_thread::sleep_for(milliseconds(100));
        }
      }
    });
    latency_ = std::thread([this] {
      while (!stop_) {
        const auto start = std::chrono::steady_clock::now();
        bool ok = false;
        try {
          ok = control_request(socket_, {{"cmd", "status"}}, 5000).value("ok", false);
        } catch (const std::exception&) {
          ok = false;
        }
        const double ms =
            std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
                .count();
        {
          const std::lock_guard<std::mutex> lock(mutex_);
          (ok ? latencies_ms_ : failed_ms_).push_back(ms);
        }
        std::this_thread::sleep_for(milliseconds(20));
      }
    });
  }
  ~Probe() { stop(); }

  void stop() {
    stop_ = true;
    if (memory_.joinable()) {
      memory_.join();
    }
    if (latency_.joinable()) {
      latency_.join();
    }
  }

  struct Figures {
    long rss_first_kib = 0, rss_last_kib = 0, rss_peak_kib = 0, rss_min_after_warmup_kib = 0;
    double p50_ms = 0, p99_ms = 0, max_ms = 0;
    std::size_t requests = 0, failed = 0;
  };
  Figures figures() {
    const std::lock_guard<std::mutex> lock(mutex_);
    Figures f;
    if (!rss_kib_.empty()) {
      f.rss_first_kib = rss_kib_.front();
      f.rss_last_kib = rss_kib_.back();
      f.rss_peak_kib = *std::max_element(rss_kib_.begin(), rss_kib_.end());
    }
    std::vector<double> sorted = latencies_ms_;
    std::sort(sorted.begin(), sorted.end());
    f.p50_ms = percentile(sorted, 0.50);
    f.p99_ms = percentile(sorted, 0.99);
    f.max_ms = sorted.empty() ? NAN : sorted.back();
    f.requests = sorted.size();
    f.failed = failed_ms_.size();
    return f;
  }
  // VmRSS at about `fraction` of the run (for "flat": the second half
  // against the first).
  long rss_at(double fraction) {
    const std::lock_guard<std::mutex> lock(mutex_);
    if (rss_kib_.empty()) {
      return -1;
    }
    return rss_kib_[std::min(
        rss_kib_.size() - 1,
        static_cast<std::size_t>(fraction * static_cast<double>(rss_kib_.size())))];
  }

 private:
  pid_t pid_;
  std::string socket_;
  std::atomic<bool> stop_{false};
  std::mutex mutex_;
  std::vector<long> rss_kib_;
  std::vector<double> latencies_ms_;
  std::vector<double> failed_ms_;
  std::thread memory_;
  std::thread latency_;
};

class Load : public ::testing::Test {
 protected:
  void SetUp() override {
    socket_ = dir_.file("control.sock");
    testing::write_text(dir_.file("site.toml"), geometry_.site_toml());
  }

  void write_config(const std::string& bus) {
    testing::write_text(dir_.file("lprcald.toml"),
                        "[bus]\n" + bus + "[site]\nfile = \"" + dir_.file("site.toml") +
                            "\"\n[storage]\ndatabase = \"" + dir_.file("lprcal.db") +
                            "\"\n[control]\nsocket = \"" + socket_ + "\"\n" + recording_);
  }

  testing::ChildProcess start_daemon(milliseconds ready_within = seconds(20)) {
    return harness::start_lprcald(dir_.file("lprcald.toml"), dir_.file("daemon.log"), socket_,
                                  ready_within);
  }

  // Cycles 1..count of the drive as the drive CSV lpr-unit plays
  // (docs/formats.md), `transponders` ranges each.
  void write_drive_csv(std::uint32_t count, int transponders) {
    std::FILE* csv = std::fopen(dir_.file("drive.csv").c_str(), "w");
    ASSERT_NE(csv, nullptr);
    std::fputs("cycle,transponder,range_m,time_s,level_db,error_code\n", csv);
    for (std::uint32_t n = 1; n <= count; ++n) {
      for (const RangeRecord& r : geometry_.cycle(n, transponders).ranges) {
        std::fprintf(csv, "%u,%u,%.3f,%.3f,%d,0\n", n, r.transponder, r.distance_mm / 1000.0,
                     n * kCyclePeriodS, r.level_db);
      }
    }
    ASSERT_EQ(std::fclose(csv), 0);
  }

  nlohmann::json status() { return control_request(socket_, {{"cmd", "status"}}, 10000); }

  // Checks and reports the run's figures.
  void report(const std::string& name, const Probe::Figures& f, double wall_s, double drive_s,
              std::int64_t cycles, std::int64_t ranges, std::int64_t missed, std::int64_t lost) {
    char line[640];
    std::snprintf(line, sizeof line,
                  "| %s | %.0f s of drive in %.1f s | %lld | %lld | %lld | %lld | %.1f / %.1f / "
                  "%.1f MB | %.2f / %.2f / %.2f ms (%zu requests, %zu failed) |",
                  name.c_str(), drive_s, wall_s, static_cast<long long>(cycles),
                  static_cast<long long>(ranges), static_cast<long long>(missed),
                  static_cast<long long>(lost), static_cast<double>(f.rss_first_kib) / 1024.0,
                  static_cast<double>(f.rss_last_kib) / 1024.0,
                  static_cast<double>(f.rss_peak_kib) / 1024.0, f.p50_ms, f.p99_ms, f.max_ms,
                  f.requests, f.failed);
    std::printf("[   LOAD   ] %s\n", line);
    if (const char* keep = std::getenv("LPRCAL_LOAD_KEEP_LOGS")) {
      testing::write_text(std::string(keep) + "/" + name.substr(0, name.find(',')) + "-daemon.log",
                          testing::read_text(dir_.file("daemon.log")));
    }
    RecordProperty("figures", line);
    if (const char* path = std::getenv("LPRCAL_LOAD_REPORT")) {
      std::ofstream(path, std::ios::app) << line << "\n";
    }
  }

  // The figures every run must meet; `p99_limit_ms` is the control socket's
  // latency bar (50 ms on real cores).
  void expect_within_limits(const Probe::Figures& f, Probe& probe, double p99_limit_ms = 50.0) {
    EXPECT_LT(f.p99_ms, p99_limit_ms)
        << "the control socket must answer within " << p99_limit_ms << " ms under load";
    EXPECT_EQ(f.failed, 0u) << "status requests that failed";
    // Flat: after the first quarter (the store's page cache and SQLite's
    // cache warming up), VmRSS grows by less than 16 MB to the end.
    const long settled = probe.rss_at(0.25);
    EXPECT_LT(f.rss_last_kib - settled, 16 * 1024)
        << "VmRSS " << settled << " kB at a quarter, " << f.rss_last_kib << " kB at the end";
  }

  Geometry geometry_;
  testing::TempDir dir_{"lprcal-load"};
  std::string socket_;
  // The live coverage solve reloads and solves the whole drive each time
  // (docs/reliability.md): on an hour at 100 Hz it is switched off unless
  // LPRCAL_LOAD_COVERAGE_S asks for it.
  std::string recording_ =
      "[recording]\ncoverage_interval_s = " +
      std::to_string(static_cast<int>(env_number("LPRCAL_LOAD_COVERAGE_S", 0))) + "\n";
};

TEST_F(Load, CandumpReplay100HzTimes30TranspondersAt20x) {
  const double drive_s = env_number("LPRCAL_LOAD_SECONDS", 3600);
  const double speed = env_number("LPRCAL_LOAD_SPEED", 20);
  const auto count = static_cast<std::uint32_t>(drive_s / kCyclePeriodS);

  // The log, as `candump -l` would have written it on site.
  {
    std::FILE* log = std::fopen(dir_.file("drive.log").c_str(), "w");
    ASSERT_NE(log, nullptr);
    std::string text;
    for (std::uint32_t n = 0; n < count; ++n) {
      const CycleRecord c = geometry_.cycle(n, kTransponders);
      for (const can::CanFrame& frame : can::encode_cycle(can::kDefaultBaseId, c)) {
        text += can::format_candump_line(c.rx_realtime_s, "can0", frame);
        text += '\n';
      }
      if (text.size() > (1 << 20)) {
        ASSERT_EQ(std::fwrite(text.data(), 1, text.size(), log), text.size());
        text.clear();
      }
    }
    ASSERT_EQ(std::fwrite(text.data(), 1, text.size(), log), text.size());
    ASSERT_EQ(std::fclose(log), 0);
  }
  testing::write_text(dir_.file("one.log"),
                      can::format_candump({geometry_.cycle(0, 1)}, can::kDefaultBaseId, "can0"));

  // The recording is started on a first run and resumed by the second at
  // once, so the replay, which begins with the daemon, loses no cycle.
  write_config("kind = \"candump\"\ncandump_path = \"" + dir_.file("one.log") + "\"\n");
  {
    testing::ChildProcess daemon = start_daemon();
    ASSERT_TRUE(
        control_request(socket_, {{"cmd", "record-start"}, {"name", "load"}}).value("ok", false));
    ASSERT_EQ(daemon.stop(), 0) << daemon.log();
  }
  char speed_text[32];
  std::snprintf(speed_text, sizeof speed_text, "%g", speed);
  write_config("kind = \"candump\"\ncandump_path = \"" + dir_.file("drive.log") +
               "\"\ncandump_speed = " + speed_text + "\n");
  const auto start = std::chrono::steady_clock::now();
  // The daemon reads the whole log once before it serves (a malformed line
  // fails the start): half a gigabyte takes a while.
  testing::ChildProcess daemon = start_daemon(seconds(120));
  Probe probe(daemon.pid(), socket_);
  const double expected_s = drive_s / speed;
  nlohmann::json s;
  ASSERT_TRUE(testing::wait_until(
      [&] {
        s = status();
        return s["bus"].value("cycles", 0U) >= count &&
               s["recording"].value("pending_cycles", 1) == 0;
      },
      milliseconds(static_cast<long long>(expected_s * 1000 * 1.5) + 120000)))
      << s.dump();
  const double wall_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  probe.stop();
  const nlohmann::json stopped = control_request(socket_, {{"cmd", "record-stop"}}, 60000);
  ASSERT_TRUE(stopped.value("ok", false)) << stopped.dump();
  EXPECT_EQ(daemon.stop(seconds(60)), 0) << testing::read_text(dir_.file("daemon.log"));

  Store store(dir_.file("lprcal.db"));
  const std::optional<DriveInfo> drive = store.drive(1);
  ASSERT_TRUE(drive.has_value());
  const Probe::Figures f = probe.figures();
  report("candump, 100 Hz x 30, " + std::string(speed_text) + "x", f, wall_s, drive_s,
         drive->cycles, drive->ranges, drive->missed_cycles, drive->lost_ranges);
  EXPECT_EQ(drive->cycles, static_cast<std::int64_t>(count));
  EXPECT_EQ(drive->ranges, static_cast<std::int64_t>(count) * kTransponders);
  EXPECT_EQ(drive->missed_cycles, 0);
  EXPECT_EQ(drive->lost_ranges, 0);
  EXPECT_EQ(s["bus"].value("incomplete_cycles", 1), 0);
  // Kept up: the replay of the log's hour took its 3 minutes, not more.
  EXPECT_LT(wall_s, expected_s * 1.1 + 30.0);
  expect_within_limits(f, probe);
}

TEST_F(Load, ModbusTcp100HzTimes16TranspondersAt10x) {
  const double drive_s = env_number("LPRCAL_LOAD_MODBUS_SECONDS", 1800);
  const double speed = env_number("LPRCAL_LOAD_MODBUS_SPEED", 10);
  const auto count = static_cast<std::uint32_t>(drive_s / kCyclePeriodS);
  constexpr int kModbusTransponders = 16;  // the input block's limit
  ASSERT_NO_FATAL_FAILURE(write_drive_csv(count, kModbusTransponders));
  const int port = testing::free_tcp_port();
  write_config("kind = \"modbus-tcp\"\nmodbus_port = " + std::to_string(port) +
               "\npoll_interval_ms = 1\nreopen_min_ms = 20\n");
  testing::ChildProcess daemon = start_daemon();
  ASSERT_TRUE(
      control_request(socket_, {{"cmd", "record-start"}, {"name", "load"}}).value("ok", false));
  char speed_text[32];
  std::snprintf(speed_text, sizeof speed_text, "%g", speed);
  testing::ChildProcess unit(
      {kBin + "/lpr-unit", "serve", "--transport", "modbus-tcp", "--listen",
       "127.0.0.1:" + std::to_string(port), "--drive", dir_.file("drive.csv"), "--speed",
       speed_text, "--table-store", dir_.file("unit-table.csv"), "--wait-for-client",
       "--modbus-history",
       std::to_string(static_cast<int>(env_number("LPRCAL_LOAD_MODBUS_HISTORY", 512)))},
      dir_.file("unit.log"));
  const auto start = std::chrono::steady_clock::now();
  Probe probe(daemon.pid(), socket_);
  const double expected_s = drive_s / speed;
  nlohmann::json s;
  // Done when the unit has played its last cycle and the daemon, having
  // received nothing new for half a second, has committed all it received.
  std::uint64_t received_before = 0;
  auto quiet_since = std::chrono::steady_clock::now();
  ASSERT_TRUE(testing::wait_until(
      [&] {
        s = status();
        const std::uint64_t received = s["bus"].value("cycles", 0ULL);
        const auto now = std::chrono::steady_clock::now();
        if (received != received_before) {
          received_before = received;
          quiet_since = now;
        }
        return testing::read_text(dir_.file("unit.log")).find("lpr-unit: played ") !=
                   std::string::npos &&
               s["recording"].value("pending_cycles", 1) == 0 &&
               now - quiet_since >= milliseconds(500);
      },
      milliseconds(static_cast<long long>(expected_s * 1000 * 1.5) + 60000)))
      << s.dump() << testing::read_text(dir_.file("unit.log"));
  const double wall_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  probe.stop();
  ASSERT_TRUE(control_request(socket_, {{"cmd", "record-stop"}}, 60000).value("ok", false));
  EXPECT_EQ(daemon.stop(seconds(60)), 0) << testing::read_text(dir_.file("daemon.log"));
  unit.stop();

  Store store(dir_.file("lprcal.db"));
  const std::optional<DriveInfo> drive = store.drive(1);
  ASSERT_TRUE(drive.has_value());
  const Probe::Figures f = probe.figures();
  report("Modbus TCP, 100 Hz x 16, " + std::string(speed_text) + "x", f, wall_s, drive_s,
         drive->cycles, drive->ranges, drive->missed_cycles, drive->lost_ranges);
  std::printf("[   LOAD   ] Modbus: %llu of the cycles read from the unit's history\n",
              s["bus"].value("late_cycles", 0ULL));
  // Every cycle the unit played from the first one polled on is stored, bit
  // for bit, in order: the ones a poll came too late for were read from the
  // unit's history. (The unit starts playing as the client connects, and the
  // client's first cycle is where its counting starts: on a busy machine the
  // first poll may come a few cycles, at 20x a few ms, after that.)
  const std::vector<CycleRecord> stored = store.load_cycles(1);
  ASSERT_FALSE(stored.empty());
  const std::uint32_t first = stored.front().cycle;
  EXPECT_LE(first, 100u) << "cycles played before the first poll: 50 ms at 20x";
  EXPECT_EQ(stored.size(), count - (first - 1));
  for (std::size_t i = 0; i < stored.size(); ++i) {
    ASSERT_EQ(stored[i].cycle, first + i) << "at " << i;
    ASSERT_EQ(stored[i].ranges, geometry_.cycle(stored[i].cycle, kModbusTransponders).ranges)
        << "cycle " << stored[i].cycle;
  }
  EXPECT_EQ(drive->cycles, static_cast<std::int64_t>(stored.size()));
  EXPECT_EQ(drive->ranges, static_cast<std::int64_t>(stored.size()) * kModbusTransponders);
  EXPECT_EQ(drive->missed_cycles, 0);
  EXPECT_EQ(drive->lost_ranges, 0);
  // Kept up: the unit's hour took its 3 minutes, not more.
  EXPECT_LT(wall_s, expected_s * 1.1 + 30.0);
  expect_within_limits(f, probe);
}

// In the VM only (scripts/load-vm.sh): lpr-unit sends every cycle as CAN
// frames on vcan0, lprcald receives them through its SocketCAN driver. The
// VM's one emulated CPU carries both programs, so this measures how far the
// whole chain goes there, not the daemon alone.
TEST_F(Load, SocketCanOnVcan100HzTimes30Transponders) {
  if (std::getenv("LPRCAL_IN_CAN_VM") == nullptr) {
    GTEST_SKIP() << "needs vcan0: runs in the qemu VM (scripts/load-vm.sh)";
  }
  const double drive_s = env_number("LPRCAL_LOAD_CAN_SECONDS", 600);
  const double speed = env_number("LPRCAL_LOAD_CAN_SPEED", 20);
  const auto count = static_cast<std::uint32_t>(drive_s / kCyclePeriodS);
  ASSERT_NO_FATAL_FAILURE(write_drive_csv(count, kTransponders));
  write_config("kind = \"socketcan\"\ncan_interface = \"vcan0\"\n");
  testing::ChildProcess daemon = start_daemon();
  ASSERT_TRUE(
      control_request(socket_, {{"cmd", "record-start"}, {"name", "load"}}).value("ok", false));
  char speed_text[32];
  std::snprintf(speed_text, sizeof speed_text, "%g", speed);
  const auto start = std::chrono::steady_clock::now();
  testing::ChildProcess unit(
      {kBin + "/lpr-unit", "serve", "--transport", "socketcan", "--interface", "vcan0", "--drive",
       dir_.file("drive.csv"), "--speed", speed_text, "--table-store", dir_.file("unit-table.csv"),
       "--linger-s", "0"},
      dir_.file("unit.log"));
  Probe probe(daemon.pid(), socket_);
  const double expected_s = drive_s / speed;
  nlohmann::json s;
  ASSERT_TRUE(testing::wait_until(
      [&] {
        s = status();
        const std::uint64_t seen =
            s["bus"].value("cycles", 0ULL) + s["bus"].value("missed_cycles", 0ULL);
        return (seen >= count || !unit.running()) && s["recording"].value("pending_cycles", 1) == 0;
      },
      milliseconds(static_cast<long long>(expected_s * 1000 * 3) + 120000)))
      << s.dump();
  std::this_thread::sleep_for(milliseconds(500));
  const double wall_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  probe.stop();
  s = status();
  ASSERT_TRUE(control_request(socket_, {{"cmd", "record-stop"}}, 60000).value("ok", false));
  EXPECT_EQ(daemon.stop(seconds(60)), 0) << testing::read_text(dir_.file("daemon.log"));
  Store store(dir_.file("lprcal.db"));
  const std::optional<DriveInfo> drive = store.drive(1);
  ASSERT_TRUE(drive.has_value());
  const Probe::Figures f = probe.figures();
  report("SocketCAN in the VM, 100 Hz x 30, " + std::string(speed_text) + "x", f, wall_s, drive_s,
         drive->cycles, drive->ranges, drive->missed_cycles, drive->lost_ranges);
  std::printf("[   LOAD   ] unit: %s\n", testing::read_text(dir_.file("unit.log")).c_str());
  EXPECT_EQ(drive->cycles, static_cast<std::int64_t>(count));
  EXPECT_EQ(drive->ranges, static_cast<std::int64_t>(count) * kTransponders);
  EXPECT_EQ(drive->missed_cycles, 0);
  EXPECT_EQ(drive->lost_ranges, 0);
  // One emulated CPU runs lpr-unit, lprcald and this probe in turn: a status
  // request waits for the others' time slices, so the latency here says more
  // about the emulator than about the daemon (docs/reliability.md).
  expect_within_limits(f, probe, 1000.0);
}

}  // namespace
}  // namespace lprcal

// The SocketCAN transport against lpr-unit on a real vcan0 bus. Meant to run
// inside tests/vm/can-vm.sh (ctest: can_vm_tests), all cases in one VM boot.
// Where the kernel has no CAN every case skips with the reason; inside the VM
// (LPRCAL_IN_CAN_VM=1) a missing bus is a failure instead.

#include <fcntl.h>
#include <gtest/gtest.h>
#include <linux/can.h>
#include <net/if.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "candump.h"
#include "lprcal/drive_cycles.h"
#include "lprcal/io.h"
#include "lprcal/transport.h"
#include "transport_can.h"

extern char** environ;

namespace lprcal {
namespace {

using Clock = std::chrono::steady_clock;

constexpr const char* kInterface = "vcan0";
constexpr std::uint32_t kBase = 0x300;
constexpr int kCycles = 240;  // 48 s of drive: 2.4 s at --speed 20
constexpr double kSpeed = 20.0;

const std::string kBinDir = LPRCAL_BIN_DIR;

// Why the CAN cases cannot run here ("" when they can).
std::string can_unavailable() {
  const int fd = socket(PF_CAN, SOCK_RAW, CAN_RAW);
  if (fd < 0) {
    return std::string("no SocketCAN in this kernel: socket(AF_CAN): ") + std::strerror(errno) +
           " (run through tests/vm/can-vm.sh; ctest -L vm)";
  }
  close(fd);
  if (if_nametoindex(kInterface) == 0) {
    return std::string("no ") + kInterface + " interface: " + std::strerror(errno);
  }
  return "";
}

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

void write_text(const std::string& path, const std::string& text) {
  std::ofstream out(path);
  out << text;
}

bool file_exists(const std::string& path) {
  struct stat st {};
  return stat(path.c_str(), &st) == 0;
}

// Sockets on vcan0 that receive every frame (like candump without filters).
int can_receivers() {
  std::ifstream in("/proc/net/can/rcvlist_all");
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    if (line.find(kInterface) != std::string::npos && line.find("no entry") == std::string::npos) {
      ++n;
    }
  }
  return n;
}

// A child process with its stdout and stderr in `log`.
class Child {
 public:
  Child(const std::vector<std::string>& argv, const std::string& log) : log_(log) {
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_adddup2(&actions, 1, 2);
    std::vector<char*> args;
    for (const std::string& a : argv) {
      args.push_back(const_cast<char*>(a.c_str()));
    }
    args.push_back(nullptr);
    const int rc = posix_spawn(&pid_, args[0], &actions, nullptr, args.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    if (rc != 0) {
      pid_ = -1;
      ADD_FAILURE() << "posix_spawn " << argv[0] << ": " << std::strerror(rc);
    }
  }
  ~Child() { kill_and_wait(); }
  Child(const Child&) = delete;
  Child& operator=(const Child&) = delete;

  // True once the child has exited; its wait status in `status`.
  bool exited() {
    if (pid_ < 0) {
      return true;
    }
    int status = 0;
    if (waitpid(pid_, &status, WNOHANG) == pid_) {
      pid_ = -1;
      status_ = status;
      return true;
    }
    return false;
  }
  bool wait_exit(double timeout_s) {
    const Clock::time_point deadline = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                                          std::chrono::duration<double>(timeout_s));
    while (!exited()) {
      if (Clock::now() > deadline) {
        return false;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return true;
  }
  void kill_and_wait(int sig = SIGTERM) {
    if (pid_ < 0) {
      return;
    }
    kill(pid_, sig);
    if (!wait_exit(5.0)) {
      kill(pid_, SIGKILL);
      wait_exit(5.0);
    }
  }
  int exit_code() const { return WIFEXITED(status_) ? WEXITSTATUS(status_) : -1; }
  std::string log() const { return read_text(log_); }

 private:
  pid_t pid_ = -1;
  int status_ = 0;
  std::string log_;
};

// Services `transport` (polling its event fd like the daemon) until `done`
// or the timeout; returns done().
bool pump(Transport& transport, std::vector<CycleRecord>& cycles, const std::function<bool()>& done,
          double timeout_s) {
  const Clock::time_point deadline = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                                        std::chrono::duration<double>(timeout_s));
  while (!done()) {
    if (Clock::now() > deadline) {
      return false;
    }
    pollfd p{transport.event_fd(), POLLIN, 0};
    poll(&p, 1, 20);
    transport.service(cycles);
  }
  return true;
}

void pump_for(Transport& transport, std::vector<CycleRecord>& cycles, double seconds) {
  pump(
      transport, cycles, [] { return false; }, seconds);
}

TransponderTable make_table(std::size_t n, std::int32_t shift) {
  TransponderTable table;
  for (std::size_t i = 0; i < n; ++i) {
    TableEntry e;
    e.transponder = static_cast<std::uint16_t>(3 * i + 1);
    e.x_mm = static_cast<std::int32_t>(i) * 2500 + shift;
    e.y_mm = -static_cast<std::int32_t>(i) * 1300 - shift;
    e.height_mm = 12000 + static_cast<std::int32_t>(i % 7);
    table.push_back(e);
  }
  return table;
}

// The rows of `lpr-unit show-table` (comments and header skipped).
TransponderTable parse_show_table(const std::string& text) {
  TransponderTable table;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#' || line.rfind("transponder", 0) == 0) {
      continue;
    }
    TableEntry e;
    int id = 0;
    if (std::sscanf(line.c_str(), "%d,%d,%d,%d", &id, &e.x_mm, &e.y_mm, &e.height_mm) == 4) {
      e.transponder = static_cast<std::uint16_t>(id);
      table.push_back(e);
    }
  }
  return table;
}

class CanBus : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    skip_reason_ = new std::string(can_unavailable());
    if (!skip_reason_->empty()) {
      return;
    }
    char dir[] = "/tmp/lprcal-can-XXXXXX";
    if (mkdtemp(dir) == nullptr) {
      *skip_reason_ = std::string("mkdtemp: ") + std::strerror(errno);
      return;
    }
    dir_ = new std::string(dir);
    // A small simulated drive: the first kCycles cycles of a straight site.
    const std::string sim = *dir_ + "/sim";
    const std::string command = kBinDir + "/lprcal simulate --kind straight --seed 3 --out " + sim +
                                " > " + *dir_ + "/simulate.log 2>&1";
    if (std::system(command.c_str()) != 0) {
      setup_error_ =
          new std::string("lprcal simulate failed: " + read_text(*dir_ + "/simulate.log"));
      return;
    }
    Drive drive = read_drive_csv(sim + "/drive.csv");
    Drive small = drive;
    small.ranges.clear();
    Drive tiny = small;
    for (const RangeMeasurement& m : drive.ranges) {
      if (m.cycle <= kCycles) {
        small.ranges.push_back(m);
      }
      if (m.cycle <= 3) {
        tiny.ranges.push_back(m);
      }
    }
    write_text(*dir_ + "/drive.csv", format_drive_csv(small));
    write_text(*dir_ + "/tiny.csv", format_drive_csv(tiny));
    expected_ =
        new std::vector<CycleRecord>(cycles_from_drive(read_drive_csv(*dir_ + "/drive.csv")));
  }

  void SetUp() override {
    if (!skip_reason_->empty()) {
      if (std::getenv("LPRCAL_IN_CAN_VM") != nullptr) {
        FAIL() << "inside the CAN VM but " << *skip_reason_;
      }
      GTEST_SKIP() << *skip_reason_;
    }
    ASSERT_EQ(setup_error_, nullptr) << *setup_error_;
    ASSERT_EQ(expected_->size(), static_cast<std::size_t>(kCycles));
  }

  static std::string path(const std::string& name) { return *dir_ + "/" + name; }

  static TransportConfig config() {
    TransportConfig c;
    c.kind = "socketcan";
    c.can_interface = kInterface;
    c.can_base_id = kBase;
    // Emulated CPUs are slow; the timeout cases set their own.
    c.response_timeout_ms = 3000;
    return c;
  }

  // lpr-unit serve on vcan0; returns once it is serving (its ready file).
  static std::unique_ptr<Child> start_unit(const std::string& name, const std::string& drive,
                                           const std::vector<std::string>& extra,
                                           double speed = kSpeed, double linger_s = 0.3) {
    const std::string ready = path(name + ".ready");
    std::remove(ready.c_str());
    std::vector<std::string> argv = {kBinDir + "/lpr-unit",
                                     "serve",
                                     "--transport",
                                     "socketcan",
                                     "--interface",
                                     kInterface,
                                     "--drive",
                                     drive,
                                     "--speed",
                                     std::to_string(speed),
                                     "--table-store",
                                     path("store.csv"),
                                     "--ready-file",
                                     ready};
    if (linger_s >= 0) {
      argv.push_back("--linger-s");
      argv.push_back(std::to_string(linger_s));
    }
    argv.insert(argv.end(), extra.begin(), extra.end());
    auto unit = std::make_unique<Child>(argv, path(name + ".log"));
    const Clock::time_point deadline = Clock::now() + std::chrono::seconds(20);
    while (!file_exists(ready) && !unit->exited() && Clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    EXPECT_TRUE(file_exists(ready)) << "lpr-unit did not start: " << unit->log();
    return unit;
  }

  // A unit that plays the tiny drive once and then just serves tables.
  static std::unique_ptr<Child> start_table_unit(const std::string& name,
                                                 const std::vector<std::string>& extra = {}) {
    return start_unit(name, path("tiny.csv"), extra, kSpeed, -1.0);
  }

  static TransponderTable show_table() {
    const std::string out = path("show-table.out");
    const std::string command =
        kBinDir + "/lpr-unit show-table --table-store " + path("store.csv") + " > " + out + " 2>&1";
    EXPECT_EQ(std::system(command.c_str()), 0) << read_text(out);
    return parse_show_table(read_text(out));
  }

  // Plays the drive through `unit` while pumping; returns when it is done.
  static void play_through(Transport& transport, Child& unit, std::vector<CycleRecord>& got) {
    EXPECT_TRUE(pump(
        transport, got, [&] { return unit.exited(); }, 120.0))
        << "playback did not end: " << unit.log();
    pump_for(transport, got, 0.3);
    EXPECT_EQ(unit.exit_code(), 0) << unit.log();
  }

  static std::string* skip_reason_;
  static std::string* setup_error_;
  static std::string* dir_;
  static std::vector<CycleRecord>* expected_;
};

std::string* CanBus::skip_reason_ = nullptr;
std::string* CanBus::setup_error_ = nullptr;
std::string* CanBus::dir_ = nullptr;
std::vector<CycleRecord>* CanBus::expected_ = nullptr;

void expect_identical(const std::vector<CycleRecord>& got, const std::vector<CycleRecord>& want) {
  ASSERT_EQ(got.size(), want.size());
  for (std::size_t i = 0; i < got.size(); ++i) {
    EXPECT_EQ(got[i].cycle, want[i].cycle) << i;
    EXPECT_EQ(got[i].ranges, want[i].ranges) << "cycle " << want[i].cycle;
    EXPECT_TRUE(got[i].complete) << "cycle " << want[i].cycle;
    EXPECT_EQ(got[i].lost_ranges, 0U);
  }
}

// What a lossy receipt must look like: every cycle one of the drive's, its
// ranges a subsequence of the drive's with the shortfall counted, and the
// status counters equal to what is absent. Returns the number of cycles
// absent before the last received one.
std::uint64_t check_lossy(const std::vector<CycleRecord>& got, const std::vector<CycleRecord>& want,
                          const TransportStatus& status) {
  std::map<std::uint32_t, const CycleRecord*> by_counter;
  for (const CycleRecord& c : want) {
    by_counter[c.cycle] = &c;
  }
  std::uint64_t lost = 0;
  std::uint64_t incomplete = 0;
  for (const CycleRecord& c : got) {
    const auto it = by_counter.find(c.cycle);
    if (it == by_counter.end()) {
      ADD_FAILURE() << "cycle " << c.cycle << " is not in the drive";
      continue;
    }
    const std::vector<RangeRecord>& all = it->second->ranges;
    std::size_t j = 0;
    for (const RangeRecord& r : c.ranges) {
      while (j < all.size() && !(all[j] == r)) {
        ++j;
      }
      EXPECT_LT(j, all.size()) << "cycle " << c.cycle << ": a range the unit never sent";
      ++j;
    }
    EXPECT_EQ(c.lost_ranges, all.size() - c.ranges.size()) << "cycle " << c.cycle;
    EXPECT_EQ(c.complete, c.ranges.size() == all.size()) << "cycle " << c.cycle;
    lost += c.lost_ranges;
    incomplete += c.complete ? 0 : 1;
  }
  std::uint64_t absent = 0;
  if (!got.empty()) {
    absent = got.back().cycle - got.front().cycle + 1 - got.size();
  }
  EXPECT_EQ(status.cycles, got.size());
  EXPECT_EQ(status.lost_ranges, lost);
  EXPECT_EQ(status.incomplete_cycles, incomplete);
  EXPECT_EQ(status.missed_cycles, absent);
  EXPECT_EQ(status.unit_restarts, 0U);
  return absent;
}

TEST_F(CanBus, PlaybackArrivesBitIdenticalAndCandumpRecordsIt) {
  const std::unique_ptr<Transport> transport = make_socketcan_transport(config());
  transport->start();
  ASSERT_TRUE(transport->status().link_up) << transport->status().last_error;

  // candump from can-utils records the same bus, for the replay test below.
  const std::string candump = LPRCAL_CANDUMP_PATH;
  std::unique_ptr<Child> recorder;
  if (!candump.empty() && candump[0] == '/' && file_exists(candump)) {
    const int receivers = can_receivers();
    recorder = std::make_unique<Child>(std::vector<std::string>{candump, "-L", kInterface},
                                       path("live.log"));
    // candump has no ready signal: it is recording once its socket shows up
    // among the bus's receivers.
    const Clock::time_point deadline = Clock::now() + std::chrono::seconds(10);
    while (can_receivers() <= receivers && Clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    EXPECT_GT(can_receivers(), receivers) << "candump did not start: " << recorder->log();
  }

  const Clock::time_point t0 = Clock::now();
  auto unit = start_unit("clean", path("drive.csv"), {});
  std::vector<CycleRecord> got;
  play_through(*transport, *unit, got);
  const double seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  std::printf("[ timing   ] %d cycles at --speed %.0f in %.2f s\n", kCycles, kSpeed, seconds);

  expect_identical(got, *expected_);
  const TransportStatus s = transport->status();
  EXPECT_TRUE(s.link_up);
  EXPECT_EQ(s.cycles, expected_->size());
  EXPECT_EQ(s.missed_cycles, 0U);
  EXPECT_EQ(s.incomplete_cycles, 0U);
  EXPECT_EQ(s.lost_ranges, 0U);
  EXPECT_EQ(s.malformed, 0U);
  EXPECT_EQ(s.unit_restarts, 0U);
  EXPECT_EQ(s.reopens, 0U);
  std::uint64_t ranges = 0;
  for (const CycleRecord& c : *expected_) {
    ranges += c.ranges.size();
  }
  EXPECT_EQ(s.ranges, ranges);
  // Receive stamps are the PC's clocks, in order.
  for (std::size_t i = 1; i < got.size(); ++i) {
    EXPECT_LE(got[i - 1].rx_monotonic_s, got[i].rx_monotonic_s);
  }
  transport->stop();
  EXPECT_FALSE(transport->status().link_up);

  if (recorder) {
    recorder->kill_and_wait(SIGINT);
    can::CandumpStats stats;
    const std::vector<CycleRecord> replayed =
        can::cycles_from_candump(path("live.log"), kBase, &stats);
    std::printf("[ candump  ] recorded %llu frames live, %zu cycles\n",
                static_cast<unsigned long long>(stats.lines), replayed.size());
    expect_identical(replayed, *expected_);
  }
}

TEST_F(CanBus, CandumpReplayOfRecordedAndFormattedLogs) {
  // The formatter's log of the drive, and candump's own if the test above recorded one.
  write_text(path("formatted.log"), can::format_candump(*expected_, kBase, kInterface, 1.7e9));
  std::vector<std::string> logs = {path("formatted.log")};
  if (file_exists(path("live.log"))) {
    logs.push_back(path("live.log"));
  } else {
    std::printf("[ note     ] no live candump log (candump not found at build time)\n");
  }
  for (const std::string& log : logs) {
    TransportConfig c;
    c.kind = "candump";
    c.candump_path = log;
    c.can_base_id = kBase;
    const std::unique_ptr<Transport> replay = make_candump_transport(c);
    replay->start();
    std::vector<CycleRecord> got;
    EXPECT_TRUE(pump(
        *replay, got, [&] { return replay->finished(); }, 30.0))
        << log;
    expect_identical(got, *expected_);
    EXPECT_EQ(replay->status().missed_cycles, 0U) << log;
    EXPECT_THROW(replay->write_table(make_table(1, 0)), TransportError);
  }
}

TEST_F(CanBus, DroppedFramesAndCyclesAreCountedExactly) {
  const std::unique_ptr<Transport> transport = make_socketcan_transport(config());
  transport->start();
  auto unit = start_unit(
      "drops", path("drive.csv"),
      {"--fault", "seed=7", "--fault", "drop-frames=0.1", "--fault", "drop-cycles=0.08"});
  std::vector<CycleRecord> got;
  play_through(*transport, *unit, got);
  const TransportStatus s = transport->status();
  const std::uint64_t absent = check_lossy(got, *expected_, s);
  std::printf("[ counts   ] %llu missed, %llu incomplete, %llu ranges lost\n",
              static_cast<unsigned long long>(s.missed_cycles),
              static_cast<unsigned long long>(s.incomplete_cycles),
              static_cast<unsigned long long>(s.lost_ranges));
  EXPECT_GT(absent, 0U) << "drop-cycles never fired";
  EXPECT_GT(s.lost_ranges, 0U) << "drop-frames never fired";
  // The unit says how many cycles it dropped; all of them are accounted for
  // (a dropped last cycle cannot be seen as a gap).
  const std::size_t dropped = expected_->size() - got.size();
  EXPECT_NE(unit->log().find(", dropped " + std::to_string(dropped) + "\n"), std::string::npos)
      << unit->log();
  EXPECT_LE(absent, dropped);
}

TEST_F(CanBus, UnitBusOffIsAGapNotALinkLoss) {
  const std::unique_ptr<Transport> transport = make_socketcan_transport(config());
  transport->start();
  // Silent for 1 s from cycle 60: about 100 cycles at --speed 20 (one per 10 ms).
  auto unit = start_unit("busoff", path("drive.csv"), {"--fault", "bus-off=1000@60"});
  std::vector<CycleRecord> got;
  play_through(*transport, *unit, got);
  const TransportStatus s = transport->status();
  const std::uint64_t absent = check_lossy(got, *expected_, s);
  std::printf("[ counts   ] bus-off: %llu cycles missed\n",
              static_cast<unsigned long long>(absent));
  EXPECT_GT(absent, 5U);
  EXPECT_EQ(got.back().cycle, expected_->back().cycle);
  EXPECT_TRUE(s.link_up);
  EXPECT_EQ(s.reopens, 0U);
}

TEST_F(CanBus, InterfaceDownAndUpReopensAndReceivesAgain) {
  TransportConfig c = config();
  c.reopen_min_ms = 50;
  c.reopen_max_ms = 400;
  const std::unique_ptr<Transport> transport = make_socketcan_transport(c);
  transport->start();
  auto unit = start_unit("linkdown", path("drive.csv"), {}, 10.0);
  std::vector<CycleRecord> got;
  ASSERT_TRUE(pump(
      *transport, got, [&] { return got.size() >= 40; }, 60.0))
      << unit->log();

  ASSERT_EQ(std::system("ip link set vcan0 down"), 0);
  // The loss is seen at the next service(): the socket reports ENETDOWN.
  EXPECT_TRUE(pump(
      *transport, got, [&] { return !transport->status().link_up; }, 5.0));
  const TransportStatus down = transport->status();
  EXPECT_NE(down.last_error.find("vcan0"), std::string::npos) << down.last_error;
  EXPECT_NE(down.last_error.find("ENETDOWN"), std::string::npos) << down.last_error;
  pump_for(*transport, got, 0.4);  // reopen attempts fail meanwhile: the interface is down
  EXPECT_FALSE(transport->status().link_up);
  EXPECT_NE(transport->status().last_error.find("down"), std::string::npos)
      << transport->status().last_error;
  const std::size_t before_up = got.size();
  ASSERT_EQ(std::system("ip link set vcan0 up"), 0);

  EXPECT_TRUE(pump(
      *transport, got, [&] { return transport->status().reopens >= 1; }, 10.0))
      << transport->status().last_error;
  play_through(*transport, *unit, got);
  const TransportStatus s = transport->status();
  EXPECT_TRUE(s.link_up);
  EXPECT_GE(s.reopens, 1U);
  EXPECT_GT(got.size(), before_up + 20) << "nothing received after the reopen";
  EXPECT_EQ(got.back().cycle, expected_->back().cycle);
  const std::uint64_t absent = check_lossy(got, *expected_, s);
  std::printf("[ counts   ] link down: %llu cycles missed, %llu reopens\n",
              static_cast<unsigned long long>(absent), static_cast<unsigned long long>(s.reopens));
  EXPECT_GT(absent, 0U);
  // The unit noticed too, and said so.
  EXPECT_NE(unit->log().find("sending again"), std::string::npos) << unit->log();
}

TEST_F(CanBus, TableWriteReadBackAndShowTable) {
  std::remove(path("store.csv").c_str());
  auto unit = start_table_unit("table");
  const std::unique_ptr<Transport> transport = make_socketcan_transport(config());
  transport->start();
  const TransponderTable table = make_table(30, 0);
  transport->write_table(table);
  EXPECT_EQ(transport->read_table(), table);

  // The largest table the unit takes: 9558 data frames, 299 flow-control blocks.
  const TransponderTable big = make_table(4096, 17);
  const Clock::time_point t0 = Clock::now();
  transport->write_table(big);
  std::printf("[ timing   ] 4096-entry table written and read back in %.2f s\n",
              std::chrono::duration<double>(Clock::now() - t0).count());

  // The empty table is a table too.
  transport->write_table({});
  EXPECT_TRUE(transport->read_table().empty());

  transport->write_table(table);
  unit->kill_and_wait();
  EXPECT_EQ(unit->exit_code(), 0) << unit->log();
  EXPECT_EQ(show_table(), table);

  // The PC refuses a table the unit would refuse, without sending it.
  TransponderTable bad = table;
  bad[1].transponder = bad[0].transponder;
  try {
    transport->write_table(bad);
    ADD_FAILURE() << "a table with a repeated id was written";
  } catch (const TransportError& e) {
    EXPECT_NE(std::string(e.what()).find("socketcan vcan0: table write: entry 1"),
              std::string::npos)
        << e.what();
  }
}

TEST_F(CanBus, BadCrcIsNamedAndTheOldTableKept) {
  std::remove(path("store.csv").c_str());
  const TransponderTable old_table = make_table(10, 0);
  const std::unique_ptr<Transport> transport = make_socketcan_transport(config());
  transport->start();
  {
    auto unit = start_table_unit("before-bad-crc");
    transport->write_table(old_table);
  }
  auto unit = start_table_unit("bad-crc", {"--fault", "bad-crc"});
  try {
    transport->write_table(make_table(20, 5));
    ADD_FAILURE() << "a corrupted transfer was applied";
  } catch (const TransportError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("socketcan vcan0: table write: commit: unit answered BAD_CRC"),
              std::string::npos)
        << what;
    EXPECT_EQ(what.find('\n'), std::string::npos);
  }
  EXPECT_EQ(transport->read_table(), old_table);
  // The fault fired once; the next write goes through.
  transport->write_table(make_table(20, 5));
  EXPECT_EQ(transport->read_table(), make_table(20, 5));
  unit->kill_and_wait();
  EXPECT_EQ(show_table(), make_table(20, 5));
}

TEST_F(CanBus, UnitDyingMidTransferKeepsTheOldTable) {
  std::remove(path("store.csv").c_str());
  const TransponderTable old_table = make_table(12, 1);
  TransportConfig c = config();
  c.response_timeout_ms = 1000;
  const std::unique_ptr<Transport> transport = make_socketcan_transport(c);
  transport->start();
  {
    auto unit = start_table_unit("before-die");
    transport->write_table(old_table);
  }
  {
    auto unit = start_table_unit("die", {"--fault", "die-after-table-frames=40"});
    try {
      transport->write_table(make_table(100, 9));
      ADD_FAILURE() << "the write succeeded though the unit died";
    } catch (const TransportError& e) {
      EXPECT_NE(std::string(e.what()).find("no TABLE_ACK within 1000 ms"), std::string::npos)
          << e.what();
    }
    ASSERT_TRUE(unit->wait_exit(5.0));
    EXPECT_EQ(unit->exit_code(), 3) << unit->log();
  }
  EXPECT_EQ(show_table(), old_table);
  auto unit = start_table_unit("after-die");
  EXPECT_EQ(transport->read_table(), old_table);
}

TEST_F(CanBus, SlowAcksWithinAndBeyondTheTimeout) {
  std::remove(path("store.csv").c_str());
  TransportConfig c = config();
  c.response_timeout_ms = 500;
  const std::unique_ptr<Transport> transport = make_socketcan_transport(c);
  transport->start();
  {
    auto unit = start_table_unit("delay-ok", {"--fault", "delay=50"});
    transport->write_table(make_table(40, 0));
  }
  auto unit = start_table_unit("delay-late", {"--fault", "delay=800"});
  try {
    transport->write_table(make_table(5, 3));
    ADD_FAILURE() << "an ack later than the timeout was accepted";
  } catch (const TransportError& e) {
    EXPECT_NE(std::string(e.what()).find("begin: no TABLE_ACK within 500 ms"), std::string::npos)
        << e.what();
  }
  // The late READY and the ABORTED it provoked leave the old table.
  std::this_thread::sleep_for(std::chrono::milliseconds(2000));
  unit->kill_and_wait();
  EXPECT_EQ(show_table(), make_table(40, 0));
}

TEST_F(CanBus, NoUnitOnTheBusTimesOut) {
  TransportConfig c = config();
  c.response_timeout_ms = 200;
  const std::unique_ptr<Transport> transport = make_socketcan_transport(c);
  transport->start();
  try {
    transport->read_table();
    ADD_FAILURE() << "read a table from nobody";
  } catch (const TransportError& e) {
    EXPECT_NE(std::string(e.what()).find("table read: no TABLE_UPLOAD_BEGIN within 200 ms"),
              std::string::npos)
        << e.what();
  }
}

TEST_F(CanBus, MissingInterfaceIsRetriedNotFatal) {
  TransportConfig c = config();
  c.can_interface = "vcan9";
  c.reopen_min_ms = 20;
  const std::unique_ptr<Transport> transport = make_socketcan_transport(c);
  transport->start();
  std::vector<CycleRecord> got;
  pump_for(*transport, got, 0.2);
  const TransportStatus s = transport->status();
  EXPECT_FALSE(s.link_up);
  EXPECT_NE(s.last_error.find("socketcan vcan9: no such interface"), std::string::npos)
      << s.last_error;
  EXPECT_THROW(make_socketcan_transport([] {
                 TransportConfig bad = config();
                 bad.can_base_id = 0x7F0;
                 return bad;
               }()),
               TransportError);
}

}  // namespace
}  // namespace lprcal

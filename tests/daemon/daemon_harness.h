#pragma once
// What the commissioning, fault, abuse and load tests share: lprcald, lpr-unit and the
// lprcal client run as real processes (tests/support/process.h), a config
// written per test, lpr-unit's control socket, and the daemon's status.
// Every wait has a deadline.

#include <gtest/gtest.h>
#include <sched.h>
#include <sys/mount.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "control_server.h"
#include "support/process.h"

namespace lprcal::harness {

using std::chrono::milliseconds;
using std::chrono::seconds;

inline const std::string kBin = LPRCAL_BIN_DIR;

// One line to lpr-unit's control socket, one line back ("" if unreachable).
inline std::string unit_request(const std::string& socket_path, const std::string& line) {
  const int fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_un address{};
  address.sun_family = AF_UNIX;
  std::snprintf(address.sun_path, sizeof address.sun_path, "%s", socket_path.c_str());
  timeval timeout{5, 0};
  setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &timeout, sizeof timeout);
  if (connect(fd, reinterpret_cast<sockaddr*>(&address), sizeof address) != 0) {
    close(fd);
    return "";
  }
  const std::string request = line + "\n";
  [[maybe_unused]] const ssize_t sent = write(fd, request.data(), request.size());
  std::string reply;
  char c = 0;
  while (read(fd, &c, 1) == 1 && c != '\n') {
    reply += c;
  }
  close(fd);
  return reply;
}

// Puts this test process in a mount namespace of its own, once, so a tmpfs
// it mounts is seen only by it and the daemons it starts, and disappears with
// it. "" on success, else why not (not root, no CAP_SYS_ADMIN).
inline std::string private_mount_namespace() {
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

// A tmpfs on `dir` in the private namespace; "" or why not.
inline std::string mount_tmpfs(const std::string& dir, const std::string& options) {
  const std::string reason = private_mount_namespace();
  if (!reason.empty()) {
    return reason;
  }
  if (::mount("tmpfs", dir.c_str(), "tmpfs", 0, options.c_str()) != 0) {
    return "mount -t tmpfs -o " + options + ": " + std::strerror(errno);
  }
  return "";
}

inline std::string remount_tmpfs(const std::string& dir, unsigned long flags,
                                 const std::string& options) {
  if (::mount("tmpfs", dir.c_str(), "tmpfs", MS_REMOUNT | flags, options.c_str()) != 0) {
    return "mount -o remount," + options + ": " + std::strerror(errno);
  }
  return "";
}

// lprcald with `config`, its log to `log`, once it answers `status` on
// `socket` (a failure of the calling test, with the log, if it does not
// within `ready_within`).
inline testing::ChildProcess start_lprcald(const std::string& config, const std::string& log,
                                           const std::string& socket,
                                           milliseconds ready_within = seconds(20)) {
  testing::ChildProcess daemon({kBin + "/lprcald", "--config", config}, log);
  EXPECT_TRUE(testing::wait_until(
      [&] {
        try {
          return control_request(socket, {{"cmd", "status"}}, 500).value("ok", false);
        } catch (const std::exception&) {
          return false;
        }
      },
      ready_within))
      << testing::read_text(log);
  return daemon;
}

// A simulated site, lpr-unit playing its drive over Modbus TCP on loopback,
// and lprcald recording it: the set-up of every test here.
class DaemonHarness : public ::testing::Test {
 protected:
  void SetUp() override {
    const testing::CommandResult sim = testing::run_command(
        {kBin + "/lprcal", "simulate", "--kind", "seed", "--seed", "3", "--out", dir_.file("sim")});
    ASSERT_EQ(sim.exit_code, 0) << sim.err;
    port_ = testing::free_tcp_port();
    socket_ = dir_.file("control.sock");
    database_ = dir_.file("lprcal.db");
    site_file_ = dir_.file("sim/site.toml");
  }

  // The config: Modbus TCP to lpr-unit, fast polls and reconnects, plus
  // `extra` lines appended per section ("control" -> "max_clients = 2").
  void write_config(const std::map<std::string, std::string>& extra = {}) {
    std::map<std::string, std::string> sections = {
        {"bus", "kind = \"modbus-tcp\"\nmodbus_host = \"127.0.0.1\"\nmodbus_port = " +
                    std::to_string(port_) + "\npoll_interval_ms = 2\nresponse_timeout_ms = " +
                    std::to_string(response_timeout_ms_) +
                    "\nreopen_min_ms = 20\nreopen_max_ms = 200\n"},
        {"site", "file = \"" + site_file_ + "\"\n"},
        {"storage", "database = \"" + database_ + "\"\ncommit_interval_ms = 200\n"},
        {"control", "socket = \"" + socket_ + "\"\n"},
        {"recording", "coverage_interval_s = 1\n"},
    };
    for (const auto& [section, lines] : extra) {
      sections[section] += lines + "\n";
    }
    std::string text;
    for (const auto& [section, lines] : sections) {
      text += "[" + section + "]\n" + lines;
    }
    testing::write_text(dir_.file("lprcald.toml"), text);
  }

  std::vector<std::string> unit_argv(const std::string& drive, double speed,
                                     const std::vector<std::string>& extra) const {
    std::vector<std::string> argv = {kBin + "/lpr-unit", "serve",
                                     "--transport",      "modbus-tcp",
                                     "--listen",         "127.0.0.1:" + std::to_string(port_),
                                     "--drive",          drive,
                                     "--speed",          std::to_string(speed),
                                     "--table-store",    dir_.file("unit-table.csv"),
                                     "--control",        dir_.file("unit.sock"),
                                     "--ready-file",     dir_.file("unit.ready")};
    argv.insert(argv.end(), extra.begin(), extra.end());
    return argv;
  }

  testing::ChildProcess start_unit(const std::vector<std::string>& extra = {}, double speed = 50,
                                   const std::string& drive = "") {
    unlink(dir_.file("unit.ready").c_str());
    testing::ChildProcess unit(
        unit_argv(drive.empty() ? dir_.file("sim/drive.csv") : drive, speed, extra),
        dir_.file("unit.log"));
    EXPECT_TRUE(testing::wait_until(
        [&] { return access(dir_.file("unit.ready").c_str(), F_OK) == 0; }, seconds(10)))
        << unit.log();
    return unit;
  }

  testing::ChildProcess start_daemon() {
    return start_lprcald(dir_.file("lprcald.toml"), dir_.file("daemon.log"), socket_);
  }

  testing::CommandResult client(std::vector<std::string> args,
                                milliseconds timeout = seconds(120)) {
    args.insert(args.begin(), kBin + "/lprcal");
    args.push_back("--socket");
    args.push_back(socket_);
    return testing::run_command(args, timeout);
  }

  nlohmann::json status() { return control_request(socket_, {{"cmd", "status"}}, 5000); }

  nlohmann::json unit_status() {
    const std::string reply = unit_request(dir_.file("unit.sock"), "status");
    return reply.empty() ? nlohmann::json::object() : nlohmann::json::parse(reply);
  }
  bool unit_done() { return unit_status().value("playback", "") == "done"; }
  std::uint64_t unit_played() { return unit_status().value("cycles_played", 0ULL); }

  // The recording's drive counters as the daemon reports them (committed).
  std::int64_t recorded_cycles() {
    const nlohmann::json s = status();
    if (!s.contains("recording") || !s["recording"].contains("drive")) {
      return -1;
    }
    return s["recording"]["drive"].value("cycles", std::int64_t{-1});
  }

  std::string daemon_log() const { return testing::read_text(dir_.file("daemon.log")); }

  testing::TempDir dir_{"lprcal-daemon"};
  int port_ = 0;
  std::string socket_;
  std::string database_;
  std::string site_file_;  // the simulated site unless a test says otherwise
  // Short, so the fault tests' silent polls cost little time.
  int response_timeout_ms_ = 100;
};

}  // namespace lprcal::harness

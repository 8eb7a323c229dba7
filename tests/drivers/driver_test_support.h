#pragma once
// Helpers for the driver tests: temporary directories, a simulated drive, the
// real lpr-unit process (started, waited for, talked to, killed), a pty pair
// relay standing in for an RS-485 line, and pumping a transport with a
// deadline. Every wait has a deadline, so a broken build fails, never hangs.

#include <gtest/gtest.h>
#include <sys/types.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <string>
#include <thread>
#include <vector>

#include "lprcal/frames.h"
#include "lprcal/transport.h"

namespace lprcal::drivertest {

using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;

std::string bin_path(const std::string& program);

class TempDir {
 public:
  TempDir();
  ~TempDir();
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::string& path() const { return path_; }
  std::string file(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

std::string read_text(const std::string& path);
void write_text(const std::string& path, const std::string& text);

// `lprcal simulate --kind KIND --seed 1` into `dir`, cut to the cycles
// 1..cycles; returns the path of the cut drive.
std::string simulated_drive(const TempDir& dir, int cycles, const std::string& kind = "loop");

// A finished child: exit code (-signal if killed) and its output.
struct RunResult {
  int exit_code = -1;
  std::string out;
  std::string err;
};
RunResult run_program(const std::vector<std::string>& argv, milliseconds timeout);

// The lpr-unit process. Its stderr goes to a file in the test's directory
// so a failing test can show what the unit said.
class UnitProcess {
 public:
  UnitProcess(const TempDir& dir, std::string name);
  ~UnitProcess();
  UnitProcess(const UnitProcess&) = delete;
  UnitProcess& operator=(const UnitProcess&) = delete;

  // Starts `lpr-unit serve ARGS --ready-file .. --control ..` and waits for
  // the ready file; false (with the unit's stderr in `why()`) if it exits
  // or is not ready within the timeout.
  bool start(const std::vector<std::string>& serve_args, milliseconds timeout = milliseconds(5000));
  const std::string& endpoint() const { return endpoint_; }
  int port() const;
  // One control-socket command; "" on timeout. `table` answers up to an empty line.
  std::string control(const std::string& command, milliseconds timeout = milliseconds(2000)) const;
  // Reads an integer / string field of the `status` JSON line.
  long long status_number(const std::string& key) const;
  std::string status_text(const std::string& key) const;

  // SIGTERM (then SIGKILL after the timeout); returns the exit code.
  int terminate(milliseconds timeout = milliseconds(3000));
  void kill_hard();  // SIGKILL, as a power loss
  // Waits for the process to end by itself; exit code, or -1000 on timeout.
  int wait_exit(milliseconds timeout);
  bool running() const { return pid_ > 0; }
  std::string stderr_text() const;
  std::string why() const { return "lpr-unit said:\n" + stderr_text(); }

 private:
  const TempDir& dir_;
  std::string name_;
  pid_t pid_ = -1;
  std::string endpoint_;
};

// Two pseudo-terminals joined by a relay thread, a null-modem cable: the
// unit opens one slave path, the transport the other. The test keeps both
// slaves open in raw mode, so the lines stay up whoever closes and libmodbus
// restores raw settings when it closes.
class PtyLink {
 public:
  PtyLink();
  ~PtyLink();
  PtyLink(const PtyLink&) = delete;
  PtyLink& operator=(const PtyLink&) = delete;
  bool ok() const { return error_.empty(); }
  const std::string& error() const { return error_; }
  const std::string& unit_side() const { return slave_[0]; }
  const std::string& client_side() const { return slave_[1]; }

 private:
  void relay();
  int master_[2] = {-1, -1};
  int slave_fd_[2] = {-1, -1};
  std::string slave_[2];
  int stop_fd_ = -1;
  std::string error_;
  std::thread thread_;
};

// Calls service() whenever the event fd says so (or every 20 ms) and
// appends to `got` until `done()` or the deadline; true if done.
bool pump_until(Transport& transport, std::vector<CycleRecord>& got,
                const std::function<bool()>& done, milliseconds timeout);

// Cycle counters and ranges equal, in order (receive times are not compared).
::testing::AssertionResult same_cycles(const std::vector<CycleRecord>& expected,
                                       const std::vector<CycleRecord>& got);

TransportConfig tcp_config(int port);
TransportConfig rtu_config(const std::string& device);

// A valid table of `n` entries (ids 10, 20, ...), values varied by `salt`.
TransponderTable sample_table(std::size_t n, int salt);

}  // namespace lprcal::drivertest

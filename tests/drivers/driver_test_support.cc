#include "driver_test_support.h"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <stdlib.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

extern char** environ;

namespace lprcal::drivertest {
namespace {

std::string errno_text() {
  return std::strerror(errno);
}

int decode_wait_status(int status) {
  if (WIFEXITED(status)) {
    return WEXITSTATUS(status);
  }
  if (WIFSIGNALED(status)) {
    return -WTERMSIG(status);
  }
  return -999;
}

// posix_spawn, not fork: the test process has transport threads running.
pid_t spawn(const std::vector<std::string>& argv, const std::string& out_path,
            const std::string& err_path) {
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 0, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_addopen(&actions, 1, out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC,
                                   0644);
  posix_spawn_file_actions_addopen(&actions, 2, err_path.c_str(), O_WRONLY | O_CREAT | O_APPEND,
                                   0644);
  std::vector<char*> args;
  for (const std::string& a : argv) {
    args.push_back(const_cast<char*>(a.c_str()));
  }
  args.push_back(nullptr);
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, args[0], &actions, nullptr, args.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  if (rc != 0) {
    throw std::runtime_error("posix_spawn " + argv[0] + ": " + std::strerror(rc));
  }
  return pid;
}

// Waits up to `timeout` for `pid`; the exit code, or -1000 if still running.
int wait_pid(pid_t pid, milliseconds timeout) {
  const Clock::time_point deadline = Clock::now() + timeout;
  for (;;) {
    int status = 0;
    const pid_t rc = ::waitpid(pid, &status, WNOHANG);
    if (rc == pid) {
      return decode_wait_status(status);
    }
    if (rc < 0) {
      return -998;
    }
    if (Clock::now() >= deadline) {
      return -1000;
    }
    std::this_thread::sleep_for(milliseconds(2));
  }
}

std::string status_field(const std::string& json, const std::string& key) {
  const std::string needle = "\"" + key + "\":";
  const std::size_t at = json.find(needle);
  if (at == std::string::npos) {
    return "";
  }
  std::size_t begin = at + needle.size();
  std::size_t end = begin;
  if (begin < json.size() && json[begin] == '"') {
    ++begin;
    end = json.find('"', begin);
  } else {
    end = json.find_first_of(",}", begin);
  }
  return json.substr(begin, end - begin);
}

}  // namespace

std::string bin_path(const std::string& program) {
  return std::string(LPRCAL_BIN_DIR) + "/" + program;
}

TempDir::TempDir() {
  std::string pattern = (std::filesystem::temp_directory_path() / "lprcal-drv-XXXXXX").string();
  if (::mkdtemp(pattern.data()) == nullptr) {
    throw std::runtime_error("mkdtemp: " + errno_text());
  }
  path_ = pattern;
}

TempDir::~TempDir() {
  std::error_code ignored;
  std::filesystem::remove_all(path_, ignored);
}

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

void write_text(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
}

std::string simulated_drive(const TempDir& dir, int cycles, const std::string& kind) {
  const std::string sim_dir = dir.file("sim-" + kind);
  const RunResult sim =
      run_program({bin_path("lprcal"), "simulate", "--kind", kind, "--seed", "1", "--out", sim_dir},
                  milliseconds(20000));
  if (sim.exit_code != 0) {
    throw std::runtime_error("lprcal simulate failed: " + sim.err);
  }
  // The simulator writes `cycle` first; keep the header and cycles 1..N.
  std::istringstream in(read_text(sim_dir + "/drive.csv"));
  std::string line;
  std::string out;
  bool header = true;
  while (std::getline(in, line)) {
    if (header) {
      out += line + "\n";
      header = false;
      continue;
    }
    if (std::stoll(line.substr(0, line.find(','))) <= cycles) {
      out += line + "\n";
    }
  }
  const std::string path = dir.file(kind + "-" + std::to_string(cycles) + ".csv");
  write_text(path, out);
  return path;
}

RunResult run_program(const std::vector<std::string>& argv, milliseconds timeout) {
  const TempDir scratch;
  RunResult result;
  const pid_t pid = spawn(argv, scratch.file("out"), scratch.file("err"));
  result.exit_code = wait_pid(pid, timeout);
  if (result.exit_code == -1000) {
    ::kill(pid, SIGKILL);
    wait_pid(pid, milliseconds(2000));
  }
  result.out = read_text(scratch.file("out"));
  result.err = read_text(scratch.file("err"));
  return result;
}

UnitProcess::UnitProcess(const TempDir& dir, std::string name)
    : dir_(dir), name_(std::move(name)) {}

UnitProcess::~UnitProcess() {
  if (pid_ > 0) {
    kill_hard();
  }
}

bool UnitProcess::start(const std::vector<std::string>& serve_args, milliseconds timeout) {
  const std::string ready = dir_.file(name_ + ".ready");
  std::filesystem::remove(ready);
  std::vector<std::string> argv = {bin_path("lpr-unit"), "serve"};
  argv.insert(argv.end(), serve_args.begin(), serve_args.end());
  argv.insert(argv.end(), {"--ready-file", ready, "--control", dir_.file(name_ + ".control")});
  pid_ = spawn(argv, "/dev/null", dir_.file(name_ + ".stderr"));
  const Clock::time_point deadline = Clock::now() + timeout;
  while (Clock::now() < deadline) {
    if (std::filesystem::exists(ready)) {
      const std::string text = read_text(ready);
      const std::size_t at = text.find("endpoint=");
      endpoint_ = text.substr(at + 9, text.find('\n', at) - at - 9);
      return true;
    }
    int status = 0;
    if (::waitpid(pid_, &status, WNOHANG) == pid_) {
      pid_ = -1;
      return false;
    }
    std::this_thread::sleep_for(milliseconds(2));
  }
  return false;
}

int UnitProcess::port() const {
  return std::stoi(endpoint_.substr(endpoint_.rfind(':') + 1));
}

std::string UnitProcess::control(const std::string& command, milliseconds timeout) const {
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  const std::string path = dir_.file(name_ + ".control");
  std::strncpy(addr.sun_path, path.c_str(), sizeof(addr.sun_path) - 1);
  std::string reply;
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0) {
    const std::string line = command + "\n";
    ::send(fd, line.data(), line.size(), MSG_NOSIGNAL);
    const bool multi_line = command == "table";
    const Clock::time_point deadline = Clock::now() + timeout;
    while (Clock::now() < deadline) {
      const bool complete = multi_line ? reply.find("\n\n") != std::string::npos
                                       : reply.find('\n') != std::string::npos;
      if (complete) {
        break;
      }
      pollfd p{fd, POLLIN, 0};
      if (::poll(&p, 1, 20) > 0) {
        char chunk[4096];
        const ssize_t n = ::recv(fd, chunk, sizeof(chunk), 0);
        if (n <= 0) {
          break;
        }
        reply.append(chunk, static_cast<std::size_t>(n));
      }
    }
  }
  ::close(fd);
  return reply;
}

long long UnitProcess::status_number(const std::string& key) const {
  const std::string value = status_field(control("status"), key);
  return value.empty() ? -1 : std::stoll(value);
}

std::string UnitProcess::status_text(const std::string& key) const {
  return status_field(control("status"), key);
}

int UnitProcess::terminate(milliseconds timeout) {
  if (pid_ <= 0) {
    return -997;
  }
  ::kill(pid_, SIGTERM);
  int code = wait_pid(pid_, timeout);
  if (code == -1000) {
    ::kill(pid_, SIGKILL);
    code = wait_pid(pid_, milliseconds(2000));
  }
  pid_ = -1;
  return code;
}

void UnitProcess::kill_hard() {
  if (pid_ > 0) {
    ::kill(pid_, SIGKILL);
    wait_pid(pid_, milliseconds(2000));
    pid_ = -1;
  }
}

int UnitProcess::wait_exit(milliseconds timeout) {
  if (pid_ <= 0) {
    return -997;
  }
  const int code = wait_pid(pid_, timeout);
  if (code != -1000) {
    pid_ = -1;
  }
  return code;
}

std::string UnitProcess::stderr_text() const {
  return read_text(dir_.file(name_ + ".stderr"));
}

PtyLink::PtyLink() {
  for (int i = 0; i < 2; ++i) {
    master_[i] = ::posix_openpt(O_RDWR | O_NOCTTY | O_CLOEXEC);
    char name[128] = "";
    if (master_[i] < 0 || ::grantpt(master_[i]) != 0 || ::unlockpt(master_[i]) != 0 ||
        ::ptsname_r(master_[i], name, sizeof(name)) != 0) {
      error_ = "pseudo-terminal: " + errno_text();
      return;
    }
    slave_[i] = name;
    slave_fd_[i] = ::open(name, O_RDWR | O_NOCTTY | O_CLOEXEC);
    termios tios{};
    if (slave_fd_[i] < 0 || ::tcgetattr(slave_fd_[i], &tios) != 0) {
      error_ = std::string("open ") + name + ": " + errno_text();
      return;
    }
    ::cfmakeraw(&tios);
    ::tcsetattr(slave_fd_[i], TCSANOW, &tios);
  }
  stop_fd_ = ::eventfd(0, EFD_CLOEXEC);
  thread_ = std::thread([this] { relay(); });
}

PtyLink::~PtyLink() {
  if (thread_.joinable()) {
    const std::uint64_t one = 1;
    [[maybe_unused]] const ssize_t n = ::write(stop_fd_, &one, sizeof(one));
    thread_.join();
  }
  for (const int fd : {master_[0], master_[1], slave_fd_[0], slave_fd_[1], stop_fd_}) {
    if (fd >= 0) {
      ::close(fd);
    }
  }
}

void PtyLink::relay() {
  for (;;) {
    pollfd fds[3] = {{stop_fd_, POLLIN, 0}, {master_[0], POLLIN, 0}, {master_[1], POLLIN, 0}};
    if (::poll(fds, 3, 100) < 0 && errno != EINTR) {
      return;
    }
    if (fds[0].revents != 0) {
      return;
    }
    for (int i = 0; i < 2; ++i) {
      if ((fds[1 + i].revents & POLLIN) == 0) {
        continue;
      }
      char buffer[4096];
      const ssize_t n = ::read(master_[i], buffer, sizeof(buffer));
      for (ssize_t sent = 0; n > 0 && sent < n;) {
        const ssize_t w =
            ::write(master_[1 - i], buffer + sent, static_cast<std::size_t>(n - sent));
        if (w <= 0) {
          break;
        }
        sent += w;
      }
    }
  }
}

bool pump_until(Transport& transport, std::vector<CycleRecord>& got,
                const std::function<bool()>& done, milliseconds timeout) {
  const Clock::time_point deadline = Clock::now() + timeout;
  for (;;) {
    transport.service(got);
    if (done()) {
      return true;
    }
    if (Clock::now() >= deadline) {
      return false;
    }
    pollfd p{transport.event_fd(), POLLIN, 0};
    ::poll(&p, 1, 20);
  }
}

::testing::AssertionResult same_cycles(const std::vector<CycleRecord>& expected,
                                       const std::vector<CycleRecord>& got) {
  if (expected.size() != got.size()) {
    // Name the first few missing counters: a stall shows as a run, a bug
    // as a pattern.
    std::string missing;
    std::size_t j = 0;
    int shown = 0;
    for (const CycleRecord& c : expected) {
      while (j < got.size() && got[j].cycle < c.cycle) {
        ++j;
      }
      if ((j == got.size() || got[j].cycle != c.cycle) && shown++ < 12) {
        missing += ' ';
        missing += std::to_string(c.cycle);
      }
    }
    return ::testing::AssertionFailure() << "expected " << expected.size() << " cycles, got "
                                         << got.size() << "; missing:" << missing;
  }
  for (std::size_t i = 0; i < expected.size(); ++i) {
    if (expected[i].cycle != got[i].cycle) {
      return ::testing::AssertionFailure() << "cycle #" << i << ": expected counter "
                                           << expected[i].cycle << ", got " << got[i].cycle;
    }
    if (expected[i].ranges != got[i].ranges) {
      return ::testing::AssertionFailure()
             << "cycle " << expected[i].cycle << ": ranges differ (" << expected[i].ranges.size()
             << " expected, " << got[i].ranges.size() << " got)";
    }
  }
  return ::testing::AssertionSuccess();
}

TransportConfig tcp_config(int port) {
  TransportConfig config;
  config.kind = "modbus-tcp";
  config.source = "test";
  config.modbus_host = "127.0.0.1";
  config.modbus_port = port;
  config.poll_interval_ms = 4;
  config.response_timeout_ms = 200;
  config.reopen_min_ms = 20;
  config.reopen_max_ms = 200;
  return config;
}

TransportConfig rtu_config(const std::string& device) {
  TransportConfig config = tcp_config(502);
  config.kind = "modbus-rtu";
  config.serial_device = device;
  return config;
}

TransponderTable sample_table(std::size_t n, int salt) {
  TransponderTable table(n);
  for (std::size_t i = 0; i < n; ++i) {
    const int k = static_cast<int>(i);
    table[i].transponder = static_cast<std::uint16_t>(10 * (i + 1));
    table[i].x_mm = 1000 * k - 250000 + salt;
    table[i].y_mm = -731 * k + 17 * salt;
    table[i].height_mm = 11000 + k - salt;
  }
  return table;
}

}  // namespace lprcal::drivertest

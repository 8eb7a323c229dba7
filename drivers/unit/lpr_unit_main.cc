// lpr-unit: a virtual LPR measuring unit. It plays a drive onto a bus (Modbus
// TCP, Modbus RTU or SocketCAN) at the drive's pace, answers table writes
// and reads as a real unit does (docs/protocol.md), keeps its table across
// restarts, and injects faults on request, so lprcal can be tested end to end
// without hardware.
//
//   lpr-unit serve --transport KIND --drive D.csv --table-store FILE [...]
//   lpr-unit show-table --table-store FILE
//   lpr-unit status --control SOCKET        (a serving unit's state, one JSON line)
//   lpr-unit fault --control SOCKET SPEC    (set a fault on a serving unit)
//
// Exit status: 0 done (or stopped by SIGTERM/SIGINT), 1 runtime failure,
// 2 bad input (one line naming file, line and field), 3 a die-after fault.

#include <poll.h>
#include <signal.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <map>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "fault_plan.h"
#include "lprcal/drive_cycles.h"
#include "lprcal/error.h"
#include "lprcal/io.h"
#include "unit_server.h"
#include "unit_table.h"

namespace {

constexpr int kExitOk = 0;
constexpr int kExitFailure = 1;
constexpr int kExitBadInput = 2;

// The Modbus input block carries at most this many ranges per cycle.
constexpr int kModbusMaxRanges = 16;

using Clock = std::chrono::steady_clock;

void log_line(const std::string& text) {
  std::fprintf(stderr, "lpr-unit: %s\n", text.c_str());
}

std::string errno_text(int error) {
  const char* name = strerrorname_np(error);
  return std::string(std::strerror(error)) + " (" +
         (name != nullptr ? std::string(name) : "errno " + std::to_string(error)) + ")";
}

std::string hex32(std::uint32_t value) {
  char buffer[16];
  std::snprintf(buffer, sizeof(buffer), "0x%08X", value);
  return buffer;
}

struct ServeArguments {
  std::string transport;
  std::string listen = "127.0.0.1:1502";
  std::string device;
  int baud = 19200;
  std::string parity = "E";
  std::string interface = "vcan0";
  std::string base_id = "0x300";
  int unit_id = 1;
  int modbus_history = 512;
  std::string drive;
  double speed = 1.0;
  int cycle_period_ms = 100;
  bool wait_for_client = false;
  double linger_s = -1.0;  // < 0: until a signal
  std::string table_store;
  std::vector<std::string> faults;
  std::string control;
  std::string ready_file;
};

// What the player has done, for the control socket's `status`.
struct PlayState {
  std::atomic<std::uint64_t> played{0};
  std::atomic<std::uint64_t> ranges{0};
  std::atomic<std::uint64_t> dropped{0};
  std::atomic<int> phase{0};  // 0 waiting for a client, 1 playing, 2 done
  std::uint64_t total = 0;
};

class BadArgument : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// "HOST:PORT" or "[V6]:PORT"; port 0 lets the kernel choose (see the ready file).
void parse_listen(const std::string& text, std::string& host, int& port) {
  const std::size_t colon = text.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == text.size()) {
    throw BadArgument("--listen: expected HOST:PORT, got '" + text + "'");
  }
  host = text.substr(0, colon);
  if (host.size() > 2 && host.front() == '[' && host.back() == ']') {
    host = host.substr(1, host.size() - 2);
  }
  const std::string digits = text.substr(colon + 1);
  char* end = nullptr;
  const long value = std::strtol(digits.c_str(), &end, 10);
  if (end != digits.c_str() + digits.size() || value < 0 || value > 65535) {
    throw BadArgument("--listen: port must be 0 to 65535, got '" + digits + "'");
  }
  port = static_cast<int>(value);
}

std::uint32_t parse_base_id(const std::string& text) {
  char* end = nullptr;
  const unsigned long value = std::strtoul(text.c_str(), &end, 0);
  // B+0x1F must stay an 11-bit identifier.
  if (text.empty() || end != text.c_str() + text.size() || value + 0x1F > 0x7FF) {
    throw BadArgument("--base-id: must be 0 to 0x7E0 (decimal or 0x hex), got '" + text + "'");
  }
  return static_cast<std::uint32_t>(value);
}

// A Modbus input block holds 16 ranges; name the drive row that overflows it.
void check_modbus_cycles(const lprcal::Drive& drive) {
  std::map<std::int64_t, int> per_cycle;
  for (const lprcal::RangeMeasurement& m : drive.ranges) {
    if (++per_cycle[m.cycle] > kModbusMaxRanges) {
      throw lprcal::InputError(drive.source, m.source_line, "cycle",
                               "cycle " + std::to_string(m.cycle) + " has more than " +
                                   std::to_string(kModbusMaxRanges) +
                                   " ranges, the most one Modbus input block carries");
    }
  }
}

// Waits up to `timeout` (forever if nullopt) for SIGTERM/SIGINT, which every
// thread blocks; true if one came.
bool wait_for_signal(const sigset_t& set, std::optional<Clock::duration> timeout) {
  for (;;) {
    int rc = 0;
    if (!timeout) {
      rc = sigwaitinfo(&set, nullptr);
    } else {
      const auto ns = std::chrono::duration_cast<std::chrono::nanoseconds>(*timeout).count();
      if (ns <= 0) {
        timespec zero{};
        rc = sigtimedwait(&set, nullptr, &zero);
      } else {
        timespec ts{};
        ts.tv_sec = static_cast<time_t>(ns / 1000000000);
        ts.tv_nsec = static_cast<long>(ns % 1000000000);
        rc = sigtimedwait(&set, nullptr, &ts);
      }
    }
    if (rc > 0) {
      return true;
    }
    if (errno == EAGAIN) {
      return false;
    }
    // EINTR (a signal outside the set): wait again; the remaining time is
    // not tracked, a late wake-up only delays by the period.
  }
}

// The control socket: newline commands, one answer each.
class ControlServer {
 public:
  ControlServer(std::string path, lprcal::FaultPlan& faults, lprcal::UnitTable& table,
                const PlayState& play, const lprcal::UnitServer& server)
      : path_(std::move(path)), faults_(faults), table_(table), play_(play), server_(server) {}

  ~ControlServer() { stop(); }

  void start() {
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    if (path_.size() >= sizeof(addr.sun_path)) {
      throw BadArgument("--control: socket path longer than " +
                        std::to_string(sizeof(addr.sun_path) - 1) + " bytes: '" + path_ + "'");
    }
    std::memcpy(addr.sun_path, path_.c_str(), path_.size() + 1);
    // A socket left by an earlier unit that was killed is ours to replace.
    struct stat st {};
    if (::lstat(path_.c_str(), &st) == 0 && S_ISSOCK(st.st_mode)) {
      ::unlink(path_.c_str());
    }
    listen_fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (listen_fd_ < 0 ||
        ::bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 ||
        ::listen(listen_fd_, 4) != 0) {
      throw std::runtime_error("control socket '" + path_ + "': " + errno_text(errno));
    }
    stop_fd_ = ::eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
    if (stop_fd_ < 0) {
      throw std::runtime_error("control socket: eventfd: " + errno_text(errno));
    }
    thread_ = std::thread([this] { serve(); });
  }

  void stop() {
    if (thread_.joinable()) {
      const std::uint64_t one = 1;
      [[maybe_unused]] const ssize_t n = ::write(stop_fd_, &one, sizeof(one));
      thread_.join();
    }
    for (const auto& [fd, buffer] : clients_) {
      ::close(fd);
    }
    clients_.clear();
    if (listen_fd_ >= 0) {
      ::close(listen_fd_);
      ::unlink(path_.c_str());
      listen_fd_ = -1;
    }
    if (stop_fd_ >= 0) {
      ::close(stop_fd_);
      stop_fd_ = -1;
    }
  }

 private:
  void serve() {
    for (;;) {
      std::vector<pollfd> fds = {{stop_fd_, POLLIN, 0}, {listen_fd_, POLLIN, 0}};
      for (const auto& [fd, buffer] : clients_) {
        fds.push_back({fd, POLLIN, 0});
      }
      if (::poll(fds.data(), fds.size(), -1) < 0) {
        if (errno == EINTR) {
          continue;
        }
        return;
      }
      if (fds[0].revents != 0) {
        return;
      }
      if (fds[1].revents != 0) {
        const int fd = ::accept4(listen_fd_, nullptr, nullptr, SOCK_CLOEXEC);
        if (fd >= 0) {
          clients_[fd] = "";
        }
      }
      for (std::size_t i = 2; i < fds.size(); ++i) {
        if (fds[i].revents != 0 && !read_client(fds[i].fd)) {
          ::close(fds[i].fd);
          clients_.erase(fds[i].fd);
        }
      }
    }
  }

  bool read_client(int fd) {
    char chunk[4096];
    const ssize_t n = ::recv(fd, chunk, sizeof(chunk), 0);
    if (n <= 0) {
      return false;
    }
    std::string& buffer = clients_[fd];
    buffer.append(chunk, static_cast<std::size_t>(n));
    std::size_t newline = 0;
    while ((newline = buffer.find('\n')) != std::string::npos) {
      std::string line = buffer.substr(0, newline);
      buffer.erase(0, newline + 1);
      if (!line.empty() && line.back() == '\r') {
        line.pop_back();
      }
      const std::string reply = handle(line);
      if (::send(fd, reply.data(), reply.size(), MSG_NOSIGNAL) < 0) {
        return false;
      }
    }
    return buffer.size() < 65536;  // a client that never sends a newline is cut off
  }

  std::string handle(const std::string& line) {
    if (line.rfind("fault ", 0) == 0) {
      try {
        faults_.apply(line.substr(6));
        log_line("fault set by the control socket: " + line.substr(6));
        return "ok\n";
      } catch (const std::invalid_argument& e) {
        return std::string("error: ") + e.what() + "\n";
      }
    }
    if (line == "status") {
      static const char* const phases[] = {"waiting", "playing", "done"};
      const lprcal::TransponderTable active = table_.active();
      return "{\"cycles_total\":" + std::to_string(play_.total) +
             ",\"cycles_played\":" + std::to_string(play_.played.load()) +
             ",\"cycles_dropped\":" + std::to_string(play_.dropped.load()) +
             ",\"ranges_played\":" + std::to_string(play_.ranges.load()) +
             ",\"faults_fired\":" + std::to_string(faults_.fired()) + ",\"playback\":\"" +
             phases[play_.phase.load()] +
             "\",\"client_present\":" + (server_.client_present() ? "true" : "false") +
             ",\"table_count\":" + std::to_string(active.size()) + ",\"table_crc\":\"" +
             hex32(table_.active_crc()) + "\"}\n";
    }
    if (line == "table") {
      // Several lines; the empty line says where the table ends.
      return lprcal::format_table_store(table_.active()) + "\n";
    }
    return "error: unknown command '" + line.substr(0, 40) +
           "' (known: fault SPEC, status, table)\n";
  }

  std::string path_;
  lprcal::FaultPlan& faults_;
  lprcal::UnitTable& table_;
  const PlayState& play_;
  const lprcal::UnitServer& server_;
  int listen_fd_ = -1;
  int stop_fd_ = -1;
  std::map<int, std::string> clients_;  // fd -> bytes after the last newline
  std::thread thread_;
};

std::unique_ptr<lprcal::UnitServer> make_server(const ServeArguments& args,
                                                const lprcal::UnitServerOptions& options,
                                                lprcal::UnitTable& table,
                                                lprcal::FaultPlan& faults) {
  if (args.transport == "socketcan") {
#ifdef LPRCAL_HAVE_SOCKETCAN
    return lprcal::make_can_unit_server(options, table, faults);
#endif
  } else {
#ifdef LPRCAL_HAVE_MODBUS
    return lprcal::make_modbus_unit_server(options, table, faults);
#endif
  }
  (void)options;
  (void)table;
  (void)faults;
  throw BadArgument("--transport: '" + args.transport + "' is not built into this lpr-unit");
}

int run_serve(const ServeArguments& args) {
  // Bad input first, before anything opens a socket.
  lprcal::FaultPlan faults;
  for (const std::string& spec : args.faults) {
    try {
      faults.apply(spec);
    } catch (const std::invalid_argument& e) {
      throw BadArgument(std::string("--fault: ") + e.what());
    }
  }
  lprcal::UnitServerOptions options;
  options.kind = args.transport;
  options.modbus_unit_id = args.unit_id;
  options.modbus_history = args.modbus_history;
  options.serial_baud = args.baud;
  options.serial_parity = args.parity.at(0);
  options.can_interface = args.interface;
  options.can_base_id = parse_base_id(args.base_id);
  if (args.transport == "modbus-tcp") {
    parse_listen(args.listen, options.listen_host, options.listen_port);
  }
  if (args.transport == "modbus-rtu") {
    if (args.device.empty()) {
      throw BadArgument("--device: modbus-rtu needs the serial device");
    }
    options.serial_device = args.device;
  }

  const lprcal::Drive drive = lprcal::read_drive_csv(args.drive);
  if (args.transport != "socketcan") {
    check_modbus_cycles(drive);
  }
  const std::vector<lprcal::CycleRecord> cycles = lprcal::cycles_from_drive(drive);
  lprcal::UnitTable table(args.table_store);

  // Every thread inherits the blocked set, so the signals queue for the
  // player's sigtimedwait instead of killing the process mid-write.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  ::signal(SIGPIPE, SIG_IGN);

  std::unique_ptr<lprcal::UnitServer> server = make_server(args, options, table, faults);
  server->start();

  PlayState play;
  play.total = cycles.size();
  std::unique_ptr<ControlServer> control;
  if (!args.control.empty()) {
    control = std::make_unique<ControlServer>(args.control, faults, table, play, *server);
    control->start();
  }
  const std::string endpoint = server->endpoint();
  log_line("serving " + args.transport + (endpoint.empty() ? "" : " on " + endpoint) + ", " +
           std::to_string(cycles.size()) + " cycles to play; table of " +
           std::to_string(table.active().size()) + " entries, CRC " + hex32(table.active_crc()));
  if (!args.ready_file.empty()) {
    lprcal::write_file_atomic(args.ready_file, "pid=" + std::to_string(::getpid()) +
                                                   "\ntransport=" + args.transport +
                                                   "\nendpoint=" + endpoint + "\n");
  }

  bool stopped = false;
  if (args.wait_for_client) {
    while (!server->client_present() && !stopped) {
      stopped = wait_for_signal(signals, std::chrono::milliseconds(5));
    }
  }
  play.phase = 1;

  const Clock::time_point t0 = Clock::now();
  const bool timed = drive.has_time;
  const double first_time = cycles.empty() ? 0.0 : cycles.front().rx_monotonic_s;
  for (std::size_t i = 0; i < cycles.size() && !stopped; ++i) {
    if (args.speed > 0.0) {
      const double offset_s = timed ? cycles[i].rx_monotonic_s - first_time
                                    : static_cast<double>(i) * args.cycle_period_ms / 1000.0;
      const Clock::time_point due = t0 + std::chrono::duration_cast<Clock::duration>(
                                             std::chrono::duration<double>(offset_s / args.speed));
      stopped = wait_for_signal(signals, due - Clock::now());
      if (stopped) {
        break;
      }
    }
    if (faults.drop_cycle()) {
      ++play.dropped;
      log_line("fault: dropped cycle " + std::to_string(cycles[i].cycle) + " (drop-cycles)");
      continue;
    }
    server->publish(cycles[i]);
    ++play.played;
    play.ranges += cycles[i].ranges.size();
  }
  const double seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  play.phase = 2;
  char summary[160];
  std::snprintf(summary, sizeof(summary), "%s %llu cycles (%llu ranges) in %.1f s",
                stopped ? "stopped by a signal after" : "played",
                static_cast<unsigned long long>(play.played.load()),
                static_cast<unsigned long long>(play.ranges.load()), seconds);
  log_line(std::string(summary) +
           (play.dropped > 0 ? ", dropped " + std::to_string(play.dropped.load()) : ""));

  if (!stopped) {
    std::optional<Clock::duration> linger;
    if (args.linger_s >= 0.0) {
      linger =
          std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(args.linger_s));
    }
    wait_for_signal(signals, linger);
  }
  if (control) {
    control->stop();
  }
  server->stop();
  log_line("stopped; table of " + std::to_string(table.active().size()) + " entries, CRC " +
           hex32(table.active_crc()));
  return kExitOk;
}

// `lpr-unit status|fault --control PATH`: one command to a serving unit's
// control socket, its answer on stdout. Exit 1 if the unit cannot be reached
// or answers with an error.
int run_control(const std::string& path, const std::string& command) {
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  if (path.size() >= sizeof(addr.sun_path)) {
    throw BadArgument("--control: socket path too long: '" + path + "'");
  }
  std::memcpy(addr.sun_path, path.c_str(), path.size() + 1);
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0 || ::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) {
    const int error = errno;
    if (fd >= 0) {
      ::close(fd);
    }
    throw std::runtime_error("control socket '" + path + "': " + errno_text(error));
  }
  const std::string line = command + "\n";
  std::string reply;
  if (::send(fd, line.data(), line.size(), MSG_NOSIGNAL) == static_cast<ssize_t>(line.size())) {
    const Clock::time_point deadline = Clock::now() + std::chrono::seconds(5);
    while (reply.find('\n') == std::string::npos && Clock::now() < deadline) {
      pollfd p{fd, POLLIN, 0};
      if (::poll(&p, 1, 100) <= 0) {
        continue;
      }
      char chunk[4096];
      const ssize_t n = ::recv(fd, chunk, sizeof(chunk), 0);
      if (n <= 0) {
        break;
      }
      reply.append(chunk, static_cast<std::size_t>(n));
    }
  }
  ::close(fd);
  if (reply.find('\n') == std::string::npos) {
    throw std::runtime_error("control socket '" + path + "': no answer to '" + command + "'");
  }
  if (reply.rfind("error: ", 0) == 0) {
    std::fprintf(stderr, "lpr-unit: %s", reply.c_str() + 7);
    return kExitFailure;
  }
  std::fputs(reply.c_str(), stdout);
  return kExitOk;
}

int run_show_table(const std::string& store) {
  const lprcal::UnitTable table(store);
  std::fputs(lprcal::format_table_store(table.active()).c_str(), stdout);
  return kExitOk;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"lpr-unit: a virtual LPR measuring unit for testing lprcal"};
  app.set_version_flag("--version", std::string("lpr-unit ") + LPRCAL_VERSION);
  app.require_subcommand(1);

  ServeArguments args;
  CLI::App* serve = app.add_subcommand(
      "serve",
      "Play a drive onto a bus and answer table writes. Control socket commands, one per line: "
      "'fault SPEC' (answers ok or error: ...), 'status' (one JSON line), 'table' (the table "
      "CSV, ended by an empty line)");
  serve->add_option("--transport", args.transport, "modbus-tcp, modbus-rtu or socketcan")
      ->required()
      ->check(CLI::IsMember({"modbus-tcp", "modbus-rtu", "socketcan"}));
  serve->add_option("--listen", args.listen, "modbus-tcp: HOST:PORT (port 0: any free port)");
  serve->add_option("--device", args.device, "modbus-rtu: the serial device (or pty)");
  serve->add_option("--baud", args.baud, "modbus-rtu: baud rate")->check(CLI::PositiveNumber);
  serve->add_option("--parity", args.parity, "modbus-rtu: N, E or O")
      ->check(CLI::IsMember({"N", "E", "O"}));
  serve->add_option("--interface", args.interface, "socketcan: the CAN interface");
  serve->add_option("--base-id", args.base_id, "socketcan: base identifier (0x300)");
  serve->add_option("--unit-id", args.unit_id, "Modbus unit id")->check(CLI::Range(1, 247));
  serve
      ->add_option("--modbus-history", args.modbus_history,
                   "Modbus: past cycles kept for a late poll (0: none, as an older unit)")
      ->check(CLI::Range(0, 512));
  serve->add_option("--drive", args.drive, "The drive CSV to play (docs/formats.md)")->required();
  serve->add_option("--speed", args.speed, "Playback speed, x real time (0: as fast as possible)")
      ->check(CLI::NonNegativeNumber);
  serve
      ->add_option("--cycle-period-ms", args.cycle_period_ms,
                   "Cycle period when the drive has no times")
      ->check(CLI::Range(1, 60000));
  serve->add_flag("--wait-for-client", args.wait_for_client,
                  "Start playback when a client is there");
  serve->add_option("--linger-s", args.linger_s, "Exit this long after the last cycle")
      ->check(CLI::NonNegativeNumber);
  serve->add_option("--table-store", args.table_store, "File that holds the unit's table")
      ->required();
  serve->add_option("--fault", args.faults, "Fault to inject (repeatable), e.g. drop-cycles=0.1");
  serve->add_option("--control", args.control, "Unix socket for commands while serving");
  serve->add_option("--ready-file", args.ready_file,
                    "Written once serving: pid, transport, endpoint");

  std::string show_store;
  CLI::App* show = app.add_subcommand("show-table", "Print the table a unit holds, as CSV");
  show->add_option("--table-store", show_store, "The unit's table store")->required();

  std::string control_path;
  CLI::App* status = app.add_subcommand("status", "Print a serving unit's state (one JSON line)");
  status->add_option("--control", control_path, "The unit's control socket")->required();
  std::string fault_spec;
  CLI::App* fault = app.add_subcommand("fault", "Set a fault on a serving unit");
  fault->add_option("--control", control_path, "The unit's control socket")->required();
  fault->add_option("spec", fault_spec, "The fault, as for --fault")->required();

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::fprintf(stderr, "lpr-unit: command line: %s\n", e.what());
    return kExitBadInput;
  }

  try {
    if (*serve) {
      return run_serve(args);
    }
    if (*show) {
      return run_show_table(show_store);
    }
    if (*status) {
      return run_control(control_path, "status");
    }
    if (*fault) {
      return run_control(control_path, "fault " + fault_spec);
    }
  } catch (const lprcal::InputError& e) {
    log_line(e.what());
    return kExitBadInput;
  } catch (const BadArgument& e) {
    log_line(e.what());
    return kExitBadInput;
  } catch (const std::exception& e) {
    log_line(e.what());
    return kExitFailure;
  }
  return kExitBadInput;
}

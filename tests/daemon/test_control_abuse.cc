// The control socket under abuse (docs/control.md, "Limits"; docs/reliability.md):
// oversized requests, floods of clients and of requests, half-open
// connections, unknown commands and bad JSON, and peers without the right
// credentials. Each is refused while a recording runs, and the recording does
// not notice: its committed cycles keep growing, and what it stores is every
// played cycle, bit for bit, none missed.

#include <fcntl.h>
#include <grp.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include "daemon_harness.h"
#include "lprcal/drive_cycles.h"
#include "lprcal/io.h"
#include "store.h"

namespace lprcal {
namespace {

using std::chrono::milliseconds;
using std::chrono::seconds;

constexpr int kMaxClients = 4;
constexpr int kMaxRequestBytes = 4096;

// A raw client: connect, send bytes, read lines, each with a deadline.
class RawClient {
 public:
  explicit RawClient(const std::string& path) {
    fd_ = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_un address{};
    address.sun_family = AF_UNIX;
    std::snprintf(address.sun_path, sizeof address.sun_path, "%s", path.c_str());
    if (connect(fd_, reinterpret_cast<sockaddr*>(&address), sizeof address) != 0) {
      error_ = errno;
      close(fd_);
      fd_ = -1;
    }
  }
  ~RawClient() {
    if (fd_ >= 0) {
      close(fd_);
    }
  }
  RawClient(const RawClient&) = delete;
  RawClient& operator=(const RawClient&) = delete;

  bool connected() const { return fd_ >= 0; }
  int error() const { return error_; }
  int fd() const { return fd_; }

  // Sends all of `bytes` unless the daemon closes first; false then.
  bool send_all(const std::string& bytes) {
    std::size_t sent = 0;
    while (sent < bytes.size()) {
      const ssize_t n = ::send(fd_, bytes.data() + sent, bytes.size() - sent, MSG_NOSIGNAL);
      if (n < 0) {
        if (errno == EINTR) {
          continue;
        }
        return false;
      }
      sent += static_cast<std::size_t>(n);
    }
    return true;
  }

  // The next line (without '\n'); "" on EOF, error or after `timeout`.
  std::string read_line(milliseconds timeout = seconds(10)) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    for (;;) {
      const std::size_t newline = buffer_.find('\n');
      if (newline != std::string::npos) {
        std::string line = buffer_.substr(0, newline);
        buffer_.erase(0, newline + 1);
        return line;
      }
      if (!fill(deadline)) {
        return "";
      }
    }
  }

  // True when the daemon closed the connection within `timeout` (EOF or a
  // reset), whatever it sent before.
  bool closed_by_peer(milliseconds timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (fill(deadline)) {
      buffer_.clear();
    }
    return eof_;
  }

 private:
  bool fill(std::chrono::steady_clock::time_point deadline) {
    const auto left =
        std::chrono::duration_cast<milliseconds>(deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0 || fd_ < 0) {
      return false;
    }
    pollfd p{fd_, POLLIN, 0};
    if (poll(&p, 1, static_cast<int>(left.count())) <= 0) {
      return false;
    }
    char chunk[65536];
    const ssize_t n = recv(fd_, chunk, sizeof chunk, 0);
    if (n <= 0) {
      eof_ = true;
      return false;
    }
    buffer_.append(chunk, static_cast<std::size_t>(n));
    return true;
  }

  int fd_ = -1;
  int error_ = 0;
  bool eof_ = false;
  std::string buffer_;
};

std::string error_of(const std::string& reply_line) {
  if (reply_line.empty()) {
    return "(no reply)";
  }
  const nlohmann::json reply = nlohmann::json::parse(reply_line);
  return reply.value("ok", true) ? "(ok)" : reply.value("error", "(no error field)");
}

long vm_rss_kib(pid_t pid) {
  const std::string status = testing::read_text("/proc/" + std::to_string(pid) + "/status");
  const std::size_t at = status.find("VmRSS:");
  return at == std::string::npos ? -1 : std::stol(status.substr(at + 6));
}

class ControlAbuse : public harness::DaemonHarness {
 protected:
  void SetUp() override {
    harness::DaemonHarness::SetUp();
    if (HasFatalFailure()) {
      return;
    }
    write_config({{"control", "max_clients = " + std::to_string(kMaxClients) +
                                  "\nmax_request_bytes = " + std::to_string(kMaxRequestBytes) +
                                  "\nidle_timeout_s = 1"}});
    daemon_ = start_daemon();
    ASSERT_EQ(client({"record", "start", "--name", "under abuse"}).exit_code, 0);
    // 10 cycles a second: the drive outlasts every test here, and a poll
    // every 2 ms sees each cycle even on a box busy with other builds.
    unit_ = start_unit({"--wait-for-client"}, 5);
    ASSERT_TRUE(testing::wait_until([&] { return recorded_cycles() >= 10; }, seconds(20)));
    committed_at_start_ = recorded_cycles();
    started_ = std::chrono::steady_clock::now();
  }

  // The recording went on at the unit's pace through the abuse, and stores
  // exactly what was played, none missed.
  void expect_recording_untouched() {
    const double elapsed =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - started_).count();
    // Committed at least every 200 ms: allow one commit interval and a poll.
    EXPECT_TRUE(testing::wait_until(
        [&] {
          return static_cast<double>(recorded_cycles() - committed_at_start_) >=
                 std::min(elapsed, 50.0) * 10.0 * 0.8 - 5.0;
        },
        seconds(3)))
        << "committed " << recorded_cycles() - committed_at_start_ << " cycles in " << elapsed
        << " s of abuse";
    const testing::CommandResult stop = client({"record", "stop"});
    ASSERT_EQ(stop.exit_code, 0) << stop.err;
    EXPECT_EQ(daemon_.stop(), 0) << daemon_log();
    Store store(database_);
    const std::vector<CycleRecord> stored = store.load_cycles(1);
    const std::vector<CycleRecord> played =
        cycles_from_drive(read_drive_csv(dir_.file("sim/drive.csv")));
    ASSERT_FALSE(stored.empty());
    ASSERT_LE(stored.size(), played.size());
    for (std::size_t i = 0; i < stored.size(); ++i) {
      ASSERT_EQ(stored[i].cycle, played[i].cycle) << "at " << i;
      ASSERT_EQ(stored[i].ranges, played[i].ranges) << "cycle " << played[i].cycle;
    }
    EXPECT_EQ(store.drive(1)->missed_cycles, 0);
  }

  testing::ChildProcess daemon_;
  testing::ChildProcess unit_;
  std::int64_t committed_at_start_ = 0;
  std::chrono::steady_clock::time_point started_;
};

TEST_F(ControlAbuse, OversizedRequestsAreRefusedAndTheirConnectionClosed) {
  const std::string expected = "request longer than " + std::to_string(kMaxRequestBytes) +
                               " bytes (control.max_request_bytes); connection closed";
  for (const std::size_t size :
       {std::size_t{kMaxRequestBytes + 1}, std::size_t{200000}, std::size_t{8} << 20}) {
    SCOPED_TRACE(size);
    RawClient c(socket_);
    ASSERT_TRUE(c.connected());
    // A line that never ends, as long as `size`: the daemon stops reading it
    // after the limit; the rest of the send may fail, which is the point.
    std::string line = "{\"v\":1,\"cmd\":\"import\",\"csv\":\"";
    line.resize(size, 'x');
    c.send_all(line);
    EXPECT_EQ(error_of(c.read_line()), expected);
    EXPECT_TRUE(c.closed_by_peer(seconds(5)));
  }
  // Exactly at the limit (the line end not counted) is still a request.
  RawClient c(socket_);
  std::string line = "{\"v\":1,\"cmd\":\"status\",\"pad\":\"";
  line += std::string(kMaxRequestBytes - line.size() - 2, ' ') + "\"}";
  ASSERT_EQ(line.size(), static_cast<std::size_t>(kMaxRequestBytes));
  ASSERT_TRUE(c.send_all(line + "\n"));
  EXPECT_EQ(error_of(c.read_line()), "(ok)");
  expect_recording_untouched();
}

TEST_F(ControlAbuse, MoreClientsThanMaxClientsAreRefusedTheRestServed) {
  std::vector<std::unique_ptr<RawClient>> held;
  for (int i = 0; i < kMaxClients; ++i) {
    held.push_back(std::make_unique<RawClient>(socket_));
    ASSERT_TRUE(held.back()->connected());
    // A request and its reply: the connection is established in the daemon.
    ASSERT_TRUE(held.back()->send_all("{\"v\":1,\"cmd\":\"status\"}\n"));
    ASSERT_EQ(error_of(held.back()->read_line()), "(ok)");
  }
  for (int extra = 0; extra < 20; ++extra) {
    RawClient c(socket_);
    ASSERT_TRUE(c.connected());
    EXPECT_EQ(error_of(c.read_line()),
              "busy: " + std::to_string(kMaxClients) +
                  " control clients connected already (control.max_clients)");
    EXPECT_TRUE(c.closed_by_peer(seconds(5)));
  }
  // The ones connected are still served.
  for (auto& c : held) {
    ASSERT_TRUE(c->send_all("{\"v\":1,\"id\":1,\"cmd\":\"status\"}\n"));
    EXPECT_EQ(error_of(c->read_line()), "(ok)");
  }
  held.clear();
  // A storm of short connections, several at once: each is answered or
  // refused as busy, nothing else.
  std::atomic<int> answered{0};
  std::atomic<int> busy{0};
  std::atomic<int> other{0};
  std::vector<std::thread> storm;
  for (int t = 0; t < 8; ++t) {
    storm.emplace_back([&] {
      for (int i = 0; i < 100; ++i) {
        RawClient c(socket_);
        if (!c.connected()) {
          ++other;
          continue;
        }
        // A refused client may find the connection closed before it sends;
        // the refusal is waiting to be read all the same.
        c.send_all("{\"v\":1,\"cmd\":\"status\"}\n");
        const std::string error = error_of(c.read_line());
        if (error == "(ok)") {
          ++answered;
        } else if (error.rfind("busy: ", 0) == 0) {
          ++busy;
        } else {
          ++other;
        }
      }
    });
  }
  for (std::thread& t : storm) {
    t.join();
  }
  EXPECT_EQ(answered + busy, 800) << "other outcomes: " << other;
  EXPECT_GT(answered, 0);
  // With the storm over, a client is served again at once.
  EXPECT_EQ(status().value("ok", false), true);
  expect_recording_untouched();
}

TEST_F(ControlAbuse, AFloodOfRequestsOnOneConnectionIsAnsweredInOrder) {
  constexpr int kRequests = 5000;
  RawClient c(socket_);
  ASSERT_TRUE(c.connected());
  std::string flood;
  for (int i = 0; i < kRequests; ++i) {
    flood += "{\"v\":1,\"id\":" + std::to_string(i) + ",\"cmd\":\"status\"}\n";
  }
  // Sending while reading: the daemon stops reading a client that leaves its
  // replies unread, so a client that only sends would wait on itself.
  std::thread sender([&] { c.send_all(flood); });
  int in_order = 0;
  for (int i = 0; i < kRequests; ++i) {
    const std::string line = c.read_line();
    if (line.empty()) {
      break;
    }
    const nlohmann::json reply = nlohmann::json::parse(line);
    if (reply.value("ok", false) && reply.value("id", -1) == i) {
      ++in_order;
    }
  }
  sender.join();
  EXPECT_EQ(in_order, kRequests);
  expect_recording_untouched();
}

TEST_F(ControlAbuse, AClientThatNeverReadsCannotFillTheDaemonsMemory) {
  const long rss_before = vm_rss_kib(daemon_.pid());
  RawClient c(socket_);
  ASSERT_TRUE(c.connected());
  // Non-blocking: send what the daemon takes, never read a reply.
  fcntl(c.fd(), F_SETFL, O_NONBLOCK);
  const std::string request = "{\"v\":1,\"cmd\":\"status\"}\n";
  std::string burst;
  for (int i = 0; i < 1000; ++i) {
    burst += request;
  }
  std::size_t sent = 0;
  const auto until = std::chrono::steady_clock::now() + milliseconds(800);
  while (std::chrono::steady_clock::now() < until) {
    const ssize_t n = ::send(c.fd(), burst.data(), burst.size(), MSG_NOSIGNAL);
    if (n > 0) {
      sent += static_cast<std::size_t>(n);
    } else {
      std::this_thread::sleep_for(milliseconds(5));
    }
  }
  const long rss_during = vm_rss_kib(daemon_.pid());
  // Replies held for it stop at kMaxQueuedReplyBytes (plus the last one);
  // the socket buffers hold the rest. Under ASan freed memory sits in its
  // quarantine (256 MB) for a while, which is not the daemon's doing.
#ifdef __SANITIZE_ADDRESS__
  constexpr long kAllowedKib = 320 * 1024;
#else
  constexpr long kAllowedKib = 32 * 1024;
#endif
  EXPECT_LT(rss_during - rss_before, kAllowedKib) << "VmRSS " << rss_before << " -> " << rss_during
                                                  << " kB after " << sent << " bytes of requests";
  // Still not reading for longer than control.idle_timeout_s: it is dropped
  // (what it finds then is the replies the socket held, and the end).
  std::this_thread::sleep_for(milliseconds(1800));
  EXPECT_TRUE(c.closed_by_peer(seconds(5)));
  expect_recording_untouched();
}

TEST_F(ControlAbuse, AHalfOpenConnectionIsDroppedAfterTheIdleTimeout) {
  RawClient half(socket_);
  ASSERT_TRUE(half.connected());
  ASSERT_TRUE(half.send_all("{\"v\":1,\"cmd\":\"sta"));
  const auto sent = std::chrono::steady_clock::now();
  // Meanwhile everybody else is served at once.
  const auto before = std::chrono::steady_clock::now();
  EXPECT_EQ(status().value("ok", false), true);
  EXPECT_LT(std::chrono::steady_clock::now() - before, milliseconds(500));
  // idle_timeout_s = 1, checked every 250 ms.
  EXPECT_TRUE(half.closed_by_peer(seconds(5)));
  const double after_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - sent).count();
  EXPECT_GE(after_s, 0.9);
  EXPECT_LE(after_s, 3.0);
  // A silent client that sent nothing is not half a request: it may stay.
  RawClient idle(socket_);
  EXPECT_FALSE(idle.closed_by_peer(milliseconds(1600)));
  ASSERT_TRUE(idle.send_all("{\"v\":1,\"cmd\":\"status\"}\n"));
  EXPECT_EQ(error_of(idle.read_line()), "(ok)");
  expect_recording_untouched();
}

TEST_F(ControlAbuse, UnknownCommandsAndBadJsonGetOneClearRefusalEach) {
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"{\"v\":1,\"cmd\":\"fly\"}", "unknown command 'fly'"},
      {"not json at all", "request is not JSON: "},
      {"{\"v\":1,\"cmd\":\"status\"", "request is not JSON: "},
      {"{\"v\":1,\"cmd\":\"st\xff\xfe\"}", "request is not JSON: "},
      // A number no double holds: the parser throws out_of_range, not parse_error.
      {"{\"v\":1,\"cmd\":\"status\",\"id\":1e999}", "request is not JSON: "},
      {std::string("{\"v\":1,\"cmd\":\"status\"}") + std::string(1, '\0') + "garbage",
       "request is not JSON: a NUL byte at column 23"},
      {"[1,2,3]", "request must be a JSON object"},
      {"\"status\"", "request must be a JSON object"},
      {"{\"cmd\":\"status\"}", "request field 'v': protocol version must be 1"},
      {"{\"v\":2,\"cmd\":\"status\"}", "request field 'v': protocol version must be 1"},
      {"{\"v\":4294967297,\"cmd\":\"status\"}", "request field 'v': protocol version must be 1"},
      {"{\"v\":1.0,\"cmd\":\"status\"}", "request field 'v': protocol version must be 1"},
      {"{\"v\":1}", "request field 'cmd': missing or not a string"},
      {"{\"v\":1,\"cmd\":[\"status\"]}", "request field 'cmd': missing or not a string"},
      {"{\"v\":1,\"cmd\":\"export\",\"drive\":\"one\"}",
       "request field 'drive': must be an integer"},
      {"{\"v\":1,\"cmd\":\"record-start\",\"name\":7}", "already recording drive 1"},
      {"{\"v\":1,\"cmd\":\"import\",\"csv\":\"cycle,transponder\\n\"}", "import.csv:1: "},
      {"{\"v\":1,\"cmd\":\"status\",\"id\":" + std::string(1000, '[') + std::string(1000, ']') +
           "}",
       "request nested deeper than 32 levels"},
      {"{\"v\":1,\"cmd\":\"status\",\"id\":" + std::string(200000, '[') + std::string(200000, ']') +
           "}",
       "request longer than 4096 bytes"},
  };
  RawClient c(socket_);
  ASSERT_TRUE(c.connected());
  for (const auto& [line, expected] : cases) {
    SCOPED_TRACE(line.substr(0, 60));
    if (line.size() > kMaxRequestBytes) {
      continue;  // the last one closes the connection: below, on its own
    }
    ASSERT_TRUE(c.send_all(line + "\n"));
    const std::string reply = c.read_line();
    ASSERT_FALSE(reply.empty()) << "no reply; the daemon closed the connection";
    EXPECT_EQ(error_of(reply).rfind(expected, 0), 0u) << error_of(reply);
    EXPECT_EQ(reply.find('\n'), std::string::npos);
  }
  // The connection survived all of them, and "id" is echoed whatever it is.
  ASSERT_TRUE(c.send_all("{\"v\":1,\"cmd\":\"status\",\"id\":{\"a\":[1,null]}}\n"));
  const nlohmann::json reply = nlohmann::json::parse(c.read_line());
  EXPECT_TRUE(reply.value("ok", false));
  EXPECT_EQ(reply["id"], nlohmann::json::parse("{\"a\":[1,null]}"));
  // A deep nesting past the size limit: refused for its size.
  RawClient deep(socket_);
  deep.send_all(cases.back().first + "\n");
  EXPECT_EQ(error_of(deep.read_line()).rfind(cases.back().second, 0), 0u);
  expect_recording_untouched();
}

// A child that takes another identity before it connects: setgroups,
// setgid and setuid to nobody (65534). Returns what it saw, one line:
// "connect: <errno text>" or the daemon's first reply line ("" if none).
std::string connect_as_nobody(const std::string& socket_path, const std::vector<gid_t>& groups) {
  int out[2];
  if (pipe(out) != 0) {
    return "pipe failed";
  }
  const pid_t pid = fork();
  if (pid == 0) {
    close(out[0]);
    std::string result;
    if (setgroups(groups.size(), groups.data()) != 0 || setgid(65534) != 0 || setuid(65534) != 0) {
      result = std::string("cannot become nobody: ") + std::strerror(errno);
    } else {
      RawClient c(socket_path);
      if (!c.connected()) {
        result = std::string("connect: ") + std::strerror(c.error());
      } else {
        c.send_all("{\"v\":1,\"cmd\":\"record-stop\"}\n");
        result = c.read_line(seconds(5));
        if (!c.closed_by_peer(seconds(5))) {
          result += " (and the connection stayed open)";
        }
      }
    }
    [[maybe_unused]] const ssize_t n = write(out[1], result.data(), result.size());
    _exit(0);
  }
  close(out[1]);
  std::string result;
  char buffer[4096];
  pollfd p{out[0], POLLIN, 0};
  while (poll(&p, 1, 15000) > 0) {
    const ssize_t n = read(out[0], buffer, sizeof buffer);
    if (n <= 0) {
      break;
    }
    result.append(buffer, static_cast<std::size_t>(n));
  }
  close(out[0]);
  int status = 0;
  if (waitpid(pid, &status, WNOHANG) == 0) {
    kill(pid, SIGKILL);
    waitpid(pid, &status, 0);
  }
  return result;
}

TEST_F(ControlAbuse, PeersWithoutTheRightCredentialsAreRefused) {
  if (geteuid() != 0) {
    GTEST_SKIP() << "needs root to take another user's identity in a child";
  }
  // nobody must be able to reach the socket file for the credential check
  // (not only the file mode) to be what refuses it.
  ASSERT_EQ(chmod(dir_.path().c_str(), 0755), 0);
  struct stat socket_stat {};
  ASSERT_EQ(stat(socket_.c_str(), &socket_stat), 0);
  EXPECT_EQ(socket_stat.st_mode & 0777, 0660u);

  // Without the socket's group the file mode already refuses.
  EXPECT_EQ(connect_as_nobody(socket_, {}), "connect: Permission denied");
  // With the socket's group as a supplementary group the connection is made,
  // and SO_PEERCRED shows a uid that is neither root nor in control.group.
  const std::string refused = connect_as_nobody(socket_, {socket_stat.st_gid});
  ASSERT_FALSE(refused.empty()) << "no reply";
  EXPECT_EQ(
      error_of(refused).rfind("permission denied: uid 65534 is neither root nor in group '", 0), 0u)
      << refused;
  EXPECT_EQ(refused.find("stayed open"), std::string::npos) << refused;
  // The refused request did nothing: the drive is still recording.
  EXPECT_EQ(status().value("state", ""), "recording");
  expect_recording_untouched();
}

}  // namespace
}  // namespace lprcal

// The live CAN transport: a raw SocketCAN socket on the configured interface.
//
// Receiving runs on the daemon's loop thread through one epoll fd that never
// changes (the socket comes and goes inside it, next to a timerfd that paces
// reopening). Table writes run on a worker thread with a socket of their own,
// so acknowledgements never mix with the cycle stream.

#include <fcntl.h>
#include <linux/can.h>
#include <linux/can/error.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <sys/epoll.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/timerfd.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "can_codec.h"
#include "transport_can.h"

namespace lprcal {
namespace {

using can::CanFrame;

// Enough for several seconds of a busy bus while the loop is held up, and for
// a whole table upload without flow control.
constexpr int kReceiveBuffer = 4 << 20;
// How long a send waits for room in a full transmit queue before it fails.
constexpr int kSendRetryMs = 1000;

std::string errno_text(int err) {
  const char* name = strerrorname_np(err);
  return std::string(std::strerror(err)) + " (" + (name != nullptr ? name : "?") + ")";
}

CanFrame from_kernel(const can_frame& f) {
  CanFrame out;
  out.error = (f.can_id & CAN_ERR_FLAG) != 0;
  out.remote = (f.can_id & CAN_RTR_FLAG) != 0;
  out.extended = (f.can_id & CAN_EFF_FLAG) != 0;
  out.id = out.extended || out.error ? f.can_id & CAN_EFF_MASK : f.can_id & CAN_SFF_MASK;
  out.len = std::min<std::uint8_t>(f.len, CAN_MAX_DLEN);
  std::memcpy(out.data, f.data, out.len);
  return out;
}

can_frame to_kernel(const CanFrame& f) {
  can_frame out{};
  out.can_id = f.extended ? (f.id & CAN_EFF_MASK) | CAN_EFF_FLAG : f.id & CAN_SFF_MASK;
  if (f.remote) {
    out.can_id |= CAN_RTR_FLAG;
  }
  out.len = std::min<std::uint8_t>(f.len, CAN_MAX_DLEN);
  std::memcpy(out.data, f.data, out.len);
  return out;
}

// Opens a non-blocking raw CAN socket bound to `interface`, receiving only
// the standard-frame ids in `ids` (and error frames when `errors`). Returns
// -1 with `error` set to one line naming the step and errno.
int open_can_socket(const std::string& interface, const std::vector<std::uint32_t>& ids,
                    bool errors, std::string& error) {
  const std::string prefix = "socketcan " + interface + ": ";
  const int fd = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
  if (fd < 0) {
    error = prefix + "socket(AF_CAN): " + errno_text(errno);
    return -1;
  }
  auto fail = [&](const std::string& what, int err) {
    error = prefix + what + ": " + errno_text(err);
    close(fd);
    return -1;
  };
  ifreq ifr{};
  std::snprintf(ifr.ifr_name, sizeof ifr.ifr_name, "%s", interface.c_str());
  if (ioctl(fd, SIOCGIFINDEX, &ifr) < 0) {
    return fail("no such interface", errno);
  }
  const int index = ifr.ifr_ifindex;
  if (ioctl(fd, SIOCGIFFLAGS, &ifr) < 0) {
    return fail("SIOCGIFFLAGS", errno);
  }
  // Binding to a down interface succeeds, but nothing would ever arrive.
  if ((ifr.ifr_flags & IFF_UP) == 0) {
    error = prefix + "interface is down";
    close(fd);
    return -1;
  }
  std::vector<can_filter> filters;
  for (std::uint32_t id : ids) {
    // EFF and RTR in the mask: only standard data frames with exactly this id.
    filters.push_back(can_filter{id, CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG});
  }
  if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FILTER, filters.data(),
                 static_cast<socklen_t>(filters.size() * sizeof(can_filter))) < 0) {
    return fail("CAN_RAW_FILTER", errno);
  }
  const can_err_mask_t err_mask = errors ? CAN_ERR_MASK : 0;
  if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &err_mask, sizeof err_mask) < 0) {
    return fail("CAN_RAW_ERR_FILTER", errno);
  }
  // FORCE goes past rmem_max when privileged; otherwise take what is allowed.
  const int size = kReceiveBuffer;
  if (setsockopt(fd, SOL_SOCKET, SO_RCVBUFFORCE, &size, sizeof size) < 0) {
    setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &size, sizeof size);
  }
  sockaddr_can addr{};
  addr.can_family = AF_CAN;
  addr.can_ifindex = index;
  if (bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) < 0) {
    return fail("bind", errno);
  }
  return fd;
}

class Fd {
 public:
  explicit Fd(int fd = -1) : fd_(fd) {}
  ~Fd() { reset(); }
  Fd(const Fd&) = delete;
  Fd& operator=(const Fd&) = delete;
  int get() const { return fd_; }
  void reset(int fd = -1) {
    if (fd_ >= 0) {
      close(fd_);
    }
    fd_ = fd;
  }

 private:
  int fd_;
};

using Clock = std::chrono::steady_clock;

int ms_until(Clock::time_point deadline) {
  const auto left =
      std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()).count();
  return static_cast<int>(std::clamp<long long>(left, 0, 60000));
}

class SocketCanTransport final : public Transport {
 public:
  explicit SocketCanTransport(const TransportConfig& config)
      : config_(config), base_(config.can_base_id), assembler_(config.can_base_id) {
    prefix_ = "socketcan " + config_.can_interface + ": ";
    if (const std::string problem = can::base_id_problem(base_); !problem.empty()) {
      throw TransportError(prefix_ + problem);
    }
    if (config_.can_interface.empty() || config_.can_interface.size() >= IFNAMSIZ ||
        config_.can_interface.find('/') != std::string::npos) {
      throw TransportError("socketcan: '" + config_.can_interface +
                           "' cannot be a network interface name");
    }
    if (config_.response_timeout_ms <= 0 || config_.reopen_min_ms <= 0 ||
        config_.reopen_max_ms < config_.reopen_min_ms) {
      throw TransportError(prefix_ +
                           "response_timeout_ms and reopen_min_ms must be > 0 and "
                           "reopen_max_ms >= reopen_min_ms");
    }
    epoll_.reset(epoll_create1(EPOLL_CLOEXEC));
    timer_.reset(timerfd_create(CLOCK_MONOTONIC, TFD_NONBLOCK | TFD_CLOEXEC));
    if (epoll_.get() < 0 || timer_.get() < 0) {
      throw TransportError(prefix_ + "epoll/timerfd: " + errno_text(errno));
    }
    epoll_event ev{};
    ev.events = EPOLLIN;
    ev.data.fd = timer_.get();
    if (epoll_ctl(epoll_.get(), EPOLL_CTL_ADD, timer_.get(), &ev) < 0) {
      throw TransportError(prefix_ + "epoll_ctl: " + errno_text(errno));
    }
    // Transfer ids differ between daemon runs, so a unit still holding a
    // staged transfer from a previous run cannot mistake ours for it.
    next_transfer_ = static_cast<std::uint8_t>(getpid() ^ time(nullptr));
  }

  ~SocketCanTransport() override { close_socket(); }

  std::string kind() const override { return "socketcan"; }

  void start() override {
    started_ = true;
    backoff_ms_ = config_.reopen_min_ms;
    if (socket_.get() < 0) {
      try_open();
    }
  }

  void stop() override {
    started_ = false;
    close_socket();
    arm_timer(0);
    std::lock_guard<std::mutex> lock(status_mutex_);
    status_.link_up = false;
  }

  int event_fd() const override { return epoll_.get(); }

  void service(std::vector<CycleRecord>& out) override {
    std::uint64_t expirations = 0;
    const bool timer_fired = read(timer_.get(), &expirations, sizeof expirations) > 0;
    if (!started_) {
      return;
    }
    if (socket_.get() < 0) {
      if (timer_fired) {
        try_open();
      }
      if (socket_.get() < 0) {
        return;
      }
    }
    drain(out);
  }

  TransportStatus status() const override {
    std::lock_guard<std::mutex> lock(status_mutex_);
    return status_;
  }

  void write_table(const TransponderTable& table) override {
    std::lock_guard<std::mutex> lock(table_mutex_);
    const std::string what = prefix_ + "table write: ";
    if (const std::string problem = table_problem(table); !problem.empty()) {
      throw TransportError(what + problem);
    }
    Fd fd(open_table_socket(what));
    const std::uint8_t transfer = next_transfer_++;
    const can::TransferPlan plan = can::plan_table_transfer(base_, transfer, table);

    // On any failure: tell the unit to drop what it staged (best effort; it
    // keeps its old table either way) and report the step.
    auto fail = [&](const std::string& step, const std::string& problem) {
      std::string ignored;
      send_frame(fd.get(), plan.abort, ignored);
      return TransportError(what + step + ": " + problem);
    };
    auto expect = [&](const std::string& step, TableStatus wanted, std::uint16_t next) {
      std::string problem;
      const std::optional<can::TableAckFrame> ack = wait_ack(fd.get(), transfer, problem);
      if (!ack.has_value()) {
        throw fail(step, problem);
      }
      if (ack->status != static_cast<std::uint8_t>(wanted)) {
        char crc[24];
        std::snprintf(crc, sizeof crc, "0x%08X", ack->active_crc);
        throw fail(step, std::string("unit answered ") + table_status_name(ack->status) +
                             " (its active table has CRC " + crc + ")");
      }
      if (wanted == TableStatus::kBlockOk && ack->next_sequence != next) {
        throw fail(step, "unit acknowledged up to frame " + std::to_string(ack->next_sequence) +
                             ", expected " + std::to_string(next));
      }
      return *ack;
    };

    std::string problem;
    if (!send_frame(fd.get(), plan.begin, problem)) {
      throw fail("begin", problem);
    }
    expect("begin", TableStatus::kReady, 0);
    for (std::size_t i = 0; i < plan.data.size(); ++i) {
      if (!send_frame(fd.get(), plan.data[i], problem)) {
        throw fail("data frame " + std::to_string(i), problem);
      }
      if (can::block_ends_after(i, plan.data.size())) {
        const auto next = static_cast<std::uint16_t>((i + 1) & 0xFFFFU);
        expect("data block ending at frame " + std::to_string(i + 1), TableStatus::kBlockOk, next);
      }
    }
    if (!send_frame(fd.get(), plan.commit, problem)) {
      throw fail("commit", problem);
    }
    const can::TableAckFrame applied = expect("commit", TableStatus::kApplied, 0);
    if (applied.active_crc != plan.crc) {
      char text[96];
      std::snprintf(text, sizeof text, "APPLIED but the active table has CRC 0x%08X, not 0x%08X",
                    applied.active_crc, plan.crc);
      throw TransportError(what + "commit: " + text);
    }
    const TransponderTable back = read_locked(prefix_ + "table write: read-back: ");
    if (back.size() != table.size()) {
      throw TransportError(what + "read-back: unit holds " + std::to_string(back.size()) +
                           " entries, " + std::to_string(table.size()) + " were written");
    }
    for (std::size_t i = 0; i < back.size(); ++i) {
      if (!(back[i] == table[i])) {
        throw TransportError(what + "read-back: entry " + std::to_string(i) + " (transponder " +
                             std::to_string(table[i].transponder) + ") differs");
      }
    }
  }

  TransponderTable read_table() override {
    std::lock_guard<std::mutex> lock(table_mutex_);
    return read_locked(prefix_ + "table read: ");
  }

 private:
  void try_open() {
    std::string error;
    const int fd =
        open_can_socket(config_.can_interface, {base_ + 0x00, base_ + 0x01}, true, error);
    if (fd < 0) {
      {
        std::lock_guard<std::mutex> lock(status_mutex_);
        status_.link_up = false;
        status_.last_error = error;
      }
      arm_timer(backoff_ms_);
      backoff_ms_ = std::min(backoff_ms_ * 2, config_.reopen_max_ms);
      return;
    }
    epoll_event ev{};
    ev.events = EPOLLIN;
    ev.data.fd = fd;
    if (epoll_ctl(epoll_.get(), EPOLL_CTL_ADD, fd, &ev) < 0) {
      const int err = errno;
      close(fd);
      std::lock_guard<std::mutex> lock(status_mutex_);
      status_.last_error = prefix_ + "epoll_ctl: " + errno_text(err);
      arm_timer(backoff_ms_);
      return;
    }
    socket_.reset(fd);
    backoff_ms_ = config_.reopen_min_ms;
    std::lock_guard<std::mutex> lock(status_mutex_);
    status_.link_up = true;
    if (ever_up_) {
      ++status_.reopens;
    }
    ever_up_ = true;
  }

  void close_socket() {
    if (socket_.get() >= 0) {
      epoll_ctl(epoll_.get(), EPOLL_CTL_DEL, socket_.get(), nullptr);
      socket_.reset();
    }
  }

  void link_lost(const std::string& why) {
    close_socket();
    assembler_.drop_pending();
    backoff_ms_ = config_.reopen_min_ms;
    arm_timer(backoff_ms_);
    backoff_ms_ = std::min(backoff_ms_ * 2, config_.reopen_max_ms);
    std::lock_guard<std::mutex> lock(status_mutex_);
    status_.link_up = false;
    status_.last_error = prefix_ + why;
  }

  void arm_timer(int ms) {
    itimerspec spec{};
    spec.it_value.tv_sec = ms / 1000;
    spec.it_value.tv_nsec = static_cast<long>(ms % 1000) * 1000000L;
    timerfd_settime(timer_.get(), 0, &spec, nullptr);
  }

  void drain(std::vector<CycleRecord>& out) {
    std::uint64_t bus_errors = 0;
    std::string restart;
    for (;;) {
      can_frame kf{};
      const ssize_t n = recv(socket_.get(), &kf, sizeof kf, 0);
      if (n < 0) {
        const int err = errno;
        if (err == EAGAIN || err == EWOULDBLOCK) {
          break;
        }
        if (err == EINTR) {
          continue;
        }
        // ENETDOWN, ENODEV, EIO and anything else unexpected: start over.
        link_lost("recv: " + errno_text(err));
        break;
      }
      if (static_cast<std::size_t>(n) != sizeof kf) {
        ++own_malformed_;
        continue;
      }
      const CanFrame frame = from_kernel(kf);
      if (frame.error) {
        ++bus_errors;
        if ((frame.id & CAN_ERR_BUSOFF) != 0) {
          link_lost("controller is bus-off");
          break;
        }
        continue;
      }
      const std::uint64_t restarts = assembler_.stats().unit_restarts;
      const std::optional<std::uint32_t> previous = assembler_.last_cycle();
      CycleRecord cycle;
      if (assembler_.feed(frame, realtime_now_s(), monotonic_now_s(), cycle)) {
        if (assembler_.stats().unit_restarts != restarts && previous.has_value()) {
          restart = "unit restarted: cycle counter went from " + std::to_string(*previous) +
                    " to " + std::to_string(cycle.cycle);
        }
        out.push_back(std::move(cycle));
      }
    }
    const can::AssemblerStats& s = assembler_.stats();
    std::lock_guard<std::mutex> lock(status_mutex_);
    status_.cycles = s.cycles;
    status_.ranges = s.ranges;
    status_.missed_cycles = s.missed_cycles;
    status_.incomplete_cycles = s.incomplete_cycles;
    status_.lost_ranges = s.lost_ranges;
    status_.malformed = s.malformed + own_malformed_;
    status_.unit_restarts = s.unit_restarts;
    status_.bus_errors += bus_errors;
    if (!restart.empty()) {
      status_.last_error = prefix_ + restart;
    }
  }

  int open_table_socket(const std::string& what) {
    std::string error;
    const int fd = open_can_socket(config_.can_interface,
                                   {base_ + 0x18, base_ + 0x19, base_ + 0x1A}, false, error);
    if (fd < 0) {
      // open_can_socket names the interface already; keep the step in front.
      throw TransportError(what + error.substr(prefix_.size()));
    }
    return fd;
  }

  // Sends one frame; a full queue (ENOBUFS) is waited out for a while, since
  // vcan and real controllers both report a momentarily full queue that way.
  bool send_frame(int fd, const CanFrame& frame, std::string& problem) {
    const can_frame kf = to_kernel(frame);
    const Clock::time_point deadline = Clock::now() + std::chrono::milliseconds(kSendRetryMs);
    for (;;) {
      const ssize_t n = send(fd, &kf, sizeof kf, 0);
      if (n == static_cast<ssize_t>(sizeof kf)) {
        return true;
      }
      const int err = n < 0 ? errno : EIO;
      if ((err == ENOBUFS || err == EAGAIN || err == EINTR) && Clock::now() < deadline) {
        pollfd p{fd, POLLOUT, 0};
        poll(&p, 1, 1);
        continue;
      }
      problem = "send: " + errno_text(err);
      return false;
    }
  }

  // Waits up to response_timeout_ms for the TABLE_ACK of `transfer`.
  std::optional<can::TableAckFrame> wait_ack(int fd, std::uint8_t transfer, std::string& problem) {
    const Clock::time_point deadline =
        Clock::now() + std::chrono::milliseconds(config_.response_timeout_ms);
    for (;;) {
      can_frame kf{};
      const ssize_t n = recv(fd, &kf, sizeof kf, 0);
      if (n == static_cast<ssize_t>(sizeof kf)) {
        const std::optional<can::TableAckFrame> ack = can::decode_table_ack(base_, from_kernel(kf));
        // Acks of earlier transfers (a late ABORTED) are not ours.
        if (ack.has_value() && ack->transfer == transfer) {
          return ack;
        }
        continue;
      }
      if (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) {
        problem = "recv: " + errno_text(errno);
        return std::nullopt;
      }
      const int left = ms_until(deadline);
      if (left <= 0) {
        problem = "no TABLE_ACK within " + std::to_string(config_.response_timeout_ms) + " ms";
        return std::nullopt;
      }
      pollfd p{fd, POLLIN, 0};
      poll(&p, 1, left);
    }
  }

  // One read-back, retried once as the protocol says; throws TransportError.
  TransponderTable read_locked(const std::string& what) {
    std::string problem;
    for (int attempt = 0; attempt < 2; ++attempt) {
      Fd fd(open_table_socket(what));
      const std::uint8_t request = next_transfer_++;
      if (!send_frame(fd.get(), can::encode_table_read(base_, can::TableReadFrame{request}),
                      problem)) {
        continue;
      }
      can::TableUploadReceiver receiver(base_, request);
      Clock::time_point deadline =
          Clock::now() + std::chrono::milliseconds(config_.response_timeout_ms);
      while (receiver.state() == can::TableUploadReceiver::State::kWaitingBegin ||
             receiver.state() == can::TableUploadReceiver::State::kReceiving) {
        can_frame kf{};
        const ssize_t n = recv(fd.get(), &kf, sizeof kf, 0);
        if (n == static_cast<ssize_t>(sizeof kf)) {
          const auto before = receiver.state();
          receiver.handle(from_kernel(kf));
          if (receiver.state() != before ||
              receiver.state() == can::TableUploadReceiver::State::kReceiving) {
            // Every frame of the upload restarts the clock: a big table may
            // take longer than one timeout, a stalled one may not.
            deadline = Clock::now() + std::chrono::milliseconds(config_.response_timeout_ms);
          }
          continue;
        }
        if (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) {
          problem = "recv: " + errno_text(errno);
          break;
        }
        const int left = ms_until(deadline);
        if (left <= 0) {
          problem =
              receiver.state() == can::TableUploadReceiver::State::kWaitingBegin
                  ? "no TABLE_UPLOAD_BEGIN within " + std::to_string(config_.response_timeout_ms) +
                        " ms"
                  : "upload stalled for " + std::to_string(config_.response_timeout_ms) + " ms";
          break;
        }
        pollfd p{fd.get(), POLLIN, 0};
        poll(&p, 1, left);
      }
      if (receiver.state() == can::TableUploadReceiver::State::kDone) {
        return receiver.table();
      }
      if (receiver.state() == can::TableUploadReceiver::State::kFailed) {
        problem = receiver.problem();
      }
    }
    throw TransportError(what + problem + " (tried twice)");
  }

  TransportConfig config_;
  std::uint32_t base_;
  std::string prefix_;
  Fd epoll_;
  Fd timer_;
  Fd socket_;
  can::CycleAssembler assembler_;
  bool started_ = false;
  bool ever_up_ = false;
  int backoff_ms_ = 100;
  std::uint64_t own_malformed_ = 0;

  mutable std::mutex status_mutex_;
  TransportStatus status_;

  std::mutex table_mutex_;
  std::atomic<std::uint8_t> next_transfer_{0};
};

}  // namespace

std::unique_ptr<Transport> make_socketcan_transport(const TransportConfig& config) {
  return std::make_unique<SocketCanTransport>(config);
}

}  // namespace lprcal

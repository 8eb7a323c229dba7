// lpr-unit's SocketCAN side (docs/protocol.md, "CAN").
//
// Two raw sockets on the interface: one that only sends (the player thread
// publishes cycles on it), and one filtered to the PC's TABLE_* frames that a
// thread of its own serves, answering through TableTransferReceiver and
// UnitTable::commit. Separate sockets keep a table transfer and the cycle
// stream from waiting on each other, as on a real unit.

#ifdef LPRCAL_HAVE_SOCKETCAN

#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "can_codec.h"
#include "lprcal/table_status.h"
#include "unit_server.h"

namespace lprcal {
namespace {

using can::CanFrame;
using Clock = std::chrono::steady_clock;

// A full transmit queue (ENOBUFS) is waited out this long before a frame is
// reported lost: vcan drains within microseconds, a real bus within a frame time.
constexpr int kSendRetryMs = 2000;
// An upload has no flow control; a short pause every so many frames lets a
// slow reader keep up without the protocol needing one.
constexpr std::size_t kUploadBurst = 64;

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

can_frame to_kernel(const CanFrame& f) {
  can_frame out{};
  out.can_id = f.id & CAN_SFF_MASK;
  out.len = std::min<std::uint8_t>(f.len, CAN_MAX_DLEN);
  std::memcpy(out.data, f.data, out.len);
  return out;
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

// A raw CAN socket bound to `interface` that receives exactly `ids` (none
// when empty). Throws std::runtime_error naming the interface and errno.
int open_socket(const std::string& interface, const std::vector<std::uint32_t>& ids) {
  const std::string prefix = interface + ": ";
  const int fd = ::socket(PF_CAN, SOCK_RAW | SOCK_CLOEXEC, CAN_RAW);
  if (fd < 0) {
    throw std::runtime_error(prefix + "socket(AF_CAN): " + errno_text(errno));
  }
  auto fail = [&](const std::string& what) {
    const int err = errno;
    ::close(fd);
    throw std::runtime_error(prefix + what + ": " + errno_text(err));
  };
  ifreq ifr{};
  std::snprintf(ifr.ifr_name, sizeof ifr.ifr_name, "%s", interface.c_str());
  if (::ioctl(fd, SIOCGIFINDEX, &ifr) < 0) {
    fail("no such interface");
  }
  std::vector<can_filter> filters;
  for (std::uint32_t id : ids) {
    filters.push_back(can_filter{id, CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG});
  }
  // Zero filters: the socket receives nothing, which is what a send-only socket wants.
  if (::setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FILTER, filters.empty() ? nullptr : filters.data(),
                   static_cast<socklen_t>(filters.size() * sizeof(can_filter))) < 0) {
    fail("CAN_RAW_FILTER");
  }
  sockaddr_can addr{};
  addr.can_family = AF_CAN;
  addr.can_ifindex = ifr.ifr_ifindex;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) < 0) {
    fail("bind");
  }
  return fd;
}

class CanUnitServer final : public UnitServer {
 public:
  CanUnitServer(const UnitServerOptions& options, UnitTable& table, FaultPlan& faults)
      : options_(options),
        base_(options.can_base_id),
        table_(table),
        faults_(faults),
        receiver_(
            options.can_base_id,
            [this](const TransponderTable& staged, std::size_t count, std::uint32_t crc) {
              return table_.commit(staged, count, crc);
            },
            [this] { return table_.active_crc(); }) {
    if (const std::string problem = can::base_id_problem(base_); !problem.empty()) {
      throw std::runtime_error(options_.can_interface + ": " + problem);
    }
  }

  ~CanUnitServer() override { stop(); }

  void start() override {
    tx_fd_ = open_socket(options_.can_interface, {});
    rx_fd_ = open_socket(options_.can_interface,
                         {base_ + 0x10, base_ + 0x11, base_ + 0x12, base_ + 0x13, base_ + 0x14});
    stop_fd_ = ::eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
    if (stop_fd_ < 0) {
      throw std::runtime_error(options_.can_interface + ": eventfd: " + errno_text(errno));
    }
    started_at_ = Clock::now();
    thread_ = std::thread([this] { serve(); });
  }

  void stop() override {
    if (thread_.joinable()) {
      const std::uint64_t one = 1;
      [[maybe_unused]] const ssize_t n = ::write(stop_fd_, &one, sizeof one);
      thread_.join();
    }
    for (int* fd : {&tx_fd_, &rx_fd_, &stop_fd_}) {
      if (*fd >= 0) {
        ::close(*fd);
        *fd = -1;
      }
    }
  }

  void publish(const CycleRecord& cycle) override {
    std::lock_guard<std::mutex> lock(publish_mutex_);
    const Clock::time_point now = Clock::now();
    if (const int ms = faults_.take_bus_off(cycle.cycle); ms > 0) {
      silent_until_ = now + std::chrono::milliseconds(ms);
      log_line("fault: bus-off for " + std::to_string(ms) + " ms from cycle " +
               std::to_string(cycle.cycle) + " (bus-off)");
    }
    if (now < silent_until_) {
      ++silenced_;
      return;
    }
    if (silenced_ > 0) {
      log_line("fault: bus back on after " + std::to_string(silenced_) + " silent cycles");
      silenced_ = 0;
    }
    const auto unit_ms = static_cast<std::uint16_t>(
        std::chrono::duration_cast<std::chrono::milliseconds>(now - started_at_).count() & 0xFFFF);
    std::vector<CanFrame> frames = can::encode_cycle(base_, cycle, 0, unit_ms);
    for (std::size_t i = 0; i < frames.size(); ++i) {
      // The CYCLE_END (last) still announces every range: that is how the PC
      // sees what it lost.
      if (i + 1 < frames.size() && faults_.drop_range_frame()) {
        ++dropped_frames_;
        continue;
      }
      std::string problem;
      if (!send_frame(tx_fd_, frames[i], problem)) {
        if (!link_down_) {
          log_line(options_.can_interface + ": " + problem + "; cycle " +
                   std::to_string(cycle.cycle) + " and those after it not sent until it works");
        }
        link_down_ = true;
        ++unsent_cycles_;
        return;
      }
    }
    if (link_down_) {
      log_line(options_.can_interface + ": sending again from cycle " +
               std::to_string(cycle.cycle) + " after " + std::to_string(unsent_cycles_) +
               " cycles not sent");
      link_down_ = false;
      unsent_cycles_ = 0;
    }
  }

  bool client_present() const override { return true; }
  std::string endpoint() const override { return options_.can_interface; }

 private:
  // Sends one frame, waiting out a full queue. ENETDOWN is retried once: the
  // kernel reports a past "interface went down" on the next send even when
  // the interface is up again.
  bool send_frame(int fd, const CanFrame& frame, std::string& problem) {
    const can_frame kf = to_kernel(frame);
    const Clock::time_point deadline = Clock::now() + std::chrono::milliseconds(kSendRetryMs);
    bool retried_down = false;
    for (;;) {
      const ssize_t n = ::send(fd, &kf, sizeof kf, 0);
      if (n == static_cast<ssize_t>(sizeof kf)) {
        return true;
      }
      const int err = n < 0 ? errno : EIO;
      if (err == EINTR) {
        continue;
      }
      if (err == ENETDOWN && !retried_down) {
        retried_down = true;
        continue;
      }
      if ((err == ENOBUFS || err == EAGAIN) && Clock::now() < deadline) {
        pollfd p{fd, POLLOUT, 0};
        ::poll(&p, 1, 1);
        continue;
      }
      problem = std::string("send ") +
                can::frame_kind_name(static_cast<can::FrameKind>((frame.id - base_) & 0x1F)) +
                ": " + errno_text(err);
      if (err == ENOBUFS || err == EAGAIN) {
        problem += " for " + std::to_string(kSendRetryMs) + " ms, frame lost";
      }
      return false;
    }
  }

  void serve() {
    bool reported_error = false;
    for (;;) {
      pollfd fds[2] = {{stop_fd_, POLLIN, 0}, {rx_fd_, POLLIN, 0}};
      if (::poll(fds, 2, -1) < 0) {
        if (errno == EINTR) {
          continue;
        }
        log_line(options_.can_interface + ": poll: " + errno_text(errno));
        return;
      }
      if (fds[0].revents != 0) {
        return;
      }
      can_frame kf{};
      const ssize_t n = ::recv(rx_fd_, &kf, sizeof kf, MSG_DONTWAIT);
      if (n < 0) {
        const int err = errno;
        if (err == EAGAIN || err == EINTR) {
          continue;
        }
        // The interface went down (or away): the kernel reports it once and
        // the socket serves again when it is back up.
        if (!reported_error) {
          log_line(options_.can_interface + ": recv: " + errno_text(err) +
                   "; table requests wait for the interface");
        }
        reported_error = true;
        if (err != ENETDOWN) {
          std::this_thread::sleep_for(std::chrono::milliseconds(50));
        }
        continue;
      }
      reported_error = false;
      if (static_cast<std::size_t>(n) == sizeof kf) {
        handle(from_kernel(kf));
      }
    }
  }

  void handle(CanFrame frame) {
    can::FrameKind kind{};
    if (can::classify(base_, frame, &kind) != can::Verdict::kOurs) {
      receiver_.handle(frame);  // counts it as malformed if it is
      return;
    }
    if (kind == can::FrameKind::kTableBegin) {
      corrupt_current_ = faults_.take_corrupt_transfer();
    }
    if (kind == can::FrameKind::kTableData) {
      if (faults_.count_table_frame_and_check_death()) {
        log_line("fault: dying on table data frame (die-after-table-frames), exit 3");
        ::_exit(3);
      }
      // Flip a bit of entry 0's x: the CRC over the data no longer matches.
      if (corrupt_current_ && can::decode_table_data(base_, frame)->sequence == 0) {
        frame.data[4] ^= 0x01;
        corrupt_current_ = false;
        log_line("fault: corrupted a byte of the received table (bad-crc)");
      }
    }
    const can::TableTransferReceiver::Reply reply = receiver_.handle(frame);
    if (reply.ack.has_value()) {
      reply_delay();
      const can::TableAckFrame ack = *can::decode_table_ack(base_, *reply.ack);
      if (kind == can::FrameKind::kTableCommit || ack.status >= 16) {
        log_line(std::string("table transfer ") + std::to_string(ack.transfer) + ": " +
                 table_status_name(ack.status) + "; active table CRC " + hex32(ack.active_crc));
      }
      std::string problem;
      if (!send_frame(rx_fd_, *reply.ack, problem)) {
        log_line(options_.can_interface + ": " + problem);
      }
    }
    if (reply.read_request.has_value()) {
      reply_delay();
      const std::vector<CanFrame> frames =
          can::upload_frames(base_, *reply.read_request, table_.active());
      for (std::size_t i = 0; i < frames.size(); ++i) {
        std::string problem;
        if (!send_frame(rx_fd_, frames[i], problem)) {
          log_line(options_.can_interface + ": table upload: " + problem);
          break;
        }
        if ((i + 1) % kUploadBurst == 0) {
          std::this_thread::sleep_for(std::chrono::milliseconds(1));
        }
      }
    }
  }

  void reply_delay() {
    if (const int ms = faults_.reply_delay_ms(); ms > 0) {
      std::this_thread::sleep_for(std::chrono::milliseconds(ms));
    }
  }

  UnitServerOptions options_;
  std::uint32_t base_;
  UnitTable& table_;
  FaultPlan& faults_;
  can::TableTransferReceiver receiver_;  // serve() thread only
  bool corrupt_current_ = false;         // serve() thread only

  int tx_fd_ = -1;
  int rx_fd_ = -1;
  int stop_fd_ = -1;
  std::thread thread_;
  Clock::time_point started_at_;

  std::mutex publish_mutex_;
  Clock::time_point silent_until_;
  std::uint64_t silenced_ = 0;
  std::uint64_t dropped_frames_ = 0;
  bool link_down_ = false;
  std::uint64_t unsent_cycles_ = 0;
};

}  // namespace

std::unique_ptr<UnitServer> make_can_unit_server(const UnitServerOptions& options, UnitTable& table,
                                                 FaultPlan& faults) {
  return std::make_unique<CanUnitServer>(options, table, faults);
}

}  // namespace lprcal

#endif  // LPRCAL_HAVE_SOCKETCAN

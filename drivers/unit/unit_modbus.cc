// lpr-unit's Modbus server (TCP or RTU), built on libmodbus.
//
// libmodbus parses the requests (modbus_receive) and builds the replies
// (modbus_reply), but it writes a reply straight to its socket, in one piece.
// To inject delays, dribbled replies and garbage, every reply is built on a
// second "capture" context whose socket is one end of a socketpair: the
// finished frame (MBAP header or RTU CRC included) is read back from the
// other end and then sent to the client by this file, at whatever pace the
// fault plan asks for. Exceptions go the same way (modbus_reply_exception).
//
// One thread serves: poll() over a stop eventfd, the listening socket and
// every TCP client (or the serial line). The register mapping is shared with
// publish() (the player thread) under a mutex, so a poll always reads one
// whole cycle.

#include <fcntl.h>
#include <modbus.h>
#include <netdb.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <mutex>
#include <random>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "lprcal/table_status.h"
#include "modbus_map.h"
#include "unit_server.h"

namespace lprcal {
namespace {

constexpr int kFunctionWriteSingle = 0x06;
constexpr int kFunctionWriteMultiple = 0x10;
constexpr int kFunctionMaskWrite = 0x16;
constexpr int kFunctionWriteAndRead = 0x17;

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

void sleep_us(long long us) {
  if (us > 0) {
    std::this_thread::sleep_for(std::chrono::microseconds(us));
  }
}

// The holding-register range a request writes, if it writes.
struct WriteRange {
  bool writes = false;
  int address = 0;
  int count = 0;
};

int u16_at(const std::uint8_t* p) {
  return (p[0] << 8) | p[1];
}

class ModbusUnitServer final : public UnitServer {
 public:
  ModbusUnitServer(const UnitServerOptions& options, UnitTable& table, FaultPlan& faults)
      : options_(options), table_(table), faults_(faults), rng_(faults.snapshot().seed) {}

  ~ModbusUnitServer() override {
    stop();
    release();
  }

  void start() override {
    tcp_ = options_.kind == "modbus-tcp";
    if (options_.modbus_history < 0 || options_.modbus_history > modbus::kHistorySlots) {
      throw std::runtime_error("modbus unit: a history of " +
                               std::to_string(options_.modbus_history) + " cycles, at most " +
                               std::to_string(modbus::kHistorySlots) + " fit the registers");
    }
    if (!tcp_ && options_.kind != "modbus-rtu") {
      throw std::runtime_error("modbus unit: unknown kind '" + options_.kind + "'");
    }
    start_time_ = std::chrono::steady_clock::now();
    mapping_ = modbus_mapping_new_start_address(
        0, 0, 0, 0, modbus::kHoldingFirst, modbus::kHoldingEnd - modbus::kHoldingFirst,
        modbus::kInputBlockAddress,
        options_.modbus_history > 0 ? modbus::kHistoryEnd : modbus::kInputBlockRegisters);
    if (mapping_ == nullptr) {
      throw std::runtime_error("modbus unit: register mapping: " + errno_text(errno));
    }
    staged_written_.assign(static_cast<std::size_t>(modbus::kEntryRegisters) * kMaxTableEntries,
                           false);
    set_active_registers();
    open_capture();
    if (tcp_) {
      open_tcp();
    } else {
      open_rtu();
    }
    stop_fd_ = ::eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
    if (stop_fd_ < 0) {
      throw std::runtime_error("modbus unit: eventfd: " + errno_text(errno));
    }
    thread_ = std::thread([this] { serve(); });
  }

  void stop() override {
    if (!thread_.joinable()) {
      return;
    }
    const std::uint64_t one = 1;
    [[maybe_unused]] const ssize_t n = ::write(stop_fd_, &one, sizeof(one));
    thread_.join();
  }

  void publish(const CycleRecord& cycle) override {
    const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(
                        std::chrono::steady_clock::now() - start_time_)
                        .count();
    const modbus::InputBlock block = modbus::encode_input_block(
        cycle, static_cast<std::uint32_t>(ms), static_cast<std::uint16_t>(options_.modbus_history));
    std::lock_guard<std::mutex> lock(mutex_);
    std::copy(block.begin(), block.end(), mapping_->tab_input_registers);
    if (options_.modbus_history > 0) {
      std::copy(block.begin(), block.end(),
                mapping_->tab_input_registers +
                    modbus::history_slot_address(cycle.cycle, options_.modbus_history));
    }
  }

  bool client_present() const override { return client_present_.load(); }

  std::string endpoint() const override { return endpoint_; }

 private:
  std::uint16_t& reg(int address) {
    return mapping_->tab_registers[address - modbus::kHoldingFirst];
  }

  void open_capture() {
    if (::socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, capture_fds_) != 0) {
      throw std::runtime_error("modbus unit: socketpair: " + errno_text(errno));
    }
    // Never connected: it only formats frames into capture_fds_[0].
    capture_ = tcp_ ? modbus_new_tcp_pi("127.0.0.1", "502")
                    : modbus_new_rtu("/dev/null", options_.serial_baud, options_.serial_parity,
                                     options_.serial_data_bits, options_.serial_stop_bits);
    if (capture_ == nullptr) {
      throw std::runtime_error("modbus unit: libmodbus context: " + errno_text(errno));
    }
    modbus_set_slave(capture_, options_.modbus_unit_id);
    // modbus_reply sleeps one response timeout before some exception replies
    // (to flush the line); on the capture context there is nothing to flush.
    modbus_set_response_timeout(capture_, 0, 1000);
    modbus_set_socket(capture_, capture_fds_[0]);
  }

  void open_tcp() {
    const std::string port = std::to_string(options_.listen_port);
    ctx_ = modbus_new_tcp_pi(options_.listen_host.c_str(), port.c_str());
    if (ctx_ == nullptr) {
      throw std::runtime_error("modbus unit: libmodbus context: " + errno_text(errno));
    }
    listen_fd_ = modbus_tcp_pi_listen(ctx_, 8);
    if (listen_fd_ < 0) {
      throw std::runtime_error("modbus unit: listen on " + options_.listen_host + ":" + port +
                               ": " + errno_text(errno));
    }
    ::fcntl(listen_fd_, F_SETFD, FD_CLOEXEC);
    sockaddr_storage addr{};
    socklen_t len = sizeof(addr);
    char host[NI_MAXHOST] = "";
    char service[NI_MAXSERV] = "";
    if (::getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&addr), &len) == 0 &&
        ::getnameinfo(reinterpret_cast<sockaddr*>(&addr), len, host, sizeof(host), service,
                      sizeof(service), NI_NUMERICHOST | NI_NUMERICSERV) == 0) {
      endpoint_ = std::string(host) + ":" + service;
    } else {
      endpoint_ = options_.listen_host + ":" + port;
    }
    // A reply half-read by a client that then stalls must not stall the unit.
    modbus_set_byte_timeout(ctx_, 0, 200000);
  }

  void open_rtu() {
    ctx_ =
        modbus_new_rtu(options_.serial_device.c_str(), options_.serial_baud, options_.serial_parity,
                       options_.serial_data_bits, options_.serial_stop_bits);
    if (ctx_ == nullptr) {
      throw std::runtime_error("modbus unit: " + options_.serial_device + ": " + errno_text(errno));
    }
    modbus_set_slave(ctx_, options_.modbus_unit_id);
    if (modbus_connect(ctx_) == -1) {
      throw std::runtime_error("modbus unit: open " + options_.serial_device + ": " +
                               errno_text(errno));
    }
    rtu_fd_ = modbus_get_socket(ctx_);
    modbus_set_byte_timeout(ctx_, 0, 200000);
    endpoint_ = options_.serial_device;
  }

  void release() {
    for (const int fd : clients_) {
      ::close(fd);
    }
    clients_.clear();
    if (listen_fd_ >= 0) {
      ::close(listen_fd_);
      listen_fd_ = -1;
    }
    if (ctx_ != nullptr) {
      if (tcp_) {
        // The client sockets were closed above; modbus_close must not close
        // whichever one was last given to the context.
        modbus_set_socket(ctx_, -1);
      } else {
        modbus_close(ctx_);  // restores the line's settings
      }
      modbus_free(ctx_);
      ctx_ = nullptr;
    }
    if (capture_ != nullptr) {
      modbus_free(capture_);
      capture_ = nullptr;
      ::close(capture_fds_[0]);
      ::close(capture_fds_[1]);
    }
    if (stop_fd_ >= 0) {
      ::close(stop_fd_);
      stop_fd_ = -1;
    }
    if (mapping_ != nullptr) {
      modbus_mapping_free(mapping_);
      mapping_ = nullptr;
    }
  }

  void serve() {
    for (;;) {
      std::vector<pollfd> fds;
      fds.push_back({stop_fd_, POLLIN, 0});
      fds.push_back({tcp_ ? listen_fd_ : rtu_fd_, POLLIN, 0});
      for (const int fd : clients_) {
        fds.push_back({fd, POLLIN, 0});
      }
      if (::poll(fds.data(), fds.size(), -1) < 0) {
        if (errno == EINTR) {
          continue;
        }
        log_line("poll: " + errno_text(errno));
        return;
      }
      if (fds[0].revents != 0) {
        return;
      }
      if (fds[1].revents != 0) {
        if (tcp_) {
          accept_client();
        } else if ((fds[1].revents & POLLIN) != 0) {
          receive(rtu_fd_);
        } else {
          // The other end of the line is gone (a pty whose master closed):
          // nothing to read, so wait instead of spinning on POLLHUP.
          std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
      }
      for (std::size_t i = 2; i < fds.size(); ++i) {
        if (fds[i].revents != 0 && !receive(fds[i].fd)) {
          drop_client(fds[i].fd);
        }
      }
    }
  }

  void accept_client() {
    sockaddr_storage addr{};
    socklen_t len = sizeof(addr);
    const int fd = ::accept4(listen_fd_, reinterpret_cast<sockaddr*>(&addr), &len, SOCK_CLOEXEC);
    if (fd < 0) {
      log_line("accept: " + errno_text(errno));
      return;
    }
    char host[NI_MAXHOST] = "?";
    char service[NI_MAXSERV] = "?";
    ::getnameinfo(reinterpret_cast<sockaddr*>(&addr), len, host, sizeof(host), service,
                  sizeof(service), NI_NUMERICHOST | NI_NUMERICSERV);
    clients_.push_back(fd);
    client_present_ = true;
    log_line(std::string("client ") + host + ":" + service + " connected");
  }

  void drop_client(int fd) {
    ::close(fd);
    std::erase(clients_, fd);
    client_present_ = !clients_.empty();
    log_line("client disconnected (" + std::to_string(clients_.size()) + " left)");
  }

  // Reads and answers one request; false when a TCP client must be dropped.
  bool receive(int fd) {
    std::uint8_t query[MODBUS_MAX_ADU_LENGTH];
    modbus_set_socket(ctx_, fd);
    const int length = modbus_receive(ctx_, query);
    if (length == 0) {
      return true;  // RTU: a request for another unit id
    }
    if (length < 0) {
      const int error = errno;
      if (tcp_) {
        // Closed by the client, or the stream is out of step: either way
        // this connection is done.
        if (error != ECONNRESET) {
          log_line("request from a client: " + std::string(modbus_strerror(error)));
        }
        return false;
      }
      log_line("request on " + options_.serial_device + ": " + modbus_strerror(error) +
               ", flushing the line");
      modbus_flush(ctx_);
      return true;
    }
    if (!tcp_) {
      client_present_ = true;
    }
    answer(fd, query, length);
    return true;
  }

  std::string describe(const std::uint8_t* pdu, int function) const {
    const int address = u16_at(pdu + 1);
    switch (function) {
      case 0x03:
      case 0x04: {
        const int count = u16_at(pdu + 3);
        return std::string(function == 0x03 ? "read holding registers " : "read input registers ") +
               std::to_string(address) + "-" + std::to_string(address + count - 1);
      }
      case kFunctionWriteSingle:
        return "write holding register " + std::to_string(address);
      case kFunctionWriteMultiple: {
        const int count = u16_at(pdu + 3);
        return "write holding registers " + std::to_string(address) + "-" +
               std::to_string(address + count - 1);
      }
      default: {
        char buffer[32];
        std::snprintf(buffer, sizeof(buffer), "function 0x%02X", static_cast<unsigned>(function));
        return buffer;
      }
    }
  }

  static WriteRange write_range(const std::uint8_t* pdu, int function) {
    switch (function) {
      case kFunctionWriteSingle:
      case kFunctionMaskWrite:
        return {true, u16_at(pdu + 1), 1};
      case kFunctionWriteMultiple:
        return {true, u16_at(pdu + 1), u16_at(pdu + 3)};
      case kFunctionWriteAndRead:
        return {true, u16_at(pdu + 5), u16_at(pdu + 7)};
      default:
        return {};
    }
  }

  // 0 if the write is allowed, else the exception code to answer with: only
  // the command/count/CRC registers and the staging area are writable, and
  // the command register takes BEGIN, COMMIT or ABORT.
  static int check_write(const WriteRange& w, const std::uint8_t* pdu, int function) {
    const int end = w.address + w.count;
    const bool in_header = w.address >= modbus::kCommandRegister && end <= modbus::kStatusRegister;
    const bool in_staging =
        w.address >= modbus::kStagingBase &&
        end <= modbus::kStagingBase + modbus::kEntryRegisters * static_cast<int>(kMaxTableEntries);
    if (!in_header && !in_staging) {
      return MODBUS_EXCEPTION_ILLEGAL_DATA_ADDRESS;
    }
    if (w.address == modbus::kCommandRegister) {
      int value = -1;
      if (function == kFunctionWriteSingle) {
        value = u16_at(pdu + 3);
      } else if (function == kFunctionWriteMultiple) {
        value = u16_at(pdu + 6);
      }
      if (value < static_cast<int>(modbus::Command::kBegin) ||
          value > static_cast<int>(modbus::Command::kAbort)) {
        return MODBUS_EXCEPTION_ILLEGAL_DATA_VALUE;
      }
    }
    return 0;
  }

  void answer(int fd, const std::uint8_t* query, int length) {
    const int offset = modbus_get_header_length(ctx_);
    const std::uint8_t* pdu = query + offset;
    const int function = pdu[0];
    const std::string what = describe(pdu, function);
    const WriteRange w = write_range(pdu, function);
    const bool staging_write =
        w.writes && w.address + w.count > modbus::kStagingBase && w.address < modbus::kActiveBase;

    if (staging_write && faults_.count_table_frame_and_check_death()) {
      log_line("fault: dying on " + what + " (die-after-table-frames), exit 3");
      ::_exit(3);
    }
    if (faults_.take_no_reply()) {
      log_line("fault: no reply to " + what + " (no-reply)");
      return;
    }
    int code = 0;
    if (faults_.take_exception(code)) {
      log_line("fault: " + modbus::exception_code_name(code) + " to " + what + " (exception)");
      send_reply(fd, capture(query, length, code));
      return;
    }
    if (faults_.take_garbage()) {
      std::vector<std::uint8_t> junk(std::uniform_int_distribution<std::size_t>(8, 40)(rng_));
      for (std::uint8_t& byte : junk) {
        byte = static_cast<std::uint8_t>(std::uniform_int_distribution<int>(0, 255)(rng_));
      }
      log_line("fault: " + std::to_string(junk.size()) + " random bytes in reply to " + what +
               " (garbage)");
      send_reply(fd, junk);
      return;
    }

    if (w.writes) {
      const int refusal = check_write(w, pdu, function);
      if (refusal != 0) {
        log_line("refused " + what + ": " + modbus::exception_code_name(refusal));
        send_reply(fd, capture(query, length, refusal));
        return;
      }
    }
    std::vector<std::uint8_t> reply;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      reply = capture(query, length, 0);
    }
    send_reply(fd, reply);
    if (w.writes) {
      std::lock_guard<std::mutex> lock(mutex_);
      after_write(w);
    }
  }

  // The reply libmodbus would send, built on the capture context.
  std::vector<std::uint8_t> capture(const std::uint8_t* query, int length, int exception) {
    const int rc = exception != 0
                       ? modbus_reply_exception(capture_, query, static_cast<unsigned>(exception))
                       : modbus_reply(capture_, query, length, mapping_);
    if (rc <= 0) {
      if (rc < 0) {
        log_line("building a reply: " + std::string(modbus_strerror(errno)));
      }
      return {};  // RTU broadcast: no reply
    }
    std::vector<std::uint8_t> frame(static_cast<std::size_t>(rc));
    std::size_t got = 0;
    while (got < frame.size()) {
      const ssize_t n = ::read(capture_fds_[1], frame.data() + got, frame.size() - got);
      if (n <= 0) {
        if (n < 0 && errno == EINTR) {
          continue;
        }
        log_line("reading back a reply: " + errno_text(errno));
        return {};
      }
      got += static_cast<std::size_t>(n);
    }
    return frame;
  }

  void send_bytes(int fd, const std::uint8_t* data, std::size_t size) {
    std::size_t sent = 0;
    while (sent < size) {
      const ssize_t n = tcp_ ? ::send(fd, data + sent, size - sent, MSG_NOSIGNAL)
                             : ::write(fd, data + sent, size - sent);
      if (n < 0) {
        if (errno == EINTR) {
          continue;
        }
        if (errno == EAGAIN) {
          std::this_thread::sleep_for(std::chrono::milliseconds(1));
          continue;
        }
        // The client went away; its socket reports it on the next poll.
        return;
      }
      sent += static_cast<std::size_t>(n);
    }
  }

  void send_reply(int fd, const std::vector<std::uint8_t>& frame) {
    if (frame.empty()) {
      return;
    }
    sleep_us(1000LL * faults_.reply_delay_ms());
    const int dribble = faults_.dribble_us();
    if (dribble <= 0) {
      send_bytes(fd, frame.data(), frame.size());
      return;
    }
    // One byte per write, so the client's reader sees the frame in pieces.
    for (std::size_t i = 0; i < frame.size(); ++i) {
      send_bytes(fd, &frame[i], 1);
      if (i + 1 < frame.size()) {
        sleep_us(dribble);
      }
    }
  }

  // Under mutex_: the write is in the mapping; act on what it changed.
  void after_write(const WriteRange& w) {
    const int staging_end =
        modbus::kStagingBase + modbus::kEntryRegisters * static_cast<int>(kMaxTableEntries);
    for (int a = std::max(w.address, modbus::kStagingBase);
         a < std::min(w.address + w.count, staging_end); ++a) {
      staged_written_[static_cast<std::size_t>(a - modbus::kStagingBase)] = true;
    }
    if (w.address <= modbus::kCommandRegister && w.address + w.count > modbus::kCommandRegister) {
      run_command(reg(modbus::kCommandRegister));
    }
  }

  void clear_staging() {
    std::fill(&reg(modbus::kStagedCountRegister), &reg(modbus::kStatusRegister), 0);
    std::fill(&reg(modbus::kStagingBase),
              &reg(modbus::kStagingBase) + modbus::kEntryRegisters * kMaxTableEntries, 0);
    std::fill(staged_written_.begin(), staged_written_.end(), false);
  }

  void set_status(TableStatus status) {
    reg(modbus::kStatusRegister) = static_cast<std::uint16_t>(status);
  }

  void set_active_registers() {
    const TransponderTable active = table_.active();
    reg(modbus::kActiveCountRegister) = static_cast<std::uint16_t>(active.size());
    modbus::put_u32(&reg(modbus::kActiveCrcRegister), table_.active_crc());
    std::uint16_t* base = &reg(modbus::kActiveBase);
    std::fill(base, base + modbus::kEntryRegisters * kMaxTableEntries, 0);
    const std::vector<std::uint16_t> regs = modbus::encode_entries(active);
    std::copy(regs.begin(), regs.end(), base);
  }

  void run_command(std::uint16_t value) {
    switch (static_cast<modbus::Command>(value)) {
      case modbus::Command::kBegin:
        clear_staging();
        transfer_open_ = true;
        set_status(TableStatus::kReady);
        return;
      case modbus::Command::kAbort:
        clear_staging();
        transfer_open_ = false;
        set_status(TableStatus::kAborted);
        log_line("table transfer aborted by the client");
        return;
      case modbus::Command::kCommit:
        commit();
        return;
    }
  }

  void commit() {
    const std::size_t count = reg(modbus::kStagedCountRegister);
    std::uint32_t crc = modbus::get_u32(&reg(modbus::kStagedCrcRegister));
    TableStatus status = TableStatus::kApplied;
    if (!transfer_open_) {
      status = TableStatus::kNoTransfer;
    } else if (count > kMaxTableEntries) {
      status = TableStatus::kTooLarge;
    } else {
      const auto written = staged_written_.begin();
      const bool complete = std::all_of(
          written, written + static_cast<std::ptrdiff_t>(count * modbus::kEntryRegisters),
          [](bool b) { return b; });
      if (!complete) {
        status = TableStatus::kIncomplete;
      } else {
        TransponderTable staged =
            modbus::decode_entries(&reg(modbus::kStagingBase), count * modbus::kEntryRegisters);
        if (faults_.take_corrupt_transfer()) {
          // As if one bit flipped on the way in; an empty table has no data
          // to flip, so its claimed CRC takes the hit instead.
          if (staged.empty()) {
            crc ^= 1U;
          } else {
            staged.front().x_mm ^= 1;
          }
          log_line("fault: corrupting the received table (bad-crc)");
        }
        status = table_.commit(staged, count, crc);
      }
    }
    transfer_open_ = false;
    set_status(status);
    if (status == TableStatus::kApplied) {
      set_active_registers();
      log_line("table applied: " + std::to_string(count) + " entries, CRC " + hex32(crc));
    } else {
      log_line(std::string("table refused: ") + table_status_name(status) + " (" +
               std::to_string(count) + " entries, CRC " + hex32(crc) +
               " claimed); active table unchanged: " + std::to_string(table_.active().size()) +
               " entries, CRC " + hex32(table_.active_crc()));
    }
  }

  UnitServerOptions options_;
  UnitTable& table_;
  FaultPlan& faults_;
  std::mt19937_64 rng_;
  bool tcp_ = true;
  std::string endpoint_;
  std::chrono::steady_clock::time_point start_time_;

  modbus_t* ctx_ = nullptr;
  modbus_t* capture_ = nullptr;
  int capture_fds_[2] = {-1, -1};
  modbus_mapping_t* mapping_ = nullptr;
  int listen_fd_ = -1;
  int rtu_fd_ = -1;
  int stop_fd_ = -1;
  std::vector<int> clients_;
  std::atomic<bool> client_present_{false};
  std::thread thread_;

  std::mutex mutex_;  // mapping_, staged_written_, transfer_open_
  std::vector<bool> staged_written_;
  bool transfer_open_ = false;
};

}  // namespace

std::unique_ptr<UnitServer> make_modbus_unit_server(const UnitServerOptions& options,
                                                    UnitTable& table, FaultPlan& faults) {
  return std::make_unique<ModbusUnitServer>(options, table, faults);
}

}  // namespace lprcal

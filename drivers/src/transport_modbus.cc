// Modbus TCP / RTU client: polls the unit's input block and writes the
// transponder table through the holding registers (docs/protocol.md, Modbus).
//
// libmodbus blocks and its contexts are not thread-safe, so one poll thread
// owns the modbus_t for its whole life: it connects, polls, reconnects, and
// runs the table reads and writes that other threads hand it (a request
// queue answered through std::promise). The event loop only ever touches the
// cycle queue (under the mutex) and the eventfd.

#include "transport_modbus.h"

#include <modbus.h>
#include <sys/eventfd.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <deque>
#include <future>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "lprcal/table_status.h"
#include "modbus_map.h"

namespace lprcal {
namespace {

using Clock = std::chrono::steady_clock;

// Consecutive failed polls (timeouts, broken replies) before the link is
// declared down and reopened (docs/protocol.md).
constexpr int kFailuresBeforeReconnect = 3;
// How long the unit may take to persist a committed table (docs/protocol.md).
constexpr int kCommitTimeoutMs = 5000;

std::string hex32(std::uint32_t value) {
  char buffer[16];
  std::snprintf(buffer, sizeof(buffer), "0x%08X", value);
  return buffer;
}

std::string errno_text(int error) {
  if (error >= MODBUS_ENOBASE) {
    return modbus_strerror(error);
  }
  const char* name = strerrorname_np(error);
  return std::string(std::strerror(error)) + " (" +
         (name != nullptr ? std::string(name) : "errno " + std::to_string(error)) + ")";
}

enum class Failure { kException, kTimeout, kMalformed, kLink };

Failure classify(int error) {
  if (error >= EMBXILFUN && error <= EMBXGTAR) {
    return Failure::kException;
  }
  // An exception reply with a code libmodbus does not know: still a reply.
  if (error == EMBBADEXC) {
    return Failure::kException;
  }
  if (error == ETIMEDOUT) {
    return Failure::kTimeout;
  }
  if (error == EMBBADCRC || error == EMBBADDATA || error == EMBUNKEXC || error == EMBMDATA ||
      error == EMBBADSLAVE) {
    return Failure::kMalformed;
  }
  return Failure::kLink;
}

std::string registers(int first, int count) {
  return std::to_string(first) + "-" + std::to_string(first + count - 1);
}

std::string show_entry(const TableEntry& e) {
  return "{id " + std::to_string(e.transponder) + ", x " + std::to_string(e.x_mm) + " mm, y " +
         std::to_string(e.y_mm) + " mm, height " + std::to_string(e.height_mm) + " mm}";
}

class ModbusTransport final : public Transport {
 public:
  explicit ModbusTransport(const TransportConfig& config) : config_(config) {
    name_ = config_.kind == "modbus-tcp" ? config_.kind + " " + config_.modbus_host + ":" +
                                               std::to_string(config_.modbus_port)
                                         : config_.kind + " " + config_.serial_device;
    // EFD_NONBLOCK: service() drains it without ever blocking the loop.
    event_fd_ = ::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
    if (event_fd_ < 0) {
      throw TransportError(name_ + ": eventfd: " + errno_text(errno));
    }
  }

  ~ModbusTransport() override {
    stop();
    ::close(event_fd_);
  }

  std::string kind() const override { return config_.kind; }

  void start() override {
    check_settings();
    std::lock_guard<std::mutex> lock(mutex_);
    if (started_) {
      return;
    }
    stopping_ = false;
    started_ = true;
    thread_ = std::thread([this] { run(); });
  }

  void stop() override {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (!started_) {
        return;
      }
      stopping_ = true;
    }
    wake_.notify_all();
    thread_.join();
    std::lock_guard<std::mutex> lock(mutex_);
    started_ = false;
  }

  int event_fd() const override { return event_fd_; }

  void service(std::vector<CycleRecord>& out) override {
    std::uint64_t counter = 0;
    // Resets the eventfd; EAGAIN (nothing signalled) is the normal case.
    [[maybe_unused]] const ssize_t n = ::read(event_fd_, &counter, sizeof(counter));
    std::lock_guard<std::mutex> lock(mutex_);
    for (CycleRecord& cycle : queue_) {
      out.push_back(std::move(cycle));
    }
    queue_.clear();
  }

  TransportStatus status() const override {
    std::lock_guard<std::mutex> lock(mutex_);
    return status_;
  }

  void write_table(const TransponderTable& table) override { submit(true, table); }
  TransponderTable read_table() override { return submit(false, {}); }

 private:
  struct Request {
    bool write = false;
    TransponderTable table;
    std::promise<TransponderTable> result;
  };

  void check_settings() const {
    auto bad = [&](const std::string& setting, const std::string& problem) {
      throw TransportError(name_ + ": setting '" + setting + "': " + problem);
    };
    if (config_.kind == "modbus-tcp") {
      if (config_.modbus_host.empty()) {
        bad("modbus_host", "empty");
      }
      if (config_.modbus_port < 1 || config_.modbus_port > 65535) {
        bad("modbus_port", "must be 1 to 65535, got " + std::to_string(config_.modbus_port));
      }
      if (config_.modbus_unit_id < 0 || config_.modbus_unit_id > 255) {
        bad("modbus_unit_id", "must be 0 to 255, got " + std::to_string(config_.modbus_unit_id));
      }
    } else if (config_.kind == "modbus-rtu") {
      if (config_.serial_device.empty()) {
        bad("serial_device", "empty");
      }
      if (config_.serial_baud <= 0) {
        bad("serial_baud", "must be > 0, got " + std::to_string(config_.serial_baud));
      }
      if (config_.serial_parity != 'N' && config_.serial_parity != 'E' &&
          config_.serial_parity != 'O') {
        bad("serial_parity", std::string("must be N, E or O, got '") + config_.serial_parity + "'");
      }
      if (config_.serial_data_bits < 5 || config_.serial_data_bits > 8) {
        bad("serial_data_bits", "must be 5 to 8, got " + std::to_string(config_.serial_data_bits));
      }
      if (config_.serial_stop_bits < 1 || config_.serial_stop_bits > 2) {
        bad("serial_stop_bits", "must be 1 or 2, got " + std::to_string(config_.serial_stop_bits));
      }
      // 0 is the broadcast address, which a server never answers.
      if (config_.modbus_unit_id < 1 || config_.modbus_unit_id > 247) {
        bad("modbus_unit_id", "must be 1 to 247, got " + std::to_string(config_.modbus_unit_id));
      }
    } else {
      bad("kind", "'" + config_.kind + "' is not a Modbus transport");
    }
    if (config_.poll_interval_ms < 1) {
      bad("poll_interval_ms", "must be >= 1, got " + std::to_string(config_.poll_interval_ms));
    }
    if (config_.response_timeout_ms < 1) {
      bad("response_timeout_ms",
          "must be >= 1, got " + std::to_string(config_.response_timeout_ms));
    }
    if (config_.reopen_min_ms < 1 || config_.reopen_max_ms < config_.reopen_min_ms) {
      bad("reopen_min_ms", "need 1 <= reopen_min_ms <= reopen_max_ms, got " +
                               std::to_string(config_.reopen_min_ms) + " and " +
                               std::to_string(config_.reopen_max_ms));
    }
  }

  // Called from any thread but the poll thread.
  TransponderTable submit(bool write, const TransponderTable& table) {
    const char* op = write ? "write table" : "read table";
    auto request = std::make_shared<Request>();
    request->write = write;
    request->table = table;
    std::future<TransponderTable> result = request->result.get_future();
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (!started_ || stopping_) {
        throw TransportError(name_ + ": " + op + ": the transport is not running");
      }
      requests_.push_back(request);
    }
    wake_.notify_all();
    // Every step is bounded by the response timeout, so the poll thread always
    // answers; the bound here only guards against a bug turning into a hang.
    const std::size_t chunks =
        (table.size() + modbus::kEntriesPerChunk - 1) / modbus::kEntriesPerChunk +
        kMaxTableEntries / modbus::kEntriesPerChunk;
    const auto limit = std::chrono::milliseconds(
        static_cast<long long>(2 * chunks + 20) *
            (2LL * config_.response_timeout_ms + config_.poll_interval_ms) +
        5000);
    if (result.wait_for(limit) != std::future_status::ready) {
      throw TransportError(name_ + ": " + op + ": no result within " +
                           std::to_string(limit.count()) + " ms");
    }
    return result.get();
  }

  // ---- poll thread -------------------------------------------------------

  void run() {
    backoff_ms_ = config_.reopen_min_ms;
    next_connect_ = Clock::now();
    next_poll_ = Clock::now();
    for (;;) {
      std::deque<std::shared_ptr<Request>> todo;
      {
        std::unique_lock<std::mutex> lock(mutex_);
        const Clock::time_point wake_at = ctx_ != nullptr ? next_poll_ : next_connect_;
        wake_.wait_until(lock, wake_at, [&] { return stopping_ || !requests_.empty(); });
        if (stopping_) {
          break;
        }
        todo.swap(requests_);
      }
      for (const std::shared_ptr<Request>& request : todo) {
        serve(*request);
      }
      if (ctx_ == nullptr && Clock::now() >= next_connect_) {
        connect_now();
      }
      poll_if_due();
    }

    close_context();
    std::deque<std::shared_ptr<Request>> left;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      left.swap(requests_);
      status_.link_up = false;
    }
    for (const std::shared_ptr<Request>& request : left) {
      request->result.set_exception(std::make_exception_ptr(
          TransportError(name_ + ": " + (request->write ? "write table" : "read table") +
                         ": the transport was stopped")));
    }
  }

  void set_response_timeout(int ms) {
    if (ctx_ != nullptr) {
      const auto t = static_cast<std::uint32_t>(ms);
      modbus_set_response_timeout(ctx_, t / 1000, (t % 1000) * 1000);
      timeout_ms_ = ms;
    }
  }

  void set_timeouts(modbus_t* ctx) {
    timeout_ms_ = config_.response_timeout_ms;
    const auto ms = static_cast<std::uint32_t>(config_.response_timeout_ms);
    modbus_set_response_timeout(ctx, ms / 1000, (ms % 1000) * 1000);
    // Between two bytes of one reply: the same bound, so a reply that stops
    // half-way fails like one that never came.
    modbus_set_byte_timeout(ctx, ms / 1000, (ms % 1000) * 1000);
  }

  bool connect_now() {
    modbus_t* ctx = nullptr;
    if (config_.kind == "modbus-tcp") {
      const std::string port = std::to_string(config_.modbus_port);
      ctx = modbus_new_tcp_pi(config_.modbus_host.c_str(), port.c_str());
    } else {
      ctx =
          modbus_new_rtu(config_.serial_device.c_str(), config_.serial_baud, config_.serial_parity,
                         config_.serial_data_bits, config_.serial_stop_bits);
    }
    if (ctx == nullptr) {
      schedule_reconnect(name_ + ": creating the libmodbus context: " + errno_text(errno));
      return false;
    }
    modbus_set_slave(ctx, config_.modbus_unit_id);
    set_timeouts(ctx);
    if (modbus_connect(ctx) == -1) {
      const int error = errno;
      modbus_free(ctx);
      schedule_reconnect(name_ + ": connect: " + errno_text(error));
      return false;
    }
    ctx_ = ctx;
    consecutive_failures_ = 0;
    settle_ = false;
    // A serial line may hold bytes of an earlier conversation.
    need_flush_ = config_.kind == "modbus-rtu";
    next_poll_ = Clock::now();
    return true;
  }

  void close_context() {
    if (ctx_ != nullptr) {
      modbus_close(ctx_);
      modbus_free(ctx_);
      ctx_ = nullptr;
    }
  }

  void schedule_reconnect(const std::string& why) {
    next_connect_ = Clock::now() + std::chrono::milliseconds(backoff_ms_);
    backoff_ms_ = std::min(backoff_ms_ * 2, config_.reopen_max_ms);
    std::lock_guard<std::mutex> lock(mutex_);
    status_.link_up = false;
    status_.last_error = why;
  }

  void drop_link(const std::string& why) {
    close_context();
    schedule_reconnect(why);
  }

  // The unit answered (data or an exception): the link works.
  void note_reply() {
    consecutive_failures_ = 0;
    backoff_ms_ = config_.reopen_min_ms;
    std::lock_guard<std::mutex> lock(mutex_);
    if (!status_.link_up) {
      status_.link_up = true;
      if (was_up_) {
        ++status_.reopens;
      }
      was_up_ = true;
    }
  }

  std::string describe(int error) const {
    switch (classify(error)) {
      case Failure::kException:
        return error == EMBBADEXC ? std::string("reply with an invalid exception code")
                                  : modbus::exception_code_name(error - MODBUS_ENOBASE);
      case Failure::kTimeout:
        return "no reply within " + std::to_string(timeout_ms_) + " ms";
      case Failure::kMalformed:
        return std::string("malformed reply: ") + modbus_strerror(error);
      case Failure::kLink:
        break;
    }
    return errno_text(error);
  }

  // Counts a failed request and decides about the link. `polling`: a failed
  // poll counts towards the reconnect; a table step reports to its caller.
  void note_failure(const std::string& step, int error, bool polling) {
    const Failure failure = classify(error);
    const std::string message = name_ + ": " + step + ": " + describe(error);
    {
      std::lock_guard<std::mutex> lock(mutex_);
      status_.last_error = message;
      if (failure == Failure::kException || failure == Failure::kTimeout) {
        ++status_.bus_errors;
      } else if (failure == Failure::kMalformed) {
        ++status_.malformed;
      }
    }
    switch (failure) {
      case Failure::kException:
        note_reply();
        return;
      case Failure::kTimeout:
      case Failure::kMalformed:
        // Whatever is left of a late or broken reply must not be read as the
        // answer to the next request.
        need_flush_ = true;
        settle_ = true;
        if (polling && ++consecutive_failures_ >= kFailuresBeforeReconnect) {
          drop_link(message + "; " + std::to_string(kFailuresBeforeReconnect) +
                    " failed polls in a row, reconnecting");
        }
        return;
      case Failure::kLink:
        drop_link(message);
        return;
    }
  }

  void flush_if_needed() {
    if (need_flush_ && ctx_ != nullptr) {
      // RTU frames carry no transaction id: a reply that comes late would be
      // taken as the answer to the next request, and every reply after it
      // too. So after a failure the line is given one response timeout to
      // deliver any stragglers before it is flushed (as libmodbus's own
      // protocol recovery does). TCP matches replies by transaction id.
      if (settle_ && config_.kind == "modbus-rtu") {
        std::this_thread::sleep_for(std::chrono::milliseconds(config_.response_timeout_ms));
      }
      modbus_flush(ctx_);
      need_flush_ = false;
      settle_ = false;
    }
  }

  void poll_if_due() {
    const Clock::time_point now = Clock::now();
    if (ctx_ == nullptr || now < next_poll_) {
      return;
    }
    poll_once();
    next_poll_ += std::chrono::milliseconds(config_.poll_interval_ms);
    // Behind (a slow reply, a table step): poll again at once, never in a burst.
    next_poll_ = std::max(next_poll_, Clock::now());
  }

  void poll_once() {
    flush_if_needed();
    modbus::InputBlock regs{};
    const int rc = modbus_read_input_registers(ctx_, modbus::kInputBlockAddress,
                                               modbus::kInputBlockRegisters, regs.data());
    const int error = errno;
    const double rx_realtime = realtime_now_s();
    const double rx_monotonic = monotonic_now_s();
    if (rc == -1) {
      note_failure("read input registers " +
                       registers(modbus::kInputBlockAddress, modbus::kInputBlockRegisters),
                   error, true);
      return;
    }
    note_reply();
    modbus::DecodedBlock block =
        modbus::decode_input_block(regs.data(), static_cast<std::size_t>(rc));
    if (block.kind == modbus::BlockKind::kEmpty) {
      return;
    }
    if (block.kind == modbus::BlockKind::kMalformed) {
      std::lock_guard<std::mutex> lock(mutex_);
      ++status_.malformed;
      status_.last_error = name_ + ": " + block.problem;
      return;
    }
    if (block.history_slots > 0 &&
        !read_history(block.cycle.cycle, block.history_slots, rx_realtime, rx_monotonic)) {
      return;  // the next poll reads this cycle again and resumes the catch-up
    }
    accept(std::move(block.cycle), rx_realtime, rx_monotonic);
  }

  // The current block holds only the newest cycle: the ones the unit
  // published since the last delivered one, before this poll, are read from
  // its history, oldest first (docs/protocol.md, "The cycle history"). A
  // slot that holds another cycle (the unit dropped that one, or this
  // client is more than the history behind) is left for accept() to count
  // as missed. A cycle read from the history is stamped with the receive
  // time of the poll that found it missing: it was measured before that
  // poll, and so the stamps stay in the cycles' order. False when a read
  // failed without an answer (timeout, broken
  // reply, link lost): the current cycle then waits for the next poll, so
  // the catch-up resumes where it stopped. An exception is an answer: the
  // unit cannot serve that slot, and its cycle is counted as missed.
  bool read_history(std::uint32_t current, int slots, double rx_realtime, double rx_monotonic) {
    std::uint32_t last = 0;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (!have_counter_) {
        return true;
      }
      last = last_counter_;
    }
    const std::uint32_t step = current - last;
    if (step < 2 || step >= 0x80000000U) {
      return true;  // nothing missed, or the unit restarted: its history is not ours
    }
    // The unit holds `current` and the slots - 1 cycles before it.
    const std::uint32_t behind = std::min(step - 1, static_cast<std::uint32_t>(slots - 1));
    for (std::uint32_t wanted = current - behind; wanted != current; ++wanted) {
      if (ctx_ == nullptr) {
        return false;
      }
      flush_if_needed();
      modbus::InputBlock regs{};
      const int address = modbus::history_slot_address(wanted, slots);
      const int rc =
          modbus_read_input_registers(ctx_, address, modbus::kInputBlockRegisters, regs.data());
      const int error = errno;
      if (rc == -1) {
        note_failure("read input registers " + registers(address, modbus::kInputBlockRegisters) +
                         " (history of cycle " + std::to_string(wanted) + ")",
                     error, true);
        if (classify(error) == Failure::kException) {
          continue;
        }
        return false;
      }
      note_reply();
      modbus::DecodedBlock block =
          modbus::decode_input_block(regs.data(), static_cast<std::size_t>(rc));
      if (block.kind == modbus::BlockKind::kMalformed) {
        std::lock_guard<std::mutex> lock(mutex_);
        ++status_.malformed;
        status_.last_error =
            name_ + ": history of cycle " + std::to_string(wanted) + ": " + block.problem;
        continue;
      }
      if (block.kind == modbus::BlockKind::kCycle && block.cycle.cycle == wanted) {
        {
          std::lock_guard<std::mutex> lock(mutex_);
          ++status_.late_cycles;
        }
        accept(std::move(block.cycle), rx_realtime, rx_monotonic);
      }
    }
    return true;
  }

  void accept(CycleRecord cycle, double rx_realtime, double rx_monotonic) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (have_counter_) {
        // Modular: a step across the u32 wrap is a small forward step.
        const std::uint32_t step = cycle.cycle - last_counter_;
        if (step == 0) {
          return;  // the same cycle, read again
        }
        if (step < 0x80000000U) {
          status_.missed_cycles += step - 1;
        } else {
          ++status_.unit_restarts;
          status_.last_error = name_ + ": the unit restarted (cycle counter went back from " +
                               std::to_string(last_counter_) + " to " +
                               std::to_string(cycle.cycle) + ")";
        }
      }
      have_counter_ = true;
      last_counter_ = cycle.cycle;
      cycle.complete = true;
      cycle.lost_ranges = 0;
      cycle.rx_realtime_s = rx_realtime;
      cycle.rx_monotonic_s = rx_monotonic;
      ++status_.cycles;
      status_.ranges += cycle.ranges.size();
      queue_.push_back(std::move(cycle));
    }
    const std::uint64_t one = 1;
    [[maybe_unused]] const ssize_t n = ::write(event_fd_, &one, sizeof(one));
  }

  // ---- table requests (poll thread) -------------------------------------

  void serve(Request& request) {
    const std::string op = request.write ? "write table" : "read table";
    try {
      if (ctx_ == nullptr && !connect_now()) {
        throw TransportError(name_ + ": " + op + ": the link is down (" + status().last_error +
                             ")");
      }
      if (request.write) {
        write_procedure(request.table);
        request.result.set_value({});
      } else {
        request.result.set_value(read_procedure());
      }
    } catch (const TransportError&) {
      request.result.set_exception(std::current_exception());
    }
  }

  void require_link(const std::string& op, const std::string& step) const {
    if (ctx_ == nullptr) {
      throw TransportError(name_ + ": " + op + ": " + step + ": the link was lost (" +
                           status().last_error + ")");
    }
  }

  void fail(const std::string& op, const std::string& step, int error) {
    note_failure(op + ": " + step, error, false);
    throw TransportError(name_ + ": " + op + ": " + step + ": " + describe(error));
  }

  void write_holding(const std::string& op, const std::string& step, int address,
                     const std::uint16_t* values, int count) {
    require_link(op, step);
    flush_if_needed();
    const int rc = count == 1 ? modbus_write_register(ctx_, address, values[0])
                              : modbus_write_registers(ctx_, address, count, values);
    if (rc == -1) {
      fail(op, step, errno);
    }
    note_reply();
  }

  std::vector<std::uint16_t> read_holding(const std::string& op, const std::string& step,
                                          int address, int count) {
    require_link(op, step);
    flush_if_needed();
    std::vector<std::uint16_t> values(static_cast<std::size_t>(count));
    if (modbus_read_registers(ctx_, address, count, values.data()) == -1) {
      fail(op, step, errno);
    }
    note_reply();
    return values;
  }

  void command(const std::string& op, modbus::Command which, const char* label) {
    const auto value = static_cast<std::uint16_t>(which);
    write_holding(op,
                  std::string(label) + " (write holding register " +
                      std::to_string(modbus::kCommandRegister) + ")",
                  modbus::kCommandRegister, &value, 1);
  }

  TransponderTable read_active_entries(const std::string& op, std::size_t count) {
    TransponderTable table;
    table.reserve(count);
    for (std::size_t first = 0; first < count; first += modbus::kEntriesPerChunk) {
      const std::size_t n = std::min(modbus::kEntriesPerChunk, count - first);
      const int address = modbus::kActiveBase + modbus::kEntryRegisters * static_cast<int>(first);
      const int nregs = modbus::kEntryRegisters * static_cast<int>(n);
      const std::vector<std::uint16_t> regs =
          read_holding(op,
                       "active entries " + registers(static_cast<int>(first), static_cast<int>(n)) +
                           " (read holding registers " + registers(address, nregs) + ")",
                       address, nregs);
      const TransponderTable part = modbus::decode_entries(regs.data(), regs.size());
      table.insert(table.end(), part.begin(), part.end());
      poll_if_due();
    }
    return table;
  }

  void write_procedure(const TransponderTable& table) {
    const std::string op = "write table";
    const std::string problem = table_problem(table);
    if (!problem.empty()) {
      throw TransportError(name_ + ": " + op + ": the unit would refuse this table: " + problem);
    }
    const std::uint32_t crc = table_crc(table);
    const std::vector<std::uint16_t> entries = modbus::encode_entries(table);

    bool committed = false;
    try {
      command(op, modbus::Command::kBegin, "BEGIN");
      poll_if_due();
      std::array<std::uint16_t, 3> header{};
      header[0] = static_cast<std::uint16_t>(table.size());
      modbus::put_u32(&header[1], crc);
      write_holding(op,
                    "count and CRC (write holding registers " +
                        registers(modbus::kStagedCountRegister, 3) + ")",
                    modbus::kStagedCountRegister, header.data(), 3);
      for (std::size_t first = 0; first < table.size(); first += modbus::kEntriesPerChunk) {
        poll_if_due();
        const std::size_t n = std::min(modbus::kEntriesPerChunk, table.size() - first);
        const int address =
            modbus::kStagingBase + modbus::kEntryRegisters * static_cast<int>(first);
        const int nregs = modbus::kEntryRegisters * static_cast<int>(n);
        write_holding(op,
                      "staging entries " + registers(static_cast<int>(first), static_cast<int>(n)) +
                          " (write holding registers " + registers(address, nregs) + ")",
                      address, &entries[first * modbus::kEntryRegisters], nregs);
      }
      poll_if_due();
      committed = true;
      command(op, modbus::Command::kCommit, "COMMIT");
    } catch (const TransportError&) {
      // Leave no half transfer staged; the unit drops it on the next BEGIN
      // anyway, so a failing ABORT changes nothing.
      if (!committed && ctx_ != nullptr) {
        flush_if_needed();
        const auto abort = static_cast<std::uint16_t>(modbus::Command::kAbort);
        modbus_write_register(ctx_, modbus::kCommandRegister, abort);
      }
      throw;
    }

    // The unit persists the table (a flash or disk sync) before it answers
    // the next request, so this one read may take longer than a poll.
    set_response_timeout(std::max(config_.response_timeout_ms, kCommitTimeoutMs));
    std::vector<std::uint16_t> state;
    try {
      state = read_holding(op,
                           "status after COMMIT (read holding registers " +
                               registers(modbus::kStatusRegister, 4) + ")",
                           modbus::kStatusRegister, 4);
    } catch (const TransportError&) {
      set_response_timeout(config_.response_timeout_ms);
      throw;
    }
    set_response_timeout(config_.response_timeout_ms);
    const auto status = static_cast<std::uint8_t>(std::min<std::uint16_t>(state[0], 0xFF));
    const std::uint16_t active_count = state[1];
    const std::uint32_t active_crc = modbus::get_u32(&state[2]);
    const std::string unit_table = "the unit's active table has " + std::to_string(active_count) +
                                   " entries, CRC " + hex32(active_crc);
    if (state[0] != static_cast<std::uint16_t>(TableStatus::kApplied)) {
      throw TransportError(name_ + ": " + op + ": COMMIT refused: status " +
                           (state[0] > 0xFF ? "UNKNOWN(" + std::to_string(state[0]) + ")"
                                            : std::string(table_status_name(status))) +
                           " (register " + std::to_string(modbus::kStatusRegister) + " = " +
                           std::to_string(state[0]) + "); " + unit_table);
    }
    if (active_count != table.size() || active_crc != crc) {
      throw TransportError(name_ + ": " + op + ": the unit answered APPLIED but " + unit_table +
                           ", sent " + std::to_string(table.size()) + " entries, CRC " +
                           hex32(crc));
    }
    const TransponderTable back = read_active_entries(op, active_count);
    for (std::size_t k = 0; k < table.size(); ++k) {
      if (!(back[k] == table[k])) {
        throw TransportError(name_ + ": " + op + ": read-back entry " + std::to_string(k) +
                             " differs: sent " + show_entry(table[k]) + ", the unit has " +
                             show_entry(back[k]));
      }
    }
  }

  TransponderTable read_procedure() {
    const std::string op = "read table";
    std::string mismatch;
    // One retry, as for CAN: a commit by someone else between the two reads
    // would otherwise look like corruption.
    for (int attempt = 0; attempt < 2; ++attempt) {
      const std::vector<std::uint16_t> head =
          read_holding(op,
                       "active count and CRC (read holding registers " +
                           registers(modbus::kActiveCountRegister, 3) + ")",
                       modbus::kActiveCountRegister, 3);
      const std::size_t count = head[0];
      const std::uint32_t crc = modbus::get_u32(&head[1]);
      if (count > kMaxTableEntries) {
        throw TransportError(name_ + ": " + op + ": the unit reports " + std::to_string(count) +
                             " active entries, more than " + std::to_string(kMaxTableEntries));
      }
      TransponderTable table = read_active_entries(op, count);
      const std::uint32_t got = table_crc(table);
      if (got == crc) {
        return table;
      }
      mismatch = "the CRC over the " + std::to_string(count) + " entries read is " + hex32(got) +
                 ", the unit reports " + hex32(crc);
    }
    throw TransportError(name_ + ": " + op + ": " + mismatch + " (read twice)");
  }

  TransportConfig config_;
  std::string name_;  // "modbus-tcp HOST:PORT" / "modbus-rtu DEVICE", prefix of every message
  int event_fd_ = -1;

  mutable std::mutex mutex_;
  std::condition_variable wake_;
  bool started_ = false;
  bool stopping_ = false;
  std::deque<CycleRecord> queue_;
  std::deque<std::shared_ptr<Request>> requests_;
  TransportStatus status_;
  bool was_up_ = false;  // the link has been up before: the next up is a reopen
  bool have_counter_ = false;
  std::uint32_t last_counter_ = 0;
  std::thread thread_;

  // Owned by the poll thread alone.
  modbus_t* ctx_ = nullptr;
  bool need_flush_ = false;
  bool settle_ = false;   // the flush waits for late bytes first (RTU)
  int timeout_ms_ = 500;  // the response timeout now set, for messages
  int consecutive_failures_ = 0;
  int backoff_ms_ = 100;
  Clock::time_point next_connect_;
  Clock::time_point next_poll_;
};

}  // namespace

std::unique_ptr<Transport> make_modbus_transport(const TransportConfig& config) {
  return std::make_unique<ModbusTransport>(config);
}

}  // namespace lprcal

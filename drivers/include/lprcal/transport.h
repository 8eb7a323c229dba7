#pragma once
// The seam between the daemon and a bus: one interface, one implementation per
// file (transport_socketcan.cc, transport_modbus.cc, transport_candump.cc),
// chosen by make_transport(). The event loop owns no bus details: it polls
// event_fd() and calls service(); table writes are blocking and run on a
// worker thread.

#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "lprcal/frames.h"

namespace lprcal {

// A bus or peer failure: names the transport, the step and (where there is
// one) the errno or the unit's refusal, in one line.
class TransportError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct TransportConfig {
  std::string kind;                 // "socketcan" | "modbus-tcp" | "modbus-rtu" | "candump"
  std::string source = "<config>";  // where the settings came from, for messages

  // socketcan and candump
  std::string can_interface = "can0";
  std::uint32_t can_base_id = 0x300;
  std::string candump_path;    // candump: the log to replay
  double candump_speed = 0.0;  // candump: 0 = as fast as read, else x real time

  // modbus
  std::string modbus_host = "127.0.0.1";
  int modbus_port = 502;
  std::string serial_device = "/dev/ttyUSB0";
  int serial_baud = 19200;
  char serial_parity = 'E';  // 'N', 'E' or 'O'
  int serial_data_bits = 8;
  int serial_stop_bits = 1;
  int modbus_unit_id = 1;
  int poll_interval_ms = 50;

  // all
  int response_timeout_ms = 500;  // Modbus response / CAN ack timeout
  int reopen_min_ms = 100;        // backoff after a lost link, doubling ...
  int reopen_max_ms = 5000;       // ... up to this
};

struct TransportStatus {
  bool link_up = false;
  std::uint64_t cycles = 0;             // cycles delivered
  std::uint64_t ranges = 0;             // ranges delivered
  std::uint64_t missed_cycles = 0;      // gaps in the unit's cycle counter
  std::uint64_t incomplete_cycles = 0;  // cycles that lost some of their ranges
  std::uint64_t lost_ranges = 0;        // ranges the unit sent that never arrived
  std::uint64_t malformed = 0;          // frames / replies that broke the protocol
  std::uint64_t bus_errors = 0;         // CAN error frames, Modbus exceptions and timeouts
  std::uint64_t reopens = 0;            // times the link was re-established
  std::uint64_t unit_restarts = 0;      // cycle counter went backwards
  std::uint64_t late_cycles = 0;        // Modbus: cycles read from the unit's history
  std::string last_error;               // most recent problem, one line ("" none)
};

class Transport {
 public:
  virtual ~Transport() = default;
  Transport() = default;
  Transport(const Transport&) = delete;
  Transport& operator=(const Transport&) = delete;

  virtual std::string kind() const = 0;
  // Begins receiving. A bus that cannot be reached now is not fatal: the
  // transport retries with backoff and says so in status(). Throws
  // TransportError only for settings that can never work (no such device
  // kind, bad parameters).
  virtual void start() = 0;
  virtual void stop() = 0;
  // Stable for the transport's lifetime; readable when service() has work.
  virtual int event_fd() const = 0;
  // Non-blocking: appends every cycle received so far to `out`, handles
  // link loss and reopening. Safe to call when event_fd() is not readable.
  virtual void service(std::vector<CycleRecord>& out) = 0;
  virtual TransportStatus status() const = 0;
  // True once a finite source (a replayed log) has delivered everything.
  virtual bool finished() const { return false; }

  // Blocking, for a worker thread (may run while the loop calls service()):
  // stages the table, commits it, reads it back and compares. Throws
  // TransportError naming the step and the unit's answer; on any failure the
  // unit keeps its previous table (the protocol guarantees it).
  virtual void write_table(const TransponderTable& table) = 0;
  virtual TransponderTable read_table() = 0;
};

// Throws InputError(config.source, 0, "bus.kind", ...) for a kind this build
// does not have, naming the kinds it has: a missing driver is a config error.
std::unique_ptr<Transport> make_transport(const TransportConfig& config);
std::vector<std::string> built_transport_kinds();

}  // namespace lprcal

#pragma once
// Faults the virtual unit injects on purpose (libmodbus's test server does the
// same): set with --fault at start or `fault SPEC` on the control socket.

#include <cstdint>
#include <mutex>
#include <random>
#include <string>

namespace lprcal {

struct FaultSettings {
  double drop_range_frames = 0.0;  // CAN: probability a RANGE frame is not sent
  double drop_cycles = 0.0;        // probability a whole cycle is not published
  int corrupt_next_transfers = 0;  // flip a byte of the next N received tables -> BAD_CRC
  int reply_delay_ms = 0;          // delay every reply (CAN acks, Modbus replies)
  int bus_off_ms = 0;              // CAN: go silent for this long, once, at bus_off_at_cycle
  std::int64_t bus_off_at_cycle = -1;
  int exception_code = 0;  // Modbus: answer the next exception_count requests with this
  int exception_count = 0;
  int no_reply_count = 0;  // Modbus: ignore the next N requests (client times out)
  int garbage_count = 0;   // Modbus: answer the next N requests with random bytes
  int dribble_us = 0;      // Modbus: send replies one byte at a time, this far apart
  int die_after_table_frames =
      -1;  // exit(3) abruptly after receiving this many staging frames/writes
  std::uint64_t seed = 1;
};

// Thread-safe holder: the player, the transport servers and the control
// socket share one.
class FaultPlan {
 public:
  // Parses "name=value" (e.g. "drop-cycles=0.05", "exception=4:3",
  // "bus-off=500@120", "bad-crc", "clear") into the settings; throws
  // std::invalid_argument with a one-line message naming the bad part.
  void apply(const std::string& spec);
  FaultSettings snapshot() const;

  // Consuming queries (each decrements its counter when it fires).
  bool drop_range_frame();
  bool drop_cycle();
  bool take_corrupt_transfer();
  bool take_exception(int& code);
  bool take_no_reply();
  bool take_garbage();
  int reply_delay_ms() const;
  int dribble_us() const;
  // Returns the silence in ms if the bus-off fault fires at this cycle.
  int take_bus_off(std::int64_t cycle);
  // Counts a received staging frame/write; true when the unit must die now.
  bool count_table_frame_and_check_death();
  // How many faults have fired so far (every consuming query that fired).
  std::uint64_t fired() const;

 private:
  mutable std::mutex mutex_;
  FaultSettings settings_;
  std::mt19937_64 rng_{1};
  int table_frames_seen_ = 0;
  std::uint64_t fired_ = 0;
};

}  // namespace lprcal

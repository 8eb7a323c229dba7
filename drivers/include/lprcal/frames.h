#pragma once
// What travels between the measuring unit and lprcal, independent of the bus:
// ranges grouped by cycle, and the transponder table (docs/protocol.md).

#include <cstdint>
#include <string>
#include <vector>

namespace lprcal {

// Error codes of the unit's distance packet.
enum class RangeError : std::uint8_t {
  kValid = 0x00,
  kNoPeak = 0x01,
  kPeakTooLow = 0x02,
  kImplausibleSpeed = 0x04,
  kBotched = 0x05,
};

inline constexpr std::int8_t kLevelNotReported = -128;
inline constexpr std::uint32_t kNoDistance = 0xFFFFFF;
inline constexpr std::uint16_t kNoTransponder = 0xFFFF;
inline constexpr std::size_t kMaxTableEntries = 4096;

struct RangeRecord {
  std::uint16_t transponder = 0;
  std::uint32_t distance_mm = 0;  // kNoDistance when the unit had none
  std::int8_t level_db = kLevelNotReported;
  std::uint8_t error = 0;

  bool operator==(const RangeRecord&) const = default;
};

// One measurement cycle as it arrived: the unit's counter, the ranges, and
// the PC's receive time (stamped when the cycle was complete).
struct CycleRecord {
  std::uint32_t cycle = 0;
  std::vector<RangeRecord> ranges;
  bool complete = true;           // false: some ranges of the cycle were lost on the bus
  std::uint32_t lost_ranges = 0;  // how many (when the protocol can tell)
  double rx_realtime_s = 0.0;     // CLOCK_REALTIME at receipt
  double rx_monotonic_s = 0.0;    // CLOCK_MONOTONIC at receipt
};

struct TableEntry {
  std::uint16_t transponder = 0;
  std::int32_t x_mm = 0;
  std::int32_t y_mm = 0;
  std::int32_t height_mm = 0;

  bool operator==(const TableEntry&) const = default;
};

using TransponderTable = std::vector<TableEntry>;

// The canonical serialisation: entries in the given order, 14 bytes each,
// little-endian (id u16, x i32, y i32, height i32).
std::vector<std::uint8_t> serialize_table(const TransponderTable& table);
// Inverse of serialize_table; throws std::invalid_argument if the size is not a multiple of 14.
TransponderTable deserialize_table(const std::vector<std::uint8_t>& bytes);
// CRC-32/ISO-HDLC over the canonical serialisation (0 for the empty table).
std::uint32_t table_crc(const TransponderTable& table);
std::uint32_t crc32(const std::uint8_t* data, std::size_t size, std::uint32_t crc = 0);
// "" if the table is one the unit accepts (ids 1..65534, strictly ascending,
// at most kMaxTableEntries), else a one-line reason naming the first bad entry.
std::string table_problem(const TransponderTable& table);

// Current time on both clocks, for stamping received cycles.
double realtime_now_s();
double monotonic_now_s();

}  // namespace lprcal

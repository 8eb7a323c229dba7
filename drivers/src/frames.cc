#include "lprcal/frames.h"

#include <time.h>

#include <array>
#include <stdexcept>

namespace lprcal {
namespace {

constexpr std::size_t kEntryBytes = 14;

void put_u16(std::vector<std::uint8_t>& out, std::uint16_t v) {
  out.push_back(static_cast<std::uint8_t>(v & 0xFF));
  out.push_back(static_cast<std::uint8_t>(v >> 8));
}

void put_i32(std::vector<std::uint8_t>& out, std::int32_t value) {
  const auto v = static_cast<std::uint32_t>(value);
  for (int shift = 0; shift < 32; shift += 8) {
    out.push_back(static_cast<std::uint8_t>((v >> shift) & 0xFF));
  }
}

std::int32_t get_i32(const std::uint8_t* p) {
  const std::uint32_t v =
      static_cast<std::uint32_t>(p[0]) | (static_cast<std::uint32_t>(p[1]) << 8) |
      (static_cast<std::uint32_t>(p[2]) << 16) | (static_cast<std::uint32_t>(p[3]) << 24);
  return static_cast<std::int32_t>(v);
}

std::array<std::uint32_t, 256> make_crc_table() {
  std::array<std::uint32_t, 256> table{};
  for (std::uint32_t i = 0; i < 256; ++i) {
    std::uint32_t c = i;
    for (int k = 0; k < 8; ++k) {
      c = (c & 1U) != 0 ? 0xEDB88320U ^ (c >> 1) : c >> 1;
    }
    table[i] = c;
  }
  return table;
}

double clock_seconds(clockid_t clock) {
  timespec ts{};
  clock_gettime(clock, &ts);
  return static_cast<double>(ts.tv_sec) + static_cast<double>(ts.tv_nsec) * 1e-9;
}

}  // namespace

std::vector<std::uint8_t> serialize_table(const TransponderTable& table) {
  std::vector<std::uint8_t> out;
  out.reserve(table.size() * kEntryBytes);
  for (const TableEntry& e : table) {
    put_u16(out, e.transponder);
    put_i32(out, e.x_mm);
    put_i32(out, e.y_mm);
    put_i32(out, e.height_mm);
  }
  return out;
}

TransponderTable deserialize_table(const std::vector<std::uint8_t>& bytes) {
  if (bytes.size() % kEntryBytes != 0) {
    throw std::invalid_argument("table data of " + std::to_string(bytes.size()) +
                                " bytes is not a whole number of 14-byte entries");
  }
  TransponderTable table(bytes.size() / kEntryBytes);
  for (std::size_t i = 0; i < table.size(); ++i) {
    const std::uint8_t* p = bytes.data() + i * kEntryBytes;
    table[i].transponder = static_cast<std::uint16_t>(p[0] | (p[1] << 8));
    table[i].x_mm = get_i32(p + 2);
    table[i].y_mm = get_i32(p + 6);
    table[i].height_mm = get_i32(p + 10);
  }
  return table;
}

std::uint32_t crc32(const std::uint8_t* data, std::size_t size, std::uint32_t crc) {
  static const std::array<std::uint32_t, 256> table = make_crc_table();
  crc = ~crc;
  for (std::size_t i = 0; i < size; ++i) {
    crc = table[(crc ^ data[i]) & 0xFFU] ^ (crc >> 8);
  }
  return ~crc;
}

std::uint32_t table_crc(const TransponderTable& table) {
  if (table.empty()) {
    return 0;
  }
  const std::vector<std::uint8_t> bytes = serialize_table(table);
  return crc32(bytes.data(), bytes.size());
}

std::string table_problem(const TransponderTable& table) {
  if (table.size() > kMaxTableEntries) {
    return "table has " + std::to_string(table.size()) + " entries, the unit holds at most " +
           std::to_string(kMaxTableEntries);
  }
  for (std::size_t i = 0; i < table.size(); ++i) {
    const std::uint16_t id = table[i].transponder;
    if (id == 0 || id == kNoTransponder) {
      return "entry " + std::to_string(i) + ": transponder id " + std::to_string(id) +
             " is reserved";
    }
    if (i > 0 && id <= table[i - 1].transponder) {
      return "entry " + std::to_string(i) + ": transponder id " + std::to_string(id) +
             " is not above the previous id " + std::to_string(table[i - 1].transponder);
    }
  }
  return "";
}

double realtime_now_s() {
  return clock_seconds(CLOCK_REALTIME);
}
double monotonic_now_s() {
  return clock_seconds(CLOCK_MONOTONIC);
}

}  // namespace lprcal

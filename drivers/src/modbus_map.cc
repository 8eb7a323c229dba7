#include "modbus_map.h"

#include <cstdio>
#include <stdexcept>

namespace lprcal::modbus {
namespace {

constexpr int kCounterRegister = 0;  // 0-1
constexpr int kCountRegister = 2;
constexpr int kVersionRegister = 3;
constexpr int kUnitTimeRegister = 4;  // 4-5
constexpr int kFirstSlotRegister = 8;

std::string hex(unsigned value) {
  char buffer[16];
  std::snprintf(buffer, sizeof(buffer), "0x%02X", value);
  return buffer;
}

}  // namespace

InputBlock encode_input_block(const CycleRecord& cycle, std::uint32_t unit_time_ms,
                              std::uint16_t history_slots) {
  if (cycle.ranges.size() > kMaxRangesPerCycle) {
    throw std::invalid_argument(
        "cycle " + std::to_string(cycle.cycle) + " has " + std::to_string(cycle.ranges.size()) +
        " ranges, the Modbus input block carries at most " + std::to_string(kMaxRangesPerCycle));
  }
  InputBlock regs{};
  put_u32(&regs[kCounterRegister], cycle.cycle);
  regs[kCountRegister] = static_cast<std::uint16_t>(cycle.ranges.size());
  regs[kVersionRegister] = kProtocolVersion;
  put_u32(&regs[kUnitTimeRegister], unit_time_ms);
  regs[kHistoryDepthRegister] = history_slots;
  for (std::size_t k = 0; k < cycle.ranges.size(); ++k) {
    const RangeRecord& r = cycle.ranges[k];
    if (r.distance_mm > kNoDistance) {
      throw std::invalid_argument("cycle " + std::to_string(cycle.cycle) + " range " +
                                  std::to_string(k) + ": distance " +
                                  std::to_string(r.distance_mm) + " mm is above 0xFFFFFF");
    }
    std::uint16_t* slot = &regs[kFirstSlotRegister + kRangeSlotRegisters * k];
    slot[0] = r.transponder;
    put_u32(&slot[1], r.distance_mm);
    // i16 on the wire: the sign extension of the i8 level.
    slot[3] = static_cast<std::uint16_t>(static_cast<std::int16_t>(r.level_db));
    slot[4] = r.error;
  }
  return regs;
}

DecodedBlock decode_input_block(const std::uint16_t* regs, std::size_t count) {
  DecodedBlock out;
  if (count != static_cast<std::size_t>(kInputBlockRegisters)) {
    out.problem = "input block of " + std::to_string(count) + " registers, expected " +
                  std::to_string(kInputBlockRegisters);
    return out;
  }
  const std::uint16_t version = regs[kVersionRegister];
  if (version == kNoCycleYet) {
    out.kind = BlockKind::kEmpty;
    return out;
  }
  if (version != kProtocolVersion) {
    out.problem = "input register 3: protocol version " + std::to_string(version) +
                  ", this lprcal speaks version " + std::to_string(kProtocolVersion);
    return out;
  }
  const std::uint16_t n = regs[kCountRegister];
  if (n > kMaxRangesPerCycle) {
    out.problem = "input register 2: " + std::to_string(n) + " ranges, at most " +
                  std::to_string(kMaxRangesPerCycle) + " fit the block";
    return out;
  }
  out.cycle.cycle = get_u32(&regs[kCounterRegister]);
  out.unit_time_ms = get_u32(&regs[kUnitTimeRegister]);
  out.history_slots = regs[kHistoryDepthRegister];
  if (out.history_slots > kHistorySlots) {
    out.problem = "input register 6: a history of " + std::to_string(out.history_slots) +
                  " cycles, at most " + std::to_string(kHistorySlots) + " fit the registers";
    return out;
  }
  out.cycle.ranges.resize(n);
  for (std::size_t k = 0; k < n; ++k) {
    const int base = kFirstSlotRegister + kRangeSlotRegisters * static_cast<int>(k);
    const std::uint16_t* slot = &regs[base];
    const std::string where = "input registers " + std::to_string(base) + "-" +
                              std::to_string(base + kRangeSlotRegisters - 1) + " (range " +
                              std::to_string(k) + " of cycle " + std::to_string(out.cycle.cycle) +
                              "): ";
    RangeRecord& r = out.cycle.ranges[k];
    r.transponder = slot[0];
    if (r.transponder == 0 || r.transponder == kNoTransponder) {
      out.problem = where + "transponder id " + std::to_string(r.transponder) + " is reserved";
      return out;
    }
    r.distance_mm = get_u32(&slot[1]);
    if (r.distance_mm > kNoDistance) {
      out.problem = where + "distance " + std::to_string(r.distance_mm) + " mm is above 0xFFFFFF";
      return out;
    }
    const auto level = static_cast<std::int16_t>(slot[3]);
    if (level < -128 || level > 127) {
      out.problem = where + "level " + std::to_string(level) + " dB is outside -128..127";
      return out;
    }
    r.level_db = static_cast<std::int8_t>(level);
    if (slot[4] > 0xFF) {
      out.problem = where + "error code " + std::to_string(slot[4]) + " is above 255";
      return out;
    }
    r.error = static_cast<std::uint8_t>(slot[4]);
    if (r.distance_mm == kNoDistance && r.error == 0) {
      out.problem = where + "a valid range without a distance";
      return out;
    }
  }
  out.kind = BlockKind::kCycle;
  return out;
}

std::vector<std::uint16_t> encode_entries(const TableEntry* entries, std::size_t count) {
  std::vector<std::uint16_t> regs(count * kEntryRegisters);
  for (std::size_t i = 0; i < count; ++i) {
    std::uint16_t* e = &regs[i * kEntryRegisters];
    e[0] = entries[i].transponder;
    put_u32(&e[1], static_cast<std::uint32_t>(entries[i].x_mm));
    put_u32(&e[3], static_cast<std::uint32_t>(entries[i].y_mm));
    put_u32(&e[5], static_cast<std::uint32_t>(entries[i].height_mm));
  }
  return regs;
}

TransponderTable decode_entries(const std::uint16_t* regs, std::size_t count) {
  if (count % kEntryRegisters != 0) {
    throw std::invalid_argument(std::to_string(count) +
                                " registers are not a whole number of 7-register entries");
  }
  TransponderTable table(count / kEntryRegisters);
  for (std::size_t i = 0; i < table.size(); ++i) {
    const std::uint16_t* e = &regs[i * kEntryRegisters];
    table[i].transponder = e[0];
    table[i].x_mm = static_cast<std::int32_t>(get_u32(&e[1]));
    table[i].y_mm = static_cast<std::int32_t>(get_u32(&e[3]));
    table[i].height_mm = static_cast<std::int32_t>(get_u32(&e[5]));
  }
  return table;
}

std::string exception_code_name(int code) {
  const auto c = static_cast<unsigned>(code);
  switch (code) {
    case 0x01:
      return "illegal function (exception 0x01)";
    case 0x02:
      return "illegal data address (exception 0x02)";
    case 0x03:
      return "illegal data value (exception 0x03)";
    case 0x04:
      return "server device failure (exception 0x04)";
    case 0x05:
      return "acknowledge (exception 0x05)";
    case 0x06:
      return "server busy (exception 0x06)";
    case 0x08:
      return "memory parity error (exception 0x08)";
    case 0x0A:
      return "gateway path unavailable (exception 0x0A)";
    case 0x0B:
      return "gateway target failed to respond (exception 0x0B)";
    default:
      return "exception " + hex(c);
  }
}

}  // namespace lprcal::modbus

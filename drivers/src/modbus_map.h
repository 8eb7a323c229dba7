#pragma once
// The Modbus register map of docs/protocol.md as pure functions: the input
// block (one cycle in 88 input registers) and the table entries (7 holding
// registers each). Both the transport and lpr-unit use these, so the two
// sides cannot disagree about a layout.

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "lprcal/frames.h"

namespace lprcal::modbus {

// Input registers (function 0x04).
inline constexpr int kInputBlockAddress = 0;
inline constexpr int kInputBlockRegisters = 88;
inline constexpr int kRangeSlotRegisters = 5;
inline constexpr std::size_t kMaxRangesPerCycle = 16;
inline constexpr std::uint16_t kProtocolVersion = 1;
// Register 3 holds 0 until the unit has measured its first cycle since it
// started; such a block carries no cycle and the client skips it.
inline constexpr std::uint16_t kNoCycleYet = 0;
// The cycle history (docs/protocol.md, "The cycle history"): the unit keeps
// its last kHistorySlots cycles, cycle c in the 88-register slot c mod
// kHistorySlots from kHistoryAddress on, and names the depth in register 6
// of the current block (0: a unit without history). A client that finds a
// gap in the counters reads the cycles it missed from there, so a poll that
// came late loses nothing.
inline constexpr int kHistoryDepthRegister = 6;
inline constexpr int kHistoryAddress = 4096;
inline constexpr int kHistorySlots = 512;
inline constexpr int kHistoryEnd = kHistoryAddress + kHistorySlots * kInputBlockRegisters;
inline int history_slot_address(std::uint32_t counter, int slots) {
  return kHistoryAddress +
         static_cast<int>(counter % static_cast<std::uint32_t>(slots)) * kInputBlockRegisters;
}

// Holding registers.
inline constexpr int kCommandRegister = 1000;
inline constexpr int kStagedCountRegister = 1001;
inline constexpr int kStagedCrcRegister = 1002;  // 1002-1003
inline constexpr int kStatusRegister = 1004;
inline constexpr int kActiveCountRegister = 1005;
inline constexpr int kActiveCrcRegister = 1006;  // 1006-1007
inline constexpr int kStagingBase = 4096;
inline constexpr int kActiveBase = 36864;
inline constexpr int kEntryRegisters = 7;
inline constexpr std::size_t kEntriesPerChunk = 17;  // 119 registers, under the 123 of 0x10
inline constexpr int kHoldingFirst = kCommandRegister;
inline constexpr int kHoldingEnd = kActiveBase + kEntryRegisters * 4096;  // one past the last

enum class Command : std::uint16_t { kBegin = 1, kCommit = 2, kAbort = 3 };

using InputBlock = std::array<std::uint16_t, kInputBlockRegisters>;

// 32-bit values are two registers, high word first.
inline void put_u32(std::uint16_t* regs, std::uint32_t value) {
  regs[0] = static_cast<std::uint16_t>(value >> 16);
  regs[1] = static_cast<std::uint16_t>(value & 0xFFFFU);
}
inline std::uint32_t get_u32(const std::uint16_t* regs) {
  return (static_cast<std::uint32_t>(regs[0]) << 16) | regs[1];
}

// Throws std::invalid_argument (naming the cycle) for a cycle the block
// cannot carry: more than 16 ranges, a distance above 0xFFFFFF.
// `history_slots` goes to register 6 (0: no history).
InputBlock encode_input_block(const CycleRecord& cycle, std::uint32_t unit_time_ms,
                              std::uint16_t history_slots = 0);

enum class BlockKind { kCycle, kEmpty, kMalformed };
struct DecodedBlock {
  BlockKind kind = BlockKind::kMalformed;
  CycleRecord cycle;  // kCycle: counter and ranges (no receive times)
  std::uint32_t unit_time_ms = 0;
  int history_slots = 0;  // register 6: how many past cycles the unit keeps
  std::string problem;    // kMalformed: one line naming the register
};
DecodedBlock decode_input_block(const std::uint16_t* regs, std::size_t count);

// Entries as staging/active registers: id, x (2), y (2), height (2).
std::vector<std::uint16_t> encode_entries(const TableEntry* entries, std::size_t count);
inline std::vector<std::uint16_t> encode_entries(const TransponderTable& table) {
  return encode_entries(table.data(), table.size());
}
// `count` registers, a multiple of 7 (else std::invalid_argument).
TransponderTable decode_entries(const std::uint16_t* regs, std::size_t count);

// "illegal data address (exception 0x02)", as docs/protocol.md names them;
// "exception 0x0B" for codes it does not name.
std::string exception_code_name(int code);

}  // namespace lprcal::modbus

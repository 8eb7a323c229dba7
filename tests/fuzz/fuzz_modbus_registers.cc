// The Modbus register map (docs/protocol.md, drivers/src/modbus_map.h): the
// input block decoder and the table entry decoder on arbitrary registers (the
// unit's reply as libmodbus hands it over). Every block is a cycle, empty or
// malformed with a reason; a cycle it accepts obeys the protocol's rules and
// encodes back to the same registers.

#include <cstring>
#include <stdexcept>
#include <vector>

#include "fuzz_target.h"
#include "modbus_map.h"

LPRCAL_FUZZ_TARGET(modbus_registers) {
  using lprcal::fuzz::fuzz_check;
  namespace modbus = lprcal::modbus;
  std::vector<std::uint16_t> regs(size / 2);
  if (!regs.empty()) {
    std::memcpy(regs.data(), data, regs.size() * 2);
  }
  const modbus::DecodedBlock block = modbus::decode_input_block(regs.data(), regs.size());
  switch (block.kind) {
    case modbus::BlockKind::kMalformed:
      fuzz_check(!block.problem.empty(), "a malformed block says why");
      break;
    case modbus::BlockKind::kEmpty:
      fuzz_check(regs.size() == modbus::kInputBlockRegisters && regs[3] == modbus::kNoCycleYet,
                 "only version 0 is an empty block");
      break;
    case modbus::BlockKind::kCycle: {
      fuzz_check(block.cycle.ranges.size() <= modbus::kMaxRangesPerCycle, "at most 16 ranges");
      for (const lprcal::RangeRecord& r : block.cycle.ranges) {
        fuzz_check(r.transponder != 0 && r.transponder != lprcal::kNoTransponder,
                   "no reserved transponder id");
        fuzz_check(r.distance_mm <= lprcal::kNoDistance, "distance fits 24 bits");
        fuzz_check(r.distance_mm != lprcal::kNoDistance || r.error != 0,
                   "no valid range without a distance");
      }
      const modbus::InputBlock again = modbus::encode_input_block(
          block.cycle, block.unit_time_ms, static_cast<std::uint16_t>(block.history_slots));
      const modbus::DecodedBlock twice = modbus::decode_input_block(again.data(), again.size());
      fuzz_check(twice.kind == modbus::BlockKind::kCycle &&
                     twice.cycle.cycle == block.cycle.cycle &&
                     twice.cycle.ranges == block.cycle.ranges,
                 "an accepted cycle encodes and decodes to itself");
      break;
    }
  }
  try {
    const lprcal::TransponderTable table = modbus::decode_entries(regs.data(), regs.size());
    fuzz_check(modbus::encode_entries(table) == regs, "table entries encode back to the registers");
  } catch (const std::invalid_argument&) {
    fuzz_check(regs.size() % modbus::kEntryRegisters != 0, "only a partial entry is refused");
  }
  return 0;
}

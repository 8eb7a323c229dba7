// The Modbus register layout (docs/protocol.md, Modbus), without a bus.

#include <gtest/gtest.h>

#include <stdexcept>
#include <vector>

#include "modbus_map.h"

namespace lprcal {
namespace {

using modbus::BlockKind;
using modbus::InputBlock;

CycleRecord sample_cycle(std::size_t ranges) {
  CycleRecord cycle;
  cycle.cycle = 0x12345678U;
  for (std::size_t k = 0; k < ranges; ++k) {
    cycle.ranges.push_back(
        {static_cast<std::uint16_t>(k + 1), static_cast<std::uint32_t>(1000 * k + 70000),
         static_cast<std::int8_t>(-40 - static_cast<int>(k)), static_cast<std::uint8_t>(k % 3)});
  }
  return cycle;
}

TEST(ModbusInputBlock, LayoutIsHighWordFirst) {
  CycleRecord cycle;
  cycle.cycle = 0x00010002U;
  cycle.ranges = {{0x0203, 0x00ABCDEFU, -128, 5}};
  const InputBlock regs = modbus::encode_input_block(cycle, 0x11112222U);
  EXPECT_EQ(regs[0], 0x0001);
  EXPECT_EQ(regs[1], 0x0002);
  EXPECT_EQ(regs[2], 1);  // N
  EXPECT_EQ(regs[3], 1);  // version
  EXPECT_EQ(regs[4], 0x1111);
  EXPECT_EQ(regs[5], 0x2222);
  EXPECT_EQ(regs[6], 0);
  EXPECT_EQ(regs[7], 0);
  EXPECT_EQ(regs[8], 0x0203);
  EXPECT_EQ(regs[9], 0x00AB);
  EXPECT_EQ(regs[10], 0xCDEF);
  EXPECT_EQ(regs[11], 0xFF80);  // -128 as i16
  EXPECT_EQ(regs[12], 5);
  for (std::size_t i = 13; i < regs.size(); ++i) {
    EXPECT_EQ(regs[i], 0) << "register " << i;
  }
}

TEST(ModbusInputBlock, RoundTripsUpTo16Ranges) {
  for (const std::size_t n : {0U, 1U, 7U, 16U}) {
    const CycleRecord cycle = sample_cycle(n);
    const InputBlock regs = modbus::encode_input_block(cycle, 42);
    const modbus::DecodedBlock back = modbus::decode_input_block(regs.data(), regs.size());
    ASSERT_EQ(back.kind, BlockKind::kCycle) << back.problem;
    EXPECT_EQ(back.cycle.cycle, cycle.cycle);
    EXPECT_EQ(back.cycle.ranges, cycle.ranges);
    EXPECT_EQ(back.unit_time_ms, 42U);
  }
}

TEST(ModbusInputBlock, RefusesMoreThan16Ranges) {
  try {
    modbus::encode_input_block(sample_cycle(17), 0);
    FAIL() << "no error";
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(),
                 "cycle 305419896 has 17 ranges, the Modbus input block carries at most 16");
  }
}

TEST(ModbusInputBlock, AllZerosIsNoCycleYet) {
  const InputBlock regs{};
  EXPECT_EQ(modbus::decode_input_block(regs.data(), regs.size()).kind, BlockKind::kEmpty);
}

std::string problem_of(const InputBlock& regs) {
  const modbus::DecodedBlock block = modbus::decode_input_block(regs.data(), regs.size());
  EXPECT_EQ(block.kind, BlockKind::kMalformed);
  return block.problem;
}

TEST(ModbusInputBlock, NamesWhatIsMalformed) {
  const InputBlock good = modbus::encode_input_block(sample_cycle(2), 0);

  InputBlock regs = good;
  regs[3] = 2;
  EXPECT_EQ(problem_of(regs), "input register 3: protocol version 2, this lprcal speaks version 1");

  regs = good;
  regs[2] = 17;
  EXPECT_EQ(problem_of(regs), "input register 2: 17 ranges, at most 16 fit the block");

  regs = good;
  regs[13] = 0xFFFF;  // range 1's transponder
  EXPECT_EQ(problem_of(regs),
            "input registers 13-17 (range 1 of cycle 305419896): transponder id 65535 is reserved");

  regs = good;
  regs[9] = 0x0100;  // range 0's distance high word
  EXPECT_EQ(problem_of(regs),
            "input registers 8-12 (range 0 of cycle 305419896): distance 16781680 mm is above "
            "0xFFFFFF");

  regs = good;
  regs[11] = 200;
  EXPECT_EQ(problem_of(regs),
            "input registers 8-12 (range 0 of cycle 305419896): level 200 dB is outside -128..127");

  regs = good;
  regs[12] = 256;
  EXPECT_EQ(problem_of(regs),
            "input registers 8-12 (range 0 of cycle 305419896): error code 256 is above 255");

  const modbus::DecodedBlock short_block = modbus::decode_input_block(good.data(), 87);
  EXPECT_EQ(short_block.kind, BlockKind::kMalformed);
  EXPECT_EQ(short_block.problem, "input block of 87 registers, expected 88");
}

TEST(ModbusInputBlock, Register6NamesTheHistoryDepth) {
  const InputBlock regs = modbus::encode_input_block(sample_cycle(3), 7, 512);
  EXPECT_EQ(regs[6], 512);
  EXPECT_EQ(regs[7], 0);
  const modbus::DecodedBlock back = modbus::decode_input_block(regs.data(), regs.size());
  ASSERT_EQ(back.kind, BlockKind::kCycle) << back.problem;
  EXPECT_EQ(back.history_slots, 512);
  // An older unit: 0, no history.
  const InputBlock old = modbus::encode_input_block(sample_cycle(3), 7);
  EXPECT_EQ(modbus::decode_input_block(old.data(), old.size()).history_slots, 0);
  InputBlock deep = regs;
  deep[6] = 513;
  EXPECT_EQ(problem_of(deep),
            "input register 6: a history of 513 cycles, at most 512 fit the "
            "registers");
}

TEST(ModbusMap, HistorySlotsTileTheRingAfterTheCurrentBlock) {
  EXPECT_EQ(modbus::history_slot_address(0, 512), 4096);
  EXPECT_EQ(modbus::history_slot_address(1, 512), 4096 + 88);
  EXPECT_EQ(modbus::history_slot_address(511, 512), 4096 + 88 * 511);
  EXPECT_EQ(modbus::history_slot_address(512, 512), 4096);
  // Across the u32 wrap the ring stays in step with a power-of-two depth.
  EXPECT_EQ(modbus::history_slot_address(0xFFFFFFFFU, 512), 4096 + 88 * 511);
  EXPECT_EQ(modbus::history_slot_address(7, 5), 4096 + 88 * 2);
  // The whole ring fits the 16-bit register address space.
  EXPECT_EQ(modbus::kHistoryEnd, 49152);
  EXPECT_LE(modbus::kHistoryEnd, 65536);
  EXPECT_GT(modbus::kHistoryAddress, modbus::kInputBlockRegisters);
}

TEST(ModbusEntries, SevenRegistersHighWordFirst) {
  const TransponderTable table = {{0x0102, -2, 0x00030004, 0x7FFF0000}};
  const std::vector<std::uint16_t> regs = modbus::encode_entries(table);
  const std::vector<std::uint16_t> expected = {0x0102, 0xFFFF, 0xFFFE, 0x0003,
                                               0x0004, 0x7FFF, 0x0000};
  EXPECT_EQ(regs, expected);
}

TEST(ModbusEntries, RoundTrip) {
  const TransponderTable table = {{1, -2147483647 - 1, 2147483647, 0}, {65534, -1, 1, -11000}};
  const std::vector<std::uint16_t> regs = modbus::encode_entries(table);
  EXPECT_EQ(modbus::decode_entries(regs.data(), regs.size()), table);
  EXPECT_THROW(modbus::decode_entries(regs.data(), 13), std::invalid_argument);
}

TEST(ModbusMap, CapacitiesFitTheProtocol) {
  // 4096 staged entries end before the active area, which ends at 65536.
  EXPECT_LE(modbus::kStagingBase + modbus::kEntryRegisters * 4096, modbus::kActiveBase);
  EXPECT_EQ(modbus::kHoldingEnd, 65536);
  // A chunk of 17 entries is 119 registers: within one write (123) and one read (125).
  EXPECT_EQ(modbus::kEntriesPerChunk * modbus::kEntryRegisters, 119U);
}

TEST(ModbusMap, ExceptionNames) {
  EXPECT_EQ(modbus::exception_code_name(1), "illegal function (exception 0x01)");
  EXPECT_EQ(modbus::exception_code_name(2), "illegal data address (exception 0x02)");
  EXPECT_EQ(modbus::exception_code_name(3), "illegal data value (exception 0x03)");
  EXPECT_EQ(modbus::exception_code_name(4), "server device failure (exception 0x04)");
  EXPECT_EQ(modbus::exception_code_name(6), "server busy (exception 0x06)");
  EXPECT_EQ(modbus::exception_code_name(0x21), "exception 0x21");
}

}  // namespace
}  // namespace lprcal

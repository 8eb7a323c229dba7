// Drive <-> cycles: what the wire can carry, and the way back for the solver.

#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "lprcal/drive_cycles.h"
#include "lprcal/error.h"
#include "lprcal/io.h"

namespace lprcal {
namespace {

Drive parse(const std::string& rows) {
  return parse_drive_csv("cycle,time_s,transponder,range_m,level_db,error_code\n" + rows,
                         "drive.csv");
}

std::string error_of(const Drive& drive) {
  try {
    cycles_from_drive(drive);
  } catch (const InputError& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(CyclesFromDrive, GroupsByCycleInCycleOrderKeepingFileOrder) {
  const Drive drive = parse(
      "2,0.25,7,1.0004,-61.5,0\n"
      "1,0.00,3,12.3456,-70.4,0\n"
      "2,0.25,1,2.0,,3\n"
      "1,0.00,2,0,-99,1\n");
  const std::vector<CycleRecord> cycles = cycles_from_drive(drive);
  ASSERT_EQ(cycles.size(), 2U);
  EXPECT_EQ(cycles[0].cycle, 1U);
  ASSERT_EQ(cycles[0].ranges.size(), 2U);
  EXPECT_EQ(cycles[0].ranges[0], (RangeRecord{3, 12346, -70, 0}));
  EXPECT_EQ(cycles[0].ranges[1], (RangeRecord{2, 0, -99, 1}));
  EXPECT_EQ(cycles[1].cycle, 2U);
  EXPECT_EQ(cycles[1].ranges[0], (RangeRecord{7, 1000, -62, 0}));
  EXPECT_EQ(cycles[1].ranges[1], (RangeRecord{1, 2000, kLevelNotReported, 3}));
  EXPECT_DOUBLE_EQ(cycles[1].rx_monotonic_s, 0.25);
  EXPECT_DOUBLE_EQ(cycles[1].rx_realtime_s, 0.25);
}

TEST(CyclesFromDrive, CycleWithoutTimeGetsZero) {
  const Drive drive = parse_drive_csv("cycle,transponder,range_m\n5,1,3.0\n", "d.csv");
  const std::vector<CycleRecord> cycles = cycles_from_drive(drive);
  ASSERT_EQ(cycles.size(), 1U);
  EXPECT_EQ(cycles[0].rx_monotonic_s, 0.0);
  EXPECT_EQ(cycles[0].ranges[0].level_db, kLevelNotReported);
}

TEST(CyclesFromDrive, RoundTripsThroughDriveFromCycles) {
  const Drive drive = parse(
      "10,1.5,1,12.345,-40,0\n"
      "10,1.5,2,0,-90,5\n"
      "11,1.75,1,12.5,,0\n"
      "13,2.25,65534,16777.214,-127,0\n");
  const std::vector<CycleRecord> cycles = cycles_from_drive(drive);
  const Drive back = drive_from_cycles(cycles, "recorded");
  EXPECT_EQ(back.source, "recorded");
  EXPECT_TRUE(back.has_time);
  EXPECT_TRUE(back.has_level);
  EXPECT_TRUE(back.has_error_code);
  ASSERT_EQ(back.ranges.size(), drive.ranges.size());
  for (std::size_t i = 0; i < drive.ranges.size(); ++i) {
    const RangeMeasurement& a = drive.ranges[i];
    const RangeMeasurement& b = back.ranges[i];
    EXPECT_EQ(a.cycle, b.cycle);
    EXPECT_EQ(a.transponder, b.transponder);
    EXPECT_NEAR(a.range_m, b.range_m, 0.0005);
    EXPECT_EQ(a.error_code, b.error_code);
    EXPECT_NEAR(b.time_s, a.time_s - 1.5, 1e-12);
    EXPECT_EQ(std::isnan(a.level_db), std::isnan(b.level_db));
  }
  // And cycles -> drive -> cycles is exact: the drive carries whole mm.
  const std::vector<CycleRecord> again = cycles_from_drive(back);
  ASSERT_EQ(again.size(), cycles.size());
  for (std::size_t i = 0; i < cycles.size(); ++i) {
    EXPECT_EQ(again[i].cycle, cycles[i].cycle);
    EXPECT_EQ(again[i].ranges, cycles[i].ranges);
  }
}

TEST(DriveFromCycles, MakesCycleNumbersMonotonicAcrossWrapAndRestart) {
  std::vector<CycleRecord> cycles(5);
  const std::uint32_t counters[] = {0xFFFFFFFEU, 0xFFFFFFFFU, 1U, 0x10U, 0x3U};
  for (std::size_t i = 0; i < cycles.size(); ++i) {
    cycles[i].cycle = counters[i];
    cycles[i].rx_monotonic_s = 100.0 + static_cast<double>(i);
    cycles[i].ranges = {{1, 1000, -50, 0}};
  }
  const Drive drive = drive_from_cycles(cycles, "");
  ASSERT_EQ(drive.ranges.size(), 5U);
  // wrap: +1, +2 (0 missed), gap: +15, restart (backwards): +1
  const std::int64_t start = 0xFFFFFFFEU;
  EXPECT_EQ(drive.ranges[0].cycle, start);
  EXPECT_EQ(drive.ranges[1].cycle, start + 1);
  EXPECT_EQ(drive.ranges[2].cycle, start + 3);
  EXPECT_EQ(drive.ranges[3].cycle, start + 18);
  EXPECT_EQ(drive.ranges[4].cycle, start + 19);
  EXPECT_DOUBLE_EQ(drive.ranges[4].time_s, 4.0);
  EXPECT_EQ(drive.ranges[2].source_line, 4);
}

TEST(DriveFromCycles, NoDistanceBecomesZeroMetres) {
  std::vector<CycleRecord> cycles(1);
  cycles[0].ranges = {{9, kNoDistance, kLevelNotReported, 1}};
  const Drive drive = drive_from_cycles(cycles, "x");
  ASSERT_EQ(drive.ranges.size(), 1U);
  EXPECT_EQ(drive.ranges[0].range_m, 0.0);
  EXPECT_TRUE(std::isnan(drive.ranges[0].level_db));
  EXPECT_FALSE(drive.has_level);
}

TEST(CyclesFromDrive, RefusesTransponderIdsTheWireCannotCarry) {
  EXPECT_EQ(error_of(parse("1,0,65535,1.0,,0\n")),
            "drive.csv:2: field 'transponder': the bus carries transponder ids 1 to 65534, got "
            "65535");
  EXPECT_EQ(error_of(parse("1,0,0,1.0,,0\n")),
            "drive.csv:2: field 'transponder': the bus carries transponder ids 1 to 65534, got 0");
}

TEST(CyclesFromDrive, RefusesRangesAbove16777214Millimetres) {
  EXPECT_EQ(error_of(parse("1,0,1,1.0,,0\n1,0,2,16777.2146,,0\n")),
            "drive.csv:3: field 'range_m': the bus carries ranges 0 to 16777.214 m, got "
            "'16777.2146'");
}

TEST(CyclesFromDrive, RefusesCyclesOutsideU32) {
  EXPECT_EQ(error_of(parse("-1,0,1,1.0,,0\n")),
            "drive.csv:2: field 'cycle': the bus carries cycle counters 0 to 4294967295, got -1");
  EXPECT_EQ(error_of(parse("4294967296,0,1,1.0,,0\n")),
            "drive.csv:2: field 'cycle': the bus carries cycle counters 0 to 4294967295, got "
            "4294967296");
}

TEST(CyclesFromDrive, RefusesErrorCodesAbove255) {
  EXPECT_EQ(error_of(parse("1,0,1,1.0,,256\n")),
            "drive.csv:2: field 'error_code': the bus carries error codes 0 to 255, got 256");
}

TEST(CyclesFromDrive, RefusesLevelsOutsideAByte) {
  EXPECT_EQ(error_of(parse("1,0,1,1.0,-128,0\n")),
            "drive.csv:2: field 'level_db': the bus carries levels -127 to 127 dB, got '-128'");
}

TEST(CyclesFromDrive, RefusesMoreThan64RangesInACycle) {
  std::string rows;
  for (int t = 1; t <= 65; ++t) {
    rows += "4,0," + std::to_string(t) + ",1.0,,0\n";
  }
  EXPECT_EQ(error_of(parse(rows)),
            "drive.csv:66: field 'cycle': cycle 4 has more than 64 ranges, the most the bus "
            "carries in one cycle");
}

}  // namespace
}  // namespace lprcal

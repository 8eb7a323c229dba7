// The table's canonical serialisation, its CRC and the unit's acceptance rule
// (docs/protocol.md, "The transponder table").

#include <gtest/gtest.h>

#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

#include "lprcal/frames.h"
#include "lprcal/table_status.h"

namespace lprcal {
namespace {

TEST(TableCrc, MatchesTheCrc32CheckValue) {
  // The catalogue check value of CRC-32/ISO-HDLC.
  const char* text = "123456789";
  EXPECT_EQ(crc32(reinterpret_cast<const std::uint8_t*>(text), std::strlen(text)), 0xCBF43926U);
}

TEST(TableCrc, CanBeComputedInPieces) {
  const std::vector<std::uint8_t> data = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
  const std::uint32_t first = crc32(data.data(), 4);
  EXPECT_EQ(crc32(data.data() + 4, 5, first), 0xCBF43926U);
}

TEST(TableCrc, EmptyTableIsZero) {
  EXPECT_EQ(table_crc({}), 0U);
}

TEST(TableSerialisation, IsFourteenLittleEndianBytesPerEntry) {
  const TransponderTable table = {{0x0102, 0x03040506, -2, 0x7FFFFFFF}};
  const std::vector<std::uint8_t> bytes = serialize_table(table);
  const std::vector<std::uint8_t> expected = {0x02, 0x01, 0x06, 0x05, 0x04, 0x03, 0xFE,
                                              0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0x7F};
  EXPECT_EQ(bytes, expected);
  EXPECT_EQ(table_crc(table), crc32(bytes.data(), bytes.size()));
}

TEST(TableSerialisation, RoundTrips) {
  const TransponderTable table = {
      {1, -1, 0, 5}, {7, 2147483647, -2147483647 - 1, -11000}, {65534, 12, 34, 56}};
  EXPECT_EQ(deserialize_table(serialize_table(table)), table);
}

TEST(TableSerialisation, RefusesPartialEntries) {
  EXPECT_THROW(deserialize_table(std::vector<std::uint8_t>(15)), std::invalid_argument);
}

TEST(TableProblem, AcceptsAscendingIdsInRange) {
  EXPECT_EQ(table_problem({{1, 0, 0, 0}, {2, 0, 0, 0}, {65534, 0, 0, 0}}), "");
  EXPECT_EQ(table_problem({}), "");
}

TEST(TableProblem, NamesTheFirstBadEntry) {
  EXPECT_EQ(table_problem({{0, 0, 0, 0}}), "entry 0: transponder id 0 is reserved");
  EXPECT_EQ(table_problem({{3, 0, 0, 0}, {0xFFFF, 0, 0, 0}}),
            "entry 1: transponder id 65535 is reserved");
  EXPECT_EQ(table_problem({{3, 0, 0, 0}, {3, 0, 0, 0}}),
            "entry 1: transponder id 3 is not above the previous id 3");
  EXPECT_EQ(table_problem({{5, 0, 0, 0}, {4, 0, 0, 0}}),
            "entry 1: transponder id 4 is not above the previous id 5");
}

TEST(TableProblem, RefusesMoreThan4096Entries) {
  TransponderTable table(kMaxTableEntries + 1);
  for (std::size_t i = 0; i < table.size(); ++i) {
    table[i].transponder = static_cast<std::uint16_t>(i + 1);
  }
  EXPECT_EQ(table_problem(table), "table has 4097 entries, the unit holds at most 4096");
  table.pop_back();
  EXPECT_EQ(table_problem(table), "");
}

TEST(TableStatusName, NamesEveryCodeOfTheProtocol) {
  EXPECT_STREQ(table_status_name(TableStatus::kApplied), "APPLIED");
  EXPECT_STREQ(table_status_name(TableStatus::kBadCrc), "BAD_CRC");
  EXPECT_STREQ(table_status_name(std::uint8_t{22}), "STORAGE_ERROR");
  EXPECT_STREQ(table_status_name(std::uint8_t{0x42}), "UNKNOWN(0x42)");
}

}  // namespace
}  // namespace lprcal

// The virtual unit's table: the commit rule both transports share, and the
// store that survives restarts.

#include <gtest/gtest.h>
#include <sys/stat.h>

#include <filesystem>
#include <string>

#include "driver_test_support.h"
#include "lprcal/error.h"
#include "unit_table.h"

namespace lprcal {
namespace {

using drivertest::read_text;
using drivertest::sample_table;
using drivertest::TempDir;
using drivertest::write_text;

TEST(UnitTable, AbsentStoreIsTheEmptyTable) {
  const TempDir dir;
  const UnitTable table(dir.file("store.csv"));
  EXPECT_TRUE(table.active().empty());
  EXPECT_EQ(table.active_crc(), 0U);
  EXPECT_FALSE(std::filesystem::exists(dir.file("store.csv")));
}

TEST(UnitTable, ValidCommitIsActiveAndPersisted) {
  const TempDir dir;
  const TransponderTable t = sample_table(5, 1);
  {
    UnitTable table(dir.file("store.csv"));
    EXPECT_EQ(table.commit(t, t.size(), table_crc(t)), TableStatus::kApplied);
    EXPECT_EQ(table.active(), t);
    EXPECT_EQ(table.active_crc(), table_crc(t));
  }
  const UnitTable reloaded(dir.file("store.csv"));
  EXPECT_EQ(reloaded.active(), t);
  EXPECT_EQ(reloaded.active_crc(), table_crc(t));
}

TEST(UnitTable, RefusedCommitsLeaveTableAndStoreUntouched) {
  const TempDir dir;
  const std::string store = dir.file("store.csv");
  UnitTable table(store);
  const TransponderTable old = sample_table(3, 7);
  ASSERT_EQ(table.commit(old, old.size(), table_crc(old)), TableStatus::kApplied);
  const std::string before = read_text(store);

  const TransponderTable t = sample_table(4, 2);
  EXPECT_EQ(table.commit(t, t.size(), table_crc(t) ^ 1U), TableStatus::kBadCrc);
  EXPECT_EQ(table.commit(t, t.size() + 1, table_crc(t)), TableStatus::kIncomplete);
  EXPECT_EQ(table.commit(t, kMaxTableEntries + 1, table_crc(t)), TableStatus::kTooLarge);
  TransponderTable unsorted = t;
  std::swap(unsorted[0], unsorted[1]);
  EXPECT_EQ(table.commit(unsorted, unsorted.size(), table_crc(unsorted)), TableStatus::kBadTable);
  TransponderTable reserved = t;
  reserved[0].transponder = 0;
  EXPECT_EQ(table.commit(reserved, reserved.size(), table_crc(reserved)), TableStatus::kBadTable);

  EXPECT_EQ(table.active(), old);
  EXPECT_EQ(read_text(store), before);  // byte for byte
}

TEST(UnitTable, StorageFailureIsRefusedAndKeepsTheOldTable) {
  const TempDir dir;
  // The store's directory does not exist: the atomic write cannot create its tmp file.
  UnitTable table(dir.file("missing/store.csv"));
  const TransponderTable t = sample_table(2, 0);
  EXPECT_EQ(table.commit(t, t.size(), table_crc(t)), TableStatus::kStorageError);
  EXPECT_TRUE(table.active().empty());
}

TEST(UnitTable, EmptyTableCanBeCommitted) {
  const TempDir dir;
  UnitTable table(dir.file("store.csv"));
  const TransponderTable t = sample_table(2, 0);
  ASSERT_EQ(table.commit(t, t.size(), table_crc(t)), TableStatus::kApplied);
  EXPECT_EQ(table.commit({}, 0, 0), TableStatus::kApplied);
  EXPECT_TRUE(UnitTable(dir.file("store.csv")).active().empty());
}

TEST(TableStore, FormatsAndParsesBack) {
  const TransponderTable t = {{1, -5, 6, 7}, {65534, 2147483647, -2147483647 - 1, 0}};
  const std::string text = format_table_store(t);
  EXPECT_NE(text.find("transponder,x_mm,y_mm,height_mm\n1,-5,6,7\n"), std::string::npos);
  EXPECT_EQ(parse_table_store(text, "s.csv"), t);
}

std::string store_error(const std::string& text) {
  try {
    parse_table_store(text, "s.csv");
  } catch (const InputError& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(TableStore, NamesLineAndFieldOfACorruptStore) {
  EXPECT_EQ(store_error("x,y\n"),
            "s.csv:1: not a table store: the header must be 'transponder,x_mm,y_mm,height_mm'");
  EXPECT_EQ(store_error("transponder,x_mm,y_mm,height_mm\n1,2,3\n"),
            "s.csv:2: expected 4 fields as in the header, got 3");
  EXPECT_EQ(store_error("transponder,x_mm,y_mm,height_mm\n1,2,3.5,4\n"),
            "s.csv:2: field 'y_mm': expected an integer, got '3.5'");
  EXPECT_EQ(store_error("transponder,x_mm,y_mm,height_mm\n70000,2,3,4\n"),
            "s.csv:2: field 'transponder': must be between 0 and 65535, got '70000'");
  EXPECT_EQ(store_error("# c\ntransponder,x_mm,y_mm,height_mm\n5,0,0,0\n\n5,1,1,1\n"),
            "s.csv:5: field 'transponder': entry 1: transponder id 5 is not above the previous "
            "id 5");
}

TEST(UnitTable, CorruptStoreIsAnInputError) {
  const TempDir dir;
  write_text(dir.file("store.csv"), "garbage\n");
  EXPECT_THROW(UnitTable(dir.file("store.csv")), InputError);
}

}  // namespace
}  // namespace lprcal

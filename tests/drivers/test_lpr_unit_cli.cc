// lpr-unit's command line: bad input is one line and exit 2, before any
// socket is opened; show-table prints the store.

#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "driver_test_support.h"
#include "lprcal/frames.h"
#include "unit_table.h"

namespace lprcal {
namespace {

using drivertest::bin_path;
using drivertest::milliseconds;
using drivertest::run_program;
using drivertest::RunResult;
using drivertest::TempDir;
using drivertest::write_text;

RunResult unit(const std::vector<std::string>& args) {
  std::vector<std::string> argv = {bin_path("lpr-unit")};
  argv.insert(argv.end(), args.begin(), args.end());
  return run_program(argv, milliseconds(10000));
}

TEST(LprUnitCli, PrintsItsVersion) {
  const RunResult r = unit({"--version"});
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_EQ(r.out.rfind("lpr-unit ", 0), 0U) << r.out;
}

TEST(LprUnitCli, BadDriveIsExit2NamingFileLineAndField) {
  const TempDir dir;
  write_text(dir.file("d.csv"), "cycle,transponder,range_m\n1,2,-3\n");
  const RunResult r = unit({"serve", "--transport", "modbus-tcp", "--drive", dir.file("d.csv"),
                            "--table-store", dir.file("t.csv")});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_EQ(r.err,
            "lpr-unit: " + dir.file("d.csv") + ":2: field 'range_m': must be > 0 m, got '-3'\n");
}

TEST(LprUnitCli, DriveTheWireCannotCarryIsExit2) {
  const TempDir dir;
  write_text(dir.file("d.csv"), "cycle,transponder,range_m\n1,70000,3\n");
  const RunResult r = unit({"serve", "--transport", "modbus-tcp", "--drive", dir.file("d.csv"),
                            "--table-store", dir.file("t.csv")});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("d.csv:2: field 'transponder': the bus carries transponder ids 1 to 65534"),
            std::string::npos)
      << r.err;
}

TEST(LprUnitCli, CycleTooBigForTheModbusBlockIsExit2) {
  const TempDir dir;
  std::string rows = "cycle,transponder,range_m\n";
  for (int t = 1; t <= 17; ++t) {
    rows += "3," + std::to_string(t) + ",10\n";
  }
  write_text(dir.file("d.csv"), rows);
  const RunResult r = unit({"serve", "--transport", "modbus-tcp", "--drive", dir.file("d.csv"),
                            "--table-store", dir.file("t.csv")});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_EQ(r.err, "lpr-unit: " + dir.file("d.csv") +
                       ":18: field 'cycle': cycle 3 has more than 16 ranges, the most one Modbus "
                       "input block carries\n");
}

TEST(LprUnitCli, BadFaultIsExit2) {
  const TempDir dir;
  write_text(dir.file("d.csv"), "cycle,transponder,range_m\n1,2,3\n");
  const RunResult r = unit({"serve", "--transport", "modbus-tcp", "--drive", dir.file("d.csv"),
                            "--table-store", dir.file("t.csv"), "--fault", "no-reply=x"});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_EQ(r.err,
            "lpr-unit: --fault: fault 'no-reply=x': N must be an integer 0 to 2147483647, got "
            "'x'\n");
}

TEST(LprUnitCli, BadListenAddressIsExit2) {
  const TempDir dir;
  write_text(dir.file("d.csv"), "cycle,transponder,range_m\n1,2,3\n");
  const RunResult r = unit({"serve", "--transport", "modbus-tcp", "--listen", "localhost",
                            "--drive", dir.file("d.csv"), "--table-store", dir.file("t.csv")});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_EQ(r.err, "lpr-unit: --listen: expected HOST:PORT, got 'localhost'\n");
}

TEST(LprUnitCli, UnknownTransportIsExit2) {
  const RunResult r =
      unit({"serve", "--transport", "carrier-pigeon", "--drive", "d", "--table-store", "t"});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--transport"), std::string::npos) << r.err;
}

TEST(LprUnitCli, ShowTablePrintsTheStore) {
  const TempDir dir;
  const TransponderTable table = drivertest::sample_table(3, 5);
  write_text(dir.file("t.csv"), format_table_store(table));
  const RunResult r = unit({"show-table", "--table-store", dir.file("t.csv")});
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(parse_table_store(r.out, "out"), table);
  EXPECT_NE(r.out.find("3 entries, CRC 0x"), std::string::npos);

  const RunResult empty = unit({"show-table", "--table-store", dir.file("none.csv")});
  EXPECT_EQ(empty.exit_code, 0);
  EXPECT_TRUE(parse_table_store(empty.out, "out").empty());
}

TEST(LprUnitCli, CorruptStoreIsExit2) {
  const TempDir dir;
  write_text(dir.file("t.csv"), "transponder,x_mm,y_mm,height_mm\n1,2\n");
  const RunResult r = unit({"show-table", "--table-store", dir.file("t.csv")});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_EQ(r.err,
            "lpr-unit: " + dir.file("t.csv") + ":2: expected 4 fields as in the header, got 2\n");
}

#ifdef LPRCAL_HAVE_MODBUS
TEST(LprUnitCli, PlaysAndExitsAfterLinger) {
  const TempDir dir;
  write_text(dir.file("d.csv"),
             "cycle,time_s,transponder,range_m\n1,0,2,3\n2,0.1,2,3.1\n3,0.2,2,3.2\n");
  const RunResult r = unit({"serve", "--transport", "modbus-tcp", "--listen", "127.0.0.1:0",
                            "--drive", dir.file("d.csv"), "--speed", "0", "--linger-s", "0.05",
                            "--table-store", dir.file("t.csv")});
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("lpr-unit: played 3 cycles (3 ranges) in "), std::string::npos) << r.err;
}
#endif

}  // namespace
}  // namespace lprcal

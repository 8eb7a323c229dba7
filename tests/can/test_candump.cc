// candump logs: the line format can-utils writes, each malformed line's error,
// and import through the cycle assembler.

#include <gtest/gtest.h>
#include <poll.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>

#include "candump.h"
#include "lprcal/error.h"
#include "lprcal/transport.h"
#include "transport_can.h"

namespace lprcal::can {
namespace {

constexpr std::uint32_t kBase = 0x300;

CycleRecord make_cycle(std::uint32_t counter, int ranges, double t) {
  CycleRecord cycle;
  cycle.cycle = counter;
  cycle.rx_realtime_s = t;
  cycle.rx_monotonic_s = t;
  for (int i = 0; i < ranges; ++i) {
    RangeRecord r;
    r.transponder = static_cast<std::uint16_t>(1 + i);
    r.distance_mm = 40000U + static_cast<std::uint32_t>(i);
    r.level_db = static_cast<std::int8_t>(-60 + i);
    r.error = i == 2 ? 0x01 : 0x00;
    cycle.ranges.push_back(r);
  }
  return cycle;
}

CandumpRecord parse(const std::string& line) {
  std::optional<CandumpRecord> r = parse_candump_line(line, "log.txt", 7);
  if (!r.has_value()) {
    throw std::runtime_error("blank");
  }
  return *r;
}

// The one-line message a malformed line gives.
std::string error_of(const std::string& line) {
  try {
    parse_candump_line(line, "log.txt", 7);
  } catch (const InputError& e) {
    EXPECT_EQ(e.line(), 7);
    return e.what();
  }
  return "(no error)";
}

TEST(CandumpLine, ClassicFrameAsInTheProtocolDocument) {
  const CandumpRecord r = parse("(1700000000.123456) can0 300#0105000A8C00C400");
  EXPECT_NEAR(r.time_s, 1700000000.123456, 1e-6);
  EXPECT_EQ(r.interface, "can0");
  EXPECT_EQ(r.frame.id, 0x300U);
  EXPECT_EQ(r.frame.len, 8);
  EXPECT_FALSE(r.frame.fd || r.frame.error || r.frame.remote || r.frame.extended);
  const std::optional<RangeFrame> range = decode_range(kBase, r.frame);
  ASSERT_TRUE(range.has_value());
  EXPECT_EQ(range->cycle_low, 0x01);
  EXPECT_EQ(range->range.transponder, 5);
  EXPECT_EQ(range->range.distance_mm, 35850U);  // 0A 8C 00
  EXPECT_EQ(range->range.level_db, -60);        // C4
  EXPECT_EQ(range->range.error, 0);
}

TEST(CandumpLine, VariantsCandumpWrites) {
  // Padded interface column, direction flag of -x, dot separators, CRLF.
  CandumpRecord r = parse("(0000000001.000001)  vcan0 123#11.22.33 R\r");
  EXPECT_NEAR(r.time_s, 1.000001, 1e-9);
  EXPECT_EQ(r.interface, "vcan0");
  EXPECT_EQ(r.frame.id, 0x123U);
  ASSERT_EQ(r.frame.len, 3);
  EXPECT_EQ(r.frame.data[2], 0x33);

  r = parse("(1.5) can1 1ABCDEF0#");
  EXPECT_TRUE(r.frame.extended);
  EXPECT_EQ(r.frame.id, 0x1ABCDEF0U);
  EXPECT_EQ(r.frame.len, 0);

  r = parse("(1.5) can1 300#R");
  EXPECT_TRUE(r.frame.remote);
  r = parse("(1.5) can1 300#R8");
  EXPECT_TRUE(r.frame.remote);
  EXPECT_EQ(r.frame.len, 8);

  r = parse("(1.5) can1 300##1" + std::string(24, 'A'));
  EXPECT_TRUE(r.frame.fd);
  EXPECT_EQ(r.frame.len, 12);

  r = parse("(1.5) can1 20000004#0004000000000000");
  EXPECT_TRUE(r.frame.error);
  EXPECT_EQ(r.frame.id, 0x4U);

  r = parse("(1.5) can1 300#1122334455667788_C");
  EXPECT_EQ(r.frame.len, 8);

  EXPECT_FALSE(parse_candump_line("   \t", "log.txt", 1).has_value());
  EXPECT_FALSE(parse_candump_line("", "log.txt", 1).has_value());
}

TEST(CandumpLine, EachMalformedLineNamesFileLineAndField) {
  EXPECT_EQ(error_of("1700000000.123456 can0 300#01"),
            "log.txt:7: field 'timestamp': expected '(seconds.microseconds)', got "
            "'1700000000.123456'");
  EXPECT_EQ(error_of("(17000x0000.1) can0 300#01"),
            "log.txt:7: field 'timestamp': expected '(seconds.microseconds)', got "
            "'(17000x0000.1)'");
  EXPECT_EQ(error_of("(1700000000) can0 300#01"),
            "log.txt:7: field 'timestamp': expected '(seconds.microseconds)', got "
            "'(1700000000)'");
  EXPECT_EQ(error_of("(1.0) can0"),
            "log.txt:7: expected '(timestamp) interface ID#DATA', got 2 fields");
  EXPECT_EQ(error_of("(1.0) can0 300#01 extra"),
            "log.txt:7: expected '(timestamp) interface ID#DATA', got 4 fields");
  EXPECT_EQ(error_of("(1.0) averyveryverylongname 300#01"),
            "log.txt:7: field 'interface': not an interface name: 'averyveryverylongname'");
  EXPECT_EQ(error_of("(1.0) can0 300-01"),
            "log.txt:7: field 'frame': expected ID#DATA, got '300-01'");
  EXPECT_EQ(error_of("(1.0) can0 30#01"),
            "log.txt:7: field 'frame': expected a CAN id of 3 or 8 hex digits before '#', got "
            "'30#01'");
  EXPECT_EQ(error_of("(1.0) can0 3G0#01"),
            "log.txt:7: field 'frame': expected a hex CAN id before '#', got '3G0#01'");
  EXPECT_EQ(error_of("(1.0) can0 800#01"),
            "log.txt:7: field 'frame': standard CAN id above 7FF in '800#01'");
  EXPECT_EQ(error_of("(1.0) can0 80000123#01"),
            "log.txt:7: field 'frame': CAN id with the EFF or RTR flag bit in '80000123#01'");
  EXPECT_EQ(error_of("(1.0) can0 300#012"),
            "log.txt:7: field 'frame': expected up to 8 hex bytes after '#', got '300#012'");
  EXPECT_EQ(error_of("(1.0) can0 300#0102030405060708090A"),
            "log.txt:7: field 'frame': expected up to 8 hex bytes after '#', got "
            "'300#0102030405060708090A'");
  EXPECT_EQ(error_of("(1.0) can0 300#01_3"),
            "log.txt:7: field 'frame': expected a raw DLC 9 .. F after '_', got '300#01_3'");
  EXPECT_EQ(error_of("(1.0) can0 300#RX"),
            "log.txt:7: field 'frame': expected R, R0 .. R8 for a remote frame, got '300#RX'");
  EXPECT_EQ(error_of("(1.0) can0 300##"),
            "log.txt:7: field 'frame': expected a flags digit after '##', got '300##'");
  EXPECT_EQ(error_of("(1.0) can0 300##0112233445566778899"),
            "log.txt:7: field 'frame': expected up to 64 hex bytes of a CAN FD length, got "
            "'300##0112233445566778899'");
  EXPECT_EQ(error_of("(1.0) can0 20000004##0112"),
            "log.txt:7: field 'frame': an error frame cannot be CAN FD: '20000004##0112'");
  // A long bad value is cut after 40 characters.
  const std::string long_frame = "300#" + std::string(60, 'Z');
  EXPECT_EQ(error_of("(1.0) can0 " + long_frame),
            "log.txt:7: field 'frame': expected up to 8 hex bytes after '#', got '" +
                long_frame.substr(0, 40) + "...'");
}

TEST(CandumpLine, FormatterWritesWhatTheParserReads) {
  CanFrame frame = encode_cycle_end(kBase, CycleEndFrame{0x01020304, 5, 1, 0xABCD});
  const std::string line = format_candump_line(1700000000.25, "can0", frame);
  EXPECT_EQ(line, "(1700000000.250000) can0 301#040302010501CDAB");
  const CandumpRecord r = parse(line);
  EXPECT_EQ(r.frame.id, frame.id);
  EXPECT_EQ(r.frame.len, 8);
  EXPECT_EQ(std::memcmp(r.frame.data, frame.data, 8), 0);

  EXPECT_EQ(format_candump_line(0.9999999, "vcan0", frame).substr(0, 19), "(0000000001.000000)");
  CanFrame ext;
  ext.extended = true;
  ext.id = 0x12345;
  EXPECT_EQ(format_candump_line(2.0, "c", ext), "(0000000002.000000) c 00012345#");
  CanFrame err;
  err.error = true;
  err.id = 0x40;
  err.len = 8;
  EXPECT_EQ(format_candump_line(2.0, "c", err), "(0000000002.000000) c 20000040#0000000000000000");
  CanFrame remote;
  remote.remote = true;
  remote.id = 0x301;
  remote.len = 8;
  EXPECT_EQ(format_candump_line(2.0, "c", remote), "(0000000002.000000) c 301#R8");
  EXPECT_THROW(format_candump_line(-1.0, "c", remote), std::invalid_argument);
}

TEST(CandumpImport, FormattedCyclesReadBackIdentical) {
  std::vector<CycleRecord> cycles;
  for (std::uint32_t c = 1; c <= 200; ++c) {
    cycles.push_back(make_cycle(c, static_cast<int>(c % 7), 1700000000.0 + 0.05 * c));
  }
  const std::string log = format_candump(cycles, kBase, "can0");
  CandumpStats stats;
  const std::vector<CycleRecord> got = cycles_from_candump_text(log, "log.txt", kBase, &stats);
  ASSERT_EQ(got.size(), cycles.size());
  for (std::size_t i = 0; i < got.size(); ++i) {
    EXPECT_EQ(got[i].cycle, cycles[i].cycle);
    EXPECT_EQ(got[i].ranges, cycles[i].ranges);
    EXPECT_TRUE(got[i].complete);
    EXPECT_NEAR(got[i].rx_realtime_s, cycles[i].rx_realtime_s, 1e-6);
    EXPECT_EQ(got[i].rx_monotonic_s, got[i].rx_realtime_s);
  }
  EXPECT_EQ(stats.assembler.missed_cycles, 0U);
  EXPECT_EQ(stats.assembler.stray_frames, 0U);
  EXPECT_EQ(stats.fd_frames + stats.error_frames + stats.remote_frames, 0U);
}

TEST(CandumpImport, OtherFramesAreCountedAndSkipped) {
  std::string log;
  log += "(1.000000) can0 123#DEADBEEF\n";
  log += "(1.000001) can0 300##1" + std::string(16, '0') + "\n";
  log += "(1.000002) can0 20000004#0004000000000000\n";
  log += "(1.000003) can0 301#R\n";
  log += "\n";
  log += format_candump({make_cycle(1, 3, 2.0)}, kBase, "can0");
  log += "(3.000000) can0 305#0102030405060708\n";
  log += "(3.000001) can0 300#010100\n";  // a RANGE with DLC 3
  log += format_candump({make_cycle(4, 2, 4.0)}, kBase, "can0");
  CandumpStats stats;
  const std::vector<CycleRecord> got = cycles_from_candump_text(log, "log.txt", kBase, &stats);
  ASSERT_EQ(got.size(), 2U);
  EXPECT_EQ(got[0].ranges, make_cycle(1, 3, 0).ranges);
  EXPECT_EQ(got[1].cycle, 4U);
  EXPECT_EQ(stats.lines, 13U);
  EXPECT_EQ(stats.fd_frames, 1U);
  EXPECT_EQ(stats.error_frames, 1U);
  EXPECT_EQ(stats.remote_frames, 1U);
  EXPECT_EQ(stats.assembler.ignored, 2U);
  EXPECT_EQ(stats.assembler.malformed, 1U);
  EXPECT_EQ(stats.assembler.missed_cycles, 2U);
  EXPECT_EQ(stats.assembler.cycles, 2U);
}

TEST(CandumpImport, OtherBaseIdAndDropsInTheLog) {
  const std::uint32_t base = 0x600;
  std::string log = format_candump({make_cycle(10, 4, 1.0), make_cycle(11, 4, 1.1)}, base, "can0");
  // Drop the second line (a RANGE frame of cycle 10).
  const std::size_t first_end = log.find('\n');
  const std::size_t second_end = log.find('\n', first_end + 1);
  log.erase(first_end + 1, second_end - first_end);
  CandumpStats stats;
  const std::vector<CycleRecord> got = cycles_from_candump_text(log, "log.txt", base, &stats);
  ASSERT_EQ(got.size(), 2U);
  EXPECT_FALSE(got[0].complete);
  EXPECT_EQ(got[0].lost_ranges, 1U);
  EXPECT_TRUE(got[1].complete);
  // With the wrong base id nothing is ours.
  EXPECT_TRUE(cycles_from_candump_text(log, "log.txt", kBase, &stats).empty());
  EXPECT_EQ(stats.assembler.ignored, 9U);
}

TEST(CandumpImport, FileErrorsNameTheFileAndLine) {
  char dir[] = "/tmp/lprcal-candump-XXXXXX";
  ASSERT_NE(mkdtemp(dir), nullptr);
  const std::string path = std::string(dir) + "/drive.log";
  {
    std::ofstream out(path);
    out << format_candump({make_cycle(1, 2, 1.0)}, kBase, "can0");
    out << "\n(2.0) can0 300#01020304050607\n(2.0) can0 bogus\n";
  }
  try {
    cycles_from_candump(path, kBase);
    ADD_FAILURE() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()), path + ":6: field 'frame': expected ID#DATA, got 'bogus'");
  }
  try {
    cycles_from_candump(std::string(dir) + "/missing.log", kBase);
    ADD_FAILURE() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()), std::string(dir) + "/missing.log: No such file or directory");
  }
  std::remove(path.c_str());
  rmdir(dir);
}

TEST(CandumpImport, ReaderStreamsFramesWithLineNumbers) {
  char dir[] = "/tmp/lprcal-candump-XXXXXX";
  ASSERT_NE(mkdtemp(dir), nullptr);
  const std::string path = std::string(dir) + "/drive.log";
  {
    std::ofstream out(path);
    out << "\n(1.0) can0 300#0102030405060708\n\n(2.0) can0 301#0102030405060708\n";
  }
  CandumpReader reader(path);
  CandumpRecord r;
  ASSERT_TRUE(reader.next(r));
  EXPECT_EQ(r.line, 2);
  ASSERT_TRUE(reader.next(r));
  EXPECT_EQ(r.line, 4);
  EXPECT_EQ(r.frame.id, 0x301U);
  EXPECT_FALSE(reader.next(r));
  std::remove(path.c_str());
  rmdir(dir);
}

// Services a transport like the daemon's loop until it has finished.
std::vector<CycleRecord> replay(Transport& transport, double timeout_s) {
  std::vector<CycleRecord> out;
  const auto deadline = std::chrono::steady_clock::now() +
                        std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                            std::chrono::duration<double>(timeout_s));
  while (!transport.finished() && std::chrono::steady_clock::now() < deadline) {
    pollfd p{transport.event_fd(), POLLIN, 0};
    poll(&p, 1, 100);
    transport.service(out);
  }
  return out;
}

class CandumpTransportTest : public ::testing::Test {
 protected:
  void SetUp() override {
    char dir[] = "/tmp/lprcal-candump-XXXXXX";
    ASSERT_NE(mkdtemp(dir), nullptr);
    dir_ = dir;
    for (std::uint32_t c = 1; c <= 50; ++c) {
      cycles_.push_back(make_cycle(c, static_cast<int>(1 + c % 6), 1700000000.0 + 0.02 * c));
    }
    std::ofstream(dir_ + "/drive.log") << format_candump(cycles_, kBase, "can0");
  }
  void TearDown() override { std::system(("rm -rf " + dir_).c_str()); }

  TransportConfig config(double speed) const {
    TransportConfig c;
    c.kind = "candump";
    c.candump_path = dir_ + "/drive.log";
    c.candump_speed = speed;
    return c;
  }

  std::string dir_;
  std::vector<CycleRecord> cycles_;
};

void expect_same_cycles(const std::vector<CycleRecord>& got, const std::vector<CycleRecord>& want) {
  ASSERT_EQ(got.size(), want.size());
  for (std::size_t i = 0; i < got.size(); ++i) {
    EXPECT_EQ(got[i].cycle, want[i].cycle);
    EXPECT_EQ(got[i].ranges, want[i].ranges);
    EXPECT_TRUE(got[i].complete);
    EXPECT_NEAR(got[i].rx_realtime_s, want[i].rx_realtime_s, 1e-6);
  }
}

TEST_F(CandumpTransportTest, ReplaysAsFastAsPossible) {
  const std::unique_ptr<Transport> t = make_candump_transport(config(0.0));
  EXPECT_EQ(t->kind(), "candump");
  t->start();
  EXPECT_TRUE(t->status().link_up);
  expect_same_cycles(replay(*t, 10.0), cycles_);
  EXPECT_TRUE(t->finished());
  const TransportStatus s = t->status();
  EXPECT_FALSE(s.link_up);
  EXPECT_EQ(s.cycles, cycles_.size());
  EXPECT_EQ(s.missed_cycles, 0U);
  EXPECT_EQ(s.malformed, 0U);
}

TEST_F(CandumpTransportTest, ReplayIsPacedByTheLogsTimestamps) {
  // The log spans 0.98 s; at 4x real time that is about 0.25 s.
  const std::unique_ptr<Transport> t = make_candump_transport(config(4.0));
  t->start();
  const auto t0 = std::chrono::steady_clock::now();
  const std::vector<CycleRecord> got = replay(*t, 10.0);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  expect_same_cycles(got, cycles_);
  EXPECT_GT(seconds, 0.2);
  EXPECT_LT(seconds, 2.0);
}

TEST_F(CandumpTransportTest, ErrorsAtStartAndForTables) {
  std::ofstream(dir_ + "/bad.log") << format_candump(cycles_, kBase, "can0") << "(1.0) can0 xyz\n";
  TransportConfig c = config(0.0);
  c.candump_path = dir_ + "/bad.log";
  const std::unique_ptr<Transport> bad = make_candump_transport(c);
  try {
    bad->start();
    ADD_FAILURE() << "a malformed log started";
  } catch (const TransportError& e) {
    const std::string line = std::to_string(1 + cycles_.size() + [&] {
      std::size_t n = 0;
      for (const CycleRecord& r : cycles_) {
        n += r.ranges.size();
      }
      return n;
    }());
    EXPECT_EQ(std::string(e.what()), "candump: " + c.candump_path + ":" + line +
                                         ": field 'frame': expected ID#DATA, got 'xyz'");
  }
  c.candump_path = dir_ + "/missing.log";
  EXPECT_THROW(make_candump_transport(c)->start(), TransportError);
  c.candump_path = "";
  EXPECT_THROW(make_candump_transport(c), TransportError);

  const std::unique_ptr<Transport> t = make_candump_transport(config(0.0));
  try {
    t->write_table({});
    ADD_FAILURE() << "a log took a table";
  } catch (const TransportError& e) {
    EXPECT_NE(std::string(e.what()).find("a replayed log cannot take a table"), std::string::npos);
  }
  EXPECT_THROW(t->read_table(), TransportError);
}
}  // namespace
}  // namespace lprcal::can

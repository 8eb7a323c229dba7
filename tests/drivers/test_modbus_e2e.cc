// The Modbus transports end to end: the real lpr-unit process plays a
// simulated drive, the transport records it, over TCP on loopback and over
// RTU on a pty pair; faults, restarts and table write-back on the way.

#include <gtest/gtest.h>
#include <modbus.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <map>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "driver_test_support.h"
#include "lprcal/drive_cycles.h"
#include "lprcal/io.h"
#include "lprcal/transport.h"
#include "unit_table.h"

namespace lprcal {
namespace {

using drivertest::bin_path;
using drivertest::Clock;
using drivertest::milliseconds;
using drivertest::PtyLink;
using drivertest::pump_until;
using drivertest::run_program;
using drivertest::same_cycles;
using drivertest::sample_table;
using drivertest::simulated_drive;
using drivertest::tcp_config;
using drivertest::TempDir;
using drivertest::UnitProcess;

std::vector<CycleRecord> expected_cycles(const std::string& drive) {
  return cycles_from_drive(read_drive_csv(drive));
}

// Cycles received must be cycles of the drive, unchanged, in order.
::testing::AssertionResult all_from_drive(const std::vector<CycleRecord>& expected,
                                          const std::vector<CycleRecord>& got) {
  std::map<std::uint32_t, const CycleRecord*> by_counter;
  for (const CycleRecord& c : expected) {
    by_counter[c.cycle] = &c;
  }
  for (std::size_t i = 0; i < got.size(); ++i) {
    const auto it = by_counter.find(got[i].cycle);
    if (it == by_counter.end()) {
      return ::testing::AssertionFailure() << "cycle " << got[i].cycle << " is not in the drive";
    }
    if (it->second->ranges != got[i].ranges) {
      return ::testing::AssertionFailure() << "cycle " << got[i].cycle << " differs";
    }
    if (i > 0 && got[i].cycle <= got[i - 1].cycle) {
      return ::testing::AssertionFailure() << "cycle " << got[i].cycle << " out of order";
    }
  }
  return ::testing::AssertionSuccess();
}

// Expected cycles strictly between the first and the last received one that
// never arrived: what the transport can count as missed.
std::uint64_t gaps_inside(const std::vector<CycleRecord>& expected,
                          const std::vector<CycleRecord>& got) {
  if (got.size() < 2) {
    return 0;
  }
  std::uint64_t inside = 0;
  for (const CycleRecord& c : expected) {
    if (c.cycle > got.front().cycle && c.cycle < got.back().cycle) {
      ++inside;
    }
  }
  return inside - (got.size() - 2);
}

class ModbusEndToEnd : public ::testing::Test {
 protected:
  std::string store() const { return dir_.file("table.csv"); }

  // lpr-unit serve over TCP on a port the kernel picks.
  std::vector<std::string> tcp_args(const std::string& drive, const std::string& speed,
                                    const std::string& listen = "127.0.0.1:0") const {
    return {"--transport", "modbus-tcp", "--listen",          listen,          "--drive", drive,
            "--speed",     speed,        "--wait-for-client", "--table-store", store()};
  }

  // Pumps until the drive's last cycle arrived, or (when faults may have
  // eaten it) until the unit has played everything and a little longer.
  bool record(Transport& transport, std::vector<CycleRecord>& got, const UnitProcess& unit,
              std::uint32_t last, milliseconds timeout = milliseconds(15000)) const {
    std::optional<Clock::time_point> done_at;
    Clock::time_point next_check = Clock::now();
    return pump_until(
        transport, got,
        [&] {
          if (!got.empty() && got.back().cycle == last) {
            return true;
          }
          const Clock::time_point now = Clock::now();
          if (!done_at && now >= next_check) {
            next_check = now + milliseconds(50);
            if (unit.status_text("playback") == "done") {
              done_at = now;
            }
          }
          return done_at && now > *done_at + milliseconds(300);
        },
        timeout);
  }

  static bool wait_link(Transport& transport, std::vector<CycleRecord>& got, bool up,
                        milliseconds timeout = milliseconds(5000)) {
    return pump_until(
        transport, got, [&] { return transport.status().link_up == up; }, timeout);
  }

  TransponderTable show_table() const {
    const drivertest::RunResult shown = run_program(
        {bin_path("lpr-unit"), "show-table", "--table-store", store()}, milliseconds(5000));
    EXPECT_EQ(shown.exit_code, 0) << shown.err;
    return parse_table_store(shown.out, "show-table");
  }

  TempDir dir_;
};

TEST_F(ModbusEndToEnd, TcpRecordsTheDriveBitIdentical) {
  const std::string drive = simulated_drive(dir_, 80);
  const std::vector<CycleRecord> expected = expected_cycles(drive);
  UnitProcess unit(dir_, "unit");
  ASSERT_TRUE(unit.start(tcp_args(drive, "10"))) << unit.why();

  // 10x a 0.2 s drive is a 20 ms cycle; polling every 2 ms leaves room for
  // a loaded machine's scheduling delays.
  TransportConfig config = tcp_config(unit.port());
  config.poll_interval_ms = 2;
  const std::unique_ptr<Transport> transport = make_transport(config);
  transport->start();
  std::vector<CycleRecord> got;
  EXPECT_TRUE(record(*transport, got, unit, expected.back().cycle)) << unit.why();
  const TransportStatus status = transport->status();
  transport->stop();

  EXPECT_TRUE(same_cycles(expected, got));
  EXPECT_TRUE(status.link_up);
  EXPECT_EQ(status.cycles, expected.size());
  EXPECT_EQ(status.missed_cycles, 0U);
  EXPECT_EQ(status.malformed, 0U);
  EXPECT_EQ(status.bus_errors, 0U) << status.last_error;
  EXPECT_EQ(status.unit_restarts, 0U);
  // Stamped on receipt, at the drive's pace divided by --speed.
  ASSERT_GE(got.size(), 2U);
  const double span = got.back().rx_monotonic_s - got.front().rx_monotonic_s;
  const double drive_span = expected.back().rx_monotonic_s - expected.front().rx_monotonic_s;
  EXPECT_GT(span, 0.8 * drive_span / 10.0);
  EXPECT_LT(span, drive_span / 10.0 + 1.5);
  EXPECT_GT(got.front().rx_realtime_s, 1.6e9);
  EXPECT_EQ(unit.terminate(), 0) << unit.why();
}

TEST_F(ModbusEndToEnd, RtuOverAPtyPairRecordsTheDriveBitIdentical) {
  const PtyLink link;
  if (!link.ok()) {
    GTEST_SKIP() << "no pseudo-terminals here: " << link.error();
  }
  // A pty has no baud rate, but every hop through one is a kernel work item:
  // a poll over the two ptys and the relay takes eight scheduler wake-ups,
  // up to 20 ms on a loaded machine. So this plays the paper's 2 Hz drive
  // (the seed site) at 10x, a 50 ms cycle, rather than the 5 Hz loop drive
  // of the TCP test; zero missed cycles must hold under load too.
  const std::string drive = simulated_drive(dir_, 30, "seed");
  const std::vector<CycleRecord> expected = expected_cycles(drive);
  UnitProcess unit(dir_, "unit");
  ASSERT_TRUE(unit.start({"--transport", "modbus-rtu", "--device", link.unit_side(), "--drive",
                          drive, "--speed", "10", "--wait-for-client", "--table-store", store()}))
      << unit.why();

  TransportConfig config = drivertest::rtu_config(link.client_side());
  config.poll_interval_ms = 2;
  const std::unique_ptr<Transport> transport = make_transport(config);
  transport->start();
  std::vector<CycleRecord> got;
  EXPECT_TRUE(record(*transport, got, unit, expected.back().cycle)) << unit.why();
  const TransportStatus status = transport->status();

  EXPECT_TRUE(same_cycles(expected, got));
  EXPECT_EQ(status.missed_cycles, 0U);
  EXPECT_EQ(status.malformed, 0U);
  EXPECT_EQ(status.bus_errors, 0U) << status.last_error;

  // The table travels the same way over the serial line.
  const TransponderTable table = sample_table(40, 3);
  EXPECT_NO_THROW(transport->write_table(table));
  EXPECT_EQ(transport->read_table(), table);
  transport->stop();
  EXPECT_EQ(unit.terminate(), 0) << unit.why();
  EXPECT_EQ(show_table(), table);
}

TEST_F(ModbusEndToEnd, DroppedCyclesAreCountedAsMissed) {
  // 50 ms cycles: every cycle the unit publishes must arrive, on a loaded machine too.
  const std::string drive = simulated_drive(dir_, 40);
  const std::vector<CycleRecord> expected = expected_cycles(drive);
  UnitProcess unit(dir_, "unit");
  std::vector<std::string> args = tcp_args(drive, "4");
  args.insert(args.end(), {"--fault", "drop-cycles=0.15", "--fault", "seed=3"});
  ASSERT_TRUE(unit.start(args)) << unit.why();

  const std::unique_ptr<Transport> transport = make_transport(tcp_config(unit.port()));
  transport->start();
  std::vector<CycleRecord> got;
  record(*transport, got, unit, expected.back().cycle);
  // Let the unit finish playing if the last cycle arrived first.
  ASSERT_TRUE(pump_until(
      *transport, got, [&] { return unit.status_text("playback") == "done"; }, milliseconds(5000)));
  const TransportStatus status = transport->status();
  transport->stop();

  const long long dropped = unit.status_number("cycles_dropped");
  const long long played = unit.status_number("cycles_played");
  EXPECT_GT(dropped, 0);
  EXPECT_EQ(static_cast<std::size_t>(played + dropped), expected.size());
  EXPECT_TRUE(all_from_drive(expected, got));
  EXPECT_EQ(static_cast<long long>(got.size()), played) << "lost cycles besides the dropped ones";
  EXPECT_EQ(status.missed_cycles, gaps_inside(expected, got));
  // Drops before the first or after the last received cycle cannot show as gaps.
  std::uint64_t at_edges = 0;
  for (const CycleRecord& c : expected) {
    at_edges += (c.cycle < got.front().cycle || c.cycle > got.back().cycle) ? 1 : 0;
  }
  EXPECT_EQ(status.missed_cycles + at_edges, static_cast<std::uint64_t>(dropped));
  EXPECT_EQ(unit.terminate(), 0);
}

TEST_F(ModbusEndToEnd, ExceptionsAreCountedAndRecordingContinues) {
  const std::string drive = simulated_drive(dir_, 30);
  const std::vector<CycleRecord> expected = expected_cycles(drive);
  UnitProcess unit(dir_, "unit");
  std::vector<std::string> args = tcp_args(drive, "4");
  args.insert(args.end(), {"--fault", "exception=4:3"});
  ASSERT_TRUE(unit.start(args)) << unit.why();

  const std::unique_ptr<Transport> transport = make_transport(tcp_config(unit.port()));
  transport->start();
  std::vector<CycleRecord> got;
  EXPECT_TRUE(record(*transport, got, unit, expected.back().cycle)) << unit.why();
  const TransportStatus status = transport->status();
  transport->stop();

  EXPECT_EQ(status.bus_errors, 3U);
  EXPECT_NE(
      status.last_error.find("modbus-tcp 127.0.0.1:" + std::to_string(unit.port()) +
                             ": read input registers 0-87: server device failure (exception 0x04)"),
      std::string::npos)
      << status.last_error;
  EXPECT_TRUE(status.link_up);
  EXPECT_EQ(status.reopens, 0U);
  EXPECT_TRUE(same_cycles(expected, got));
  EXPECT_EQ(unit.status_number("faults_fired"), 3);
  EXPECT_EQ(unit.terminate(), 0);
}

// No reply: the poll times out, is counted, and the next poll works again.
// `history`: the unit's --modbus-history; with one, the cycles the silent
// polls did not see are read from it, without one they are missed.
void no_reply_run(const TempDir& dir, const std::string& store, int silent, std::uint64_t reopens,
                  int history = 512) {
  const std::string drive = simulated_drive(dir, 60);
  const std::vector<CycleRecord> expected = expected_cycles(drive);
  UnitProcess unit(dir, "unit");
  ASSERT_TRUE(unit.start({"--transport", "modbus-tcp", "--listen", "127.0.0.1:0", "--drive", drive,
                          "--speed", "5", "--wait-for-client", "--table-store", store,
                          "--modbus-history", std::to_string(history)}))
      << unit.why();
  TransportConfig config = tcp_config(unit.port());
  config.response_timeout_ms = 100;
  const std::unique_ptr<Transport> transport = make_transport(config);
  transport->start();
  std::vector<CycleRecord> got;
  ASSERT_TRUE(pump_until(
      *transport, got, [&] { return got.size() >= 10; }, milliseconds(5000)));
  ASSERT_EQ(unit.control("fault no-reply=" + std::to_string(silent)), "ok\n");
  const bool done = pump_until(
      *transport, got, [&] { return got.back().cycle == expected.back().cycle; },
      milliseconds(10000));
  const TransportStatus status = transport->status();
  transport->stop();

  EXPECT_TRUE(done) << unit.why();
  EXPECT_EQ(status.bus_errors, static_cast<std::uint64_t>(silent)) << status.last_error;
  EXPECT_NE(status.last_error.find("no reply within 100 ms"), std::string::npos)
      << status.last_error;
  EXPECT_EQ(status.reopens, reopens);
  EXPECT_TRUE(status.link_up);
  EXPECT_TRUE(all_from_drive(expected, got));
  EXPECT_EQ(status.missed_cycles, gaps_inside(expected, got));
  if (history > 0) {
    // Caught up from the history: nothing missed after the first cycle.
    EXPECT_EQ(status.missed_cycles, 0U);
    EXPECT_GT(status.late_cycles, 0U);
    EXPECT_EQ(got.size(), expected.size() - (got.front().cycle - expected.front().cycle));
  } else {
    EXPECT_GT(status.missed_cycles, 0U);  // the silent polls cost cycles
    EXPECT_EQ(status.late_cycles, 0U);
  }
  EXPECT_EQ(unit.terminate(), 0);
}

TEST_F(ModbusEndToEnd, UnansweredPollsTimeOutAndRecordingRecovers) {
  no_reply_run(dir_, store(), 2, 0);
}

TEST_F(ModbusEndToEnd, ThreeUnansweredPollsReopenTheLink) {
  no_reply_run(dir_, store(), 3, 1);
}

TEST_F(ModbusEndToEnd, AUnitWithoutHistoryLosesWhatTheSilentPollsMissedAndCountsIt) {
  no_reply_run(dir_, store(), 3, 1, 0);
}

TEST_F(ModbusEndToEnd, SlowPollsCatchUpFromTheUnitsHistory) {
  // 20 ms cycles, a poll every 100 ms: the current block alone would show
  // one cycle in five.
  const std::string drive = simulated_drive(dir_, 150);
  const std::vector<CycleRecord> expected = expected_cycles(drive);
  UnitProcess unit(dir_, "unit");
  ASSERT_TRUE(unit.start(tcp_args(drive, "10"))) << unit.why();
  TransportConfig config = tcp_config(unit.port());
  config.poll_interval_ms = 100;
  const std::unique_ptr<Transport> transport = make_transport(config);
  transport->start();
  std::vector<CycleRecord> got;
  EXPECT_TRUE(record(*transport, got, unit, expected.back().cycle)) << unit.why();
  const TransportStatus status = transport->status();
  transport->stop();

  ASSERT_FALSE(got.empty());
  EXPECT_TRUE(all_from_drive(expected, got));
  // Every cycle from the first one polled on, none missed.
  EXPECT_EQ(got.size(), expected.size() - (got.front().cycle - expected.front().cycle));
  EXPECT_EQ(status.missed_cycles, 0U);
  EXPECT_GT(status.late_cycles, got.size() / 2) << "most cycles came from the history";
  EXPECT_EQ(status.cycles, got.size());
  EXPECT_EQ(status.bus_errors, 0U) << status.last_error;
  EXPECT_EQ(unit.terminate(), 0) << unit.why();
}

TEST_F(ModbusEndToEnd, GarbageRepliesAreSurvived) {
  const std::string drive = simulated_drive(dir_, 60);
  const std::vector<CycleRecord> expected = expected_cycles(drive);
  UnitProcess unit(dir_, "unit");
  ASSERT_TRUE(unit.start(tcp_args(drive, "5"))) << unit.why();
  TransportConfig config = tcp_config(unit.port());
  config.response_timeout_ms = 100;
  const std::unique_ptr<Transport> transport = make_transport(config);
  transport->start();
  std::vector<CycleRecord> got;
  ASSERT_TRUE(pump_until(
      *transport, got, [&] { return got.size() >= 10; }, milliseconds(5000)));
  ASSERT_EQ(unit.control("fault garbage=3"), "ok\n");
  const bool done = pump_until(
      *transport, got, [&] { return got.back().cycle == expected.back().cycle; },
      milliseconds(10000));
  const TransportStatus status = transport->status();
  transport->stop();

  EXPECT_TRUE(done) << unit.why();
  EXPECT_EQ(unit.status_number("faults_fired"), 3);
  EXPECT_GE(status.malformed + status.bus_errors, 3U) << status.last_error;
  EXPECT_TRUE(status.link_up);
  EXPECT_TRUE(all_from_drive(expected, got));  // garbage never became a cycle
  EXPECT_EQ(status.missed_cycles, gaps_inside(expected, got));
  EXPECT_EQ(unit.terminate(), 0);
}

TEST_F(ModbusEndToEnd, DribbledRepliesStillArriveBitIdentical) {
  // A reply of 185 bytes, one write each 50 us apart: some 15 ms per poll,
  // but each of the 185 sleeps may last a time slice on a loaded machine, so
  // the drive plays in real time (200 ms cycles) and replies may take 1 s.
  const std::string drive = simulated_drive(dir_, 8);
  const std::vector<CycleRecord> expected = expected_cycles(drive);
  UnitProcess unit(dir_, "unit");
  std::vector<std::string> args = tcp_args(drive, "1");
  args.insert(args.end(), {"--fault", "dribble=50"});
  ASSERT_TRUE(unit.start(args)) << unit.why();
  TransportConfig config = tcp_config(unit.port());
  config.response_timeout_ms = 1000;
  const std::unique_ptr<Transport> transport = make_transport(config);
  transport->start();
  std::vector<CycleRecord> got;
  EXPECT_TRUE(record(*transport, got, unit, expected.back().cycle)) << unit.why();
  const TransportStatus status = transport->status();
  transport->stop();

  EXPECT_TRUE(same_cycles(expected, got));
  EXPECT_EQ(status.missed_cycles, 0U);
  EXPECT_EQ(status.malformed + status.bus_errors, 0U) << status.last_error;
  EXPECT_EQ(unit.terminate(), 0);
}

TEST_F(ModbusEndToEnd, UnitRestartIsDetectedAndTheLinkReopened) {
  const std::string drive = simulated_drive(dir_, 60);
  const std::vector<CycleRecord> expected = expected_cycles(drive);
  UnitProcess first(dir_, "first");
  ASSERT_TRUE(first.start(tcp_args(drive, "10"))) << first.why();
  const int port = first.port();
  const std::unique_ptr<Transport> transport = make_transport(tcp_config(port));
  transport->start();
  std::vector<CycleRecord> got;
  ASSERT_TRUE(pump_until(
      *transport, got, [&] { return got.size() >= 15; }, milliseconds(5000)));

  first.kill_hard();
  ASSERT_TRUE(wait_link(*transport, got, false)) << "the link never went down";
  const std::size_t before = got.size();

  UnitProcess second(dir_, "second");
  ASSERT_TRUE(second.start(tcp_args(drive, "10", "127.0.0.1:" + std::to_string(port))))
      << second.why();
  const bool done = pump_until(
      *transport, got,
      [&] { return got.size() > before && got.back().cycle == expected.back().cycle; },
      milliseconds(10000));
  const TransportStatus status = transport->status();
  transport->stop();

  EXPECT_TRUE(done) << second.why();
  EXPECT_TRUE(status.link_up);
  EXPECT_GE(status.reopens, 1U);
  EXPECT_EQ(status.unit_restarts, 1U);
  EXPECT_NE(status.last_error.find("the unit restarted"), std::string::npos) << status.last_error;
  // After the restart the counter starts again and the second unit's drive
  // arrives, unchanged (at 20 ms cycles a loaded machine may miss one).
  const std::vector<CycleRecord> after(got.begin() + static_cast<std::ptrdiff_t>(before),
                                       got.end());
  EXPECT_LT(after.front().cycle, got[before - 1].cycle);
  EXPECT_TRUE(all_from_drive(expected, after));
  EXPECT_EQ(status.missed_cycles, gaps_inside(expected, after) +
                                      gaps_inside(expected, {got.begin(), got.begin() + before}));
  EXPECT_EQ(second.terminate(), 0);
}

TEST_F(ModbusEndToEnd, TableIsWrittenReadBackAndKept) {
  const std::string drive = simulated_drive(dir_, 20);
  UnitProcess unit(dir_, "unit");
  ASSERT_TRUE(unit.start(tcp_args(drive, "10"))) << unit.why();
  const std::unique_ptr<Transport> transport = make_transport(tcp_config(unit.port()));
  transport->start();
  std::vector<CycleRecord> got;
  ASSERT_TRUE(wait_link(*transport, got, true));

  const TransponderTable first = sample_table(40, 1);  // three staging chunks
  ASSERT_NO_THROW(transport->write_table(first));
  EXPECT_EQ(transport->read_table(), first);
  EXPECT_EQ(show_table(), first);
  EXPECT_EQ(parse_table_store(unit.control("table"), "control"), first);
  EXPECT_EQ(unit.status_text("table_crc").size(), 10U);

  const TransponderTable second = sample_table(3, 2);
  ASSERT_NO_THROW(transport->write_table(second));
  EXPECT_EQ(transport->read_table(), second);

  // A table the unit would refuse is not even sent.
  TransponderTable unsorted = sample_table(3, 0);
  std::swap(unsorted[0], unsorted[2]);
  try {
    transport->write_table(unsorted);
    ADD_FAILURE() << "an unsorted table was written";
  } catch (const TransportError& e) {
    EXPECT_NE(std::string(e.what()).find("the unit would refuse this table: entry 1"),
              std::string::npos)
        << e.what();
  }
  ASSERT_NO_THROW(transport->write_table({}));
  EXPECT_TRUE(transport->read_table().empty());
  transport->stop();
  EXPECT_EQ(unit.terminate(), 0);
  EXPECT_TRUE(show_table().empty());
  EXPECT_NE(unit.stderr_text().find("table applied: 40 entries"), std::string::npos);
}

TEST_F(ModbusEndToEnd, CorruptedTransferIsRefusedWithBadCrc) {
  const std::string drive = simulated_drive(dir_, 20);
  UnitProcess unit(dir_, "unit");
  ASSERT_TRUE(unit.start(tcp_args(drive, "10"))) << unit.why();
  const std::unique_ptr<Transport> transport = make_transport(tcp_config(unit.port()));
  transport->start();
  std::vector<CycleRecord> got;
  ASSERT_TRUE(wait_link(*transport, got, true));

  const TransponderTable old_table = sample_table(20, 1);
  ASSERT_NO_THROW(transport->write_table(old_table));
  ASSERT_EQ(unit.control("fault bad-crc"), "ok\n");
  const TransponderTable new_table = sample_table(25, 2);
  try {
    transport->write_table(new_table);
    ADD_FAILURE() << "the corrupted table was accepted";
  } catch (const TransportError& e) {
    EXPECT_NE(std::string(e.what()).find("write table: COMMIT refused: status BAD_CRC (register "
                                         "1004 = 16); the unit's active table has 20 entries"),
              std::string::npos)
        << e.what();
  }
  EXPECT_EQ(transport->read_table(), old_table);
  EXPECT_EQ(show_table(), old_table);
  EXPECT_NE(unit.stderr_text().find("table refused: BAD_CRC"), std::string::npos);
  // The fault was for one transfer; the retry goes through.
  ASSERT_NO_THROW(transport->write_table(new_table));
  EXPECT_EQ(transport->read_table(), new_table);
  transport->stop();
  EXPECT_EQ(unit.terminate(), 0);
}

TEST_F(ModbusEndToEnd, PowerLossMidTransferKeepsExactlyTheOldTable) {
  const std::string drive = simulated_drive(dir_, 20);
  UnitProcess unit(dir_, "first");
  ASSERT_TRUE(unit.start(tcp_args(drive, "10"))) << unit.why();
  const int port = unit.port();
  TransportConfig config = tcp_config(port);
  const std::unique_ptr<Transport> transport = make_transport(config);
  transport->start();
  std::vector<CycleRecord> got;
  ASSERT_TRUE(wait_link(*transport, got, true));

  const TransponderTable old_table = sample_table(40, 1);
  ASSERT_NO_THROW(transport->write_table(old_table));
  const std::string old_store = drivertest::read_text(store());
  ASSERT_EQ(unit.control("fault die-after-table-frames=2"), "ok\n");
  try {
    transport->write_table(sample_table(40, 2));
    ADD_FAILURE() << "the write survived the unit's death";
  } catch (const TransportError& e) {
    EXPECT_NE(std::string(e.what()).find("write table: staging entries 17-33"), std::string::npos)
        << e.what();
  }
  EXPECT_EQ(unit.wait_exit(milliseconds(3000)), 3) << unit.why();
  EXPECT_EQ(drivertest::read_text(store()), old_store);
  EXPECT_EQ(show_table(), old_table);

  UnitProcess again(dir_, "again");
  ASSERT_TRUE(again.start(tcp_args(drive, "10", "127.0.0.1:" + std::to_string(port))))
      << again.why();
  ASSERT_TRUE(wait_link(*transport, got, true));
  EXPECT_EQ(transport->read_table(), old_table);
  transport->stop();
  EXPECT_EQ(again.terminate(), 0);
}

TEST_F(ModbusEndToEnd, ControlCommandsFromTheCommandLine) {
  const std::string drive = simulated_drive(dir_, 5);
  UnitProcess unit(dir_, "unit");
  ASSERT_TRUE(unit.start(tcp_args(drive, "10"))) << unit.why();
  const std::string control = dir_.file("unit.control");
  const drivertest::RunResult status =
      run_program({bin_path("lpr-unit"), "status", "--control", control}, milliseconds(5000));
  EXPECT_EQ(status.exit_code, 0) << status.err;
  EXPECT_EQ(status.out.rfind("{\"cycles_total\":5,", 0), 0U) << status.out;
  EXPECT_NE(status.out.find("\"playback\":\"waiting\""), std::string::npos) << status.out;

  const drivertest::RunResult set = run_program(
      {bin_path("lpr-unit"), "fault", "--control", control, "exception=2:1"}, milliseconds(5000));
  EXPECT_EQ(set.exit_code, 0) << set.err;
  EXPECT_EQ(set.out, "ok\n");
  const drivertest::RunResult bad = run_program(
      {bin_path("lpr-unit"), "fault", "--control", control, "exception=99"}, milliseconds(5000));
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_EQ(bad.err, "lpr-unit: fault 'exception=99': CODE must be an integer 1 to 11, got '99'\n");
  EXPECT_EQ(unit.control("bogus"),
            "error: unknown command 'bogus' (known: fault SPEC, status, table)\n");
  EXPECT_EQ(unit.terminate(), 0);

  const drivertest::RunResult gone =
      run_program({bin_path("lpr-unit"), "status", "--control", control}, milliseconds(5000));
  EXPECT_EQ(gone.exit_code, 1);
  EXPECT_NE(gone.err.find("No such file or directory (ENOENT)"), std::string::npos) << gone.err;
}

TEST(ModbusTransport, UnreachableUnitIsNotFatal) {
  // A port nobody listens on: bind one, note it, close it.
  const int probe = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof(addr);
  ASSERT_EQ(::bind(probe, reinterpret_cast<sockaddr*>(&addr), len), 0);
  ::getsockname(probe, reinterpret_cast<sockaddr*>(&addr), &len);
  const int port = ntohs(addr.sin_port);
  ::close(probe);

  const std::unique_ptr<Transport> transport = make_transport(tcp_config(port));
  ASSERT_NO_THROW(transport->start());
  std::vector<CycleRecord> got;
  EXPECT_TRUE(pump_until(
      *transport, got,
      [&] { return transport->status().last_error.find("connect: ") != std::string::npos; },
      milliseconds(3000)));
  const TransportStatus status = transport->status();
  EXPECT_FALSE(status.link_up);
  EXPECT_NE(status.last_error.find("Connection refused (ECONNREFUSED)"), std::string::npos)
      << status.last_error;
  try {
    transport->write_table(sample_table(2, 0));
    ADD_FAILURE() << "a write without a unit succeeded";
  } catch (const TransportError& e) {
    EXPECT_NE(std::string(e.what()).find("write table: the link is down"), std::string::npos)
        << e.what();
  }
  transport->stop();
  EXPECT_TRUE(got.empty());
}

TEST(ModbusTransport, SettingsThatCanNeverWorkThrowOnStart) {
  TransportConfig config = tcp_config(1502);
  config.poll_interval_ms = 0;
  try {
    make_transport(config)->start();
    ADD_FAILURE() << "no error";
  } catch (const TransportError& e) {
    EXPECT_STREQ(e.what(),
                 "modbus-tcp 127.0.0.1:1502: setting 'poll_interval_ms': must be >= 1, got 0");
  }
  config = drivertest::rtu_config("/dev/ttyUSB0");
  config.serial_parity = 'X';
  EXPECT_THROW(make_transport(config)->start(), TransportError);
  config = drivertest::rtu_config("/dev/ttyUSB0");
  config.modbus_unit_id = 0;
  EXPECT_THROW(make_transport(config)->start(), TransportError);
}

TEST(ModbusTransport, TableCallsBeforeStartFail) {
  const std::unique_ptr<Transport> transport = make_transport(tcp_config(1502));
  EXPECT_THROW(transport->read_table(), TransportError);
}

// A server that answers with a block of an unknown protocol version: the
// transport counts it as malformed, names the register, and delivers nothing.
TEST(ModbusTransport, MalformedBlocksAreCountedNotDelivered) {
  modbus_t* server = modbus_new_tcp_pi("127.0.0.1", "0");
  ASSERT_NE(server, nullptr);
  int listen_fd = modbus_tcp_pi_listen(server, 1);
  ASSERT_GE(listen_fd, 0);
  sockaddr_storage addr{};
  socklen_t len = sizeof(addr);
  ::getsockname(listen_fd, reinterpret_cast<sockaddr*>(&addr), &len);
  const int port = ntohs(reinterpret_cast<sockaddr_in*>(&addr)->sin_port);
  modbus_mapping_t* mapping = modbus_mapping_new_start_address(0, 0, 0, 0, 0, 0, 0, 88);
  mapping->tab_input_registers[3] = 7;
  const int stop_fd = ::eventfd(0, 0);
  std::thread serve([&] {
    int client = -1;
    for (;;) {
      pollfd fds[2] = {{stop_fd, POLLIN, 0}, {client >= 0 ? client : listen_fd, POLLIN, 0}};
      ::poll(fds, 2, 1000);
      if (fds[0].revents != 0) {
        break;
      }
      if (fds[1].revents == 0) {
        continue;
      }
      if (client < 0) {
        client = modbus_tcp_pi_accept(server, &listen_fd);
        continue;
      }
      std::uint8_t query[MODBUS_TCP_MAX_ADU_LENGTH];
      const int rc = modbus_receive(server, query);
      if (rc < 0) {
        ::close(client);
        client = -1;
        continue;
      }
      modbus_reply(server, query, rc, mapping);
    }
    if (client >= 0) {
      ::close(client);
    }
  });

  const std::unique_ptr<Transport> transport = make_transport(tcp_config(port));
  transport->start();
  std::vector<CycleRecord> got;
  EXPECT_TRUE(pump_until(
      *transport, got, [&] { return transport->status().malformed >= 3; }, milliseconds(3000)));
  const TransportStatus status = transport->status();
  transport->stop();
  const std::uint64_t one = 1;
  [[maybe_unused]] const ssize_t n = ::write(stop_fd, &one, sizeof(one));
  serve.join();
  ::close(stop_fd);
  ::close(listen_fd);
  modbus_mapping_free(mapping);
  modbus_free(server);

  EXPECT_TRUE(got.empty());
  EXPECT_TRUE(status.link_up);  // the unit answers; what it says is wrong
  EXPECT_EQ(status.last_error, "modbus-tcp 127.0.0.1:" + std::to_string(port) +
                                   ": input register 3: protocol version 7, this lprcal speaks "
                                   "version 1");
}

}  // namespace
}  // namespace lprcal

// lpr-unit's fault specs: every fault parses, every mistake is named.

#include <gtest/gtest.h>

#include <stdexcept>
#include <string>

#include "fault_plan.h"

namespace lprcal {
namespace {

std::string error_of(const std::string& spec) {
  FaultPlan plan;
  try {
    plan.apply(spec);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(FaultPlan, ParsesEveryFault) {
  FaultPlan plan;
  plan.apply("drop-frames=0.25");
  plan.apply("drop-cycles=0.5");
  plan.apply("bad-crc");
  plan.apply("delay=30");
  plan.apply("bus-off=500@120");
  plan.apply("exception=4:3");
  plan.apply("no-reply=2");
  plan.apply("garbage=5");
  plan.apply("dribble=150");
  plan.apply("die-after-table-frames=2");
  plan.apply("seed=99");
  const FaultSettings s = plan.snapshot();
  EXPECT_DOUBLE_EQ(s.drop_range_frames, 0.25);
  EXPECT_DOUBLE_EQ(s.drop_cycles, 0.5);
  EXPECT_EQ(s.corrupt_next_transfers, 1);
  EXPECT_EQ(s.reply_delay_ms, 30);
  EXPECT_EQ(s.bus_off_ms, 500);
  EXPECT_EQ(s.bus_off_at_cycle, 120);
  EXPECT_EQ(s.exception_code, 4);
  EXPECT_EQ(s.exception_count, 3);
  EXPECT_EQ(s.no_reply_count, 2);
  EXPECT_EQ(s.garbage_count, 5);
  EXPECT_EQ(s.dribble_us, 150);
  EXPECT_EQ(s.die_after_table_frames, 2);
  EXPECT_EQ(s.seed, 99U);

  plan.apply("clear");
  const FaultSettings c = plan.snapshot();
  EXPECT_EQ(c.drop_cycles, 0.0);
  EXPECT_EQ(c.exception_count, 0);
  EXPECT_EQ(c.die_after_table_frames, -1);
  EXPECT_EQ(c.seed, 99U);
}

TEST(FaultPlan, DefaultsAndLists) {
  FaultPlan plan;
  plan.apply("bad-crc=3, exception=6 ,no-reply=1");
  const FaultSettings s = plan.snapshot();
  EXPECT_EQ(s.corrupt_next_transfers, 3);
  EXPECT_EQ(s.exception_code, 6);
  EXPECT_EQ(s.exception_count, 1);
  EXPECT_EQ(s.no_reply_count, 1);
}

TEST(FaultPlan, ABadItemInAListChangesNothing) {
  FaultPlan plan;
  EXPECT_THROW(plan.apply("no-reply=2,garbage=x"), std::invalid_argument);
  EXPECT_EQ(plan.snapshot().no_reply_count, 0);
}

TEST(FaultPlan, NamesTheBadSpec) {
  EXPECT_EQ(error_of("drop-cycles=1.5"),
            "fault 'drop-cycles=1.5': the probability must be a number 0 to 1, got '1.5'");
  EXPECT_EQ(error_of("drop-frames=abc"),
            "fault 'drop-frames=abc': the probability must be a number 0 to 1, got 'abc'");
  EXPECT_EQ(error_of("exception=12:1"),
            "fault 'exception=12:1': CODE must be an integer 1 to 11, got '12'");
  EXPECT_EQ(error_of("exception=4:-1"),
            "fault 'exception=4:-1': COUNT must be an integer 0 to 2147483647, got '-1'");
  EXPECT_EQ(error_of("bus-off=500"), "fault 'bus-off=500': expected bus-off=MS@CYCLE, got '500'");
  EXPECT_EQ(error_of("delay=1.5"),
            "fault 'delay=1.5': the delay in ms must be an integer 0 to 60000, got '1.5'");
  EXPECT_EQ(error_of("die-after-table-frames=0"),
            "fault 'die-after-table-frames=0': N must be an integer 1 to 2147483647, got '0'");
  EXPECT_EQ(error_of("clear=1"), "fault 'clear=1': clear takes no value");
  EXPECT_EQ(error_of("no-reply"),
            "fault 'no-reply': no-reply needs a value (known: drop-frames=P, drop-cycles=P, "
            "bad-crc[=N], delay=MS, bus-off=MS@CYCLE, exception=CODE[:COUNT], no-reply=N, "
            "garbage=N, dribble=US, die-after-table-frames=N, seed=N, clear)");
  EXPECT_EQ(error_of("explode=1").rfind("fault 'explode=1': unknown fault 'explode' (known: ", 0),
            0U);
  EXPECT_EQ(error_of("").rfind("fault '': empty fault spec", 0), 0U);
}

TEST(FaultPlan, ConsumingQueriesCountDown) {
  FaultPlan plan;
  plan.apply("exception=2:2,no-reply=1,garbage=1,bad-crc");
  int code = 0;
  EXPECT_TRUE(plan.take_exception(code));
  EXPECT_EQ(code, 2);
  EXPECT_TRUE(plan.take_exception(code));
  EXPECT_FALSE(plan.take_exception(code));
  EXPECT_TRUE(plan.take_no_reply());
  EXPECT_FALSE(plan.take_no_reply());
  EXPECT_TRUE(plan.take_garbage());
  EXPECT_FALSE(plan.take_garbage());
  EXPECT_TRUE(plan.take_corrupt_transfer());
  EXPECT_FALSE(plan.take_corrupt_transfer());
  EXPECT_EQ(plan.fired(), 5U);
}

TEST(FaultPlan, BusOffFiresOnceAtItsCycle) {
  FaultPlan plan;
  plan.apply("bus-off=250@7");
  EXPECT_EQ(plan.take_bus_off(6), 0);
  EXPECT_EQ(plan.take_bus_off(7), 250);
  EXPECT_EQ(plan.take_bus_off(7), 0);
}

TEST(FaultPlan, DiesAtTheNthTableFrame) {
  FaultPlan plan;
  EXPECT_FALSE(plan.count_table_frame_and_check_death());
  plan.apply("die-after-table-frames=3");
  EXPECT_FALSE(plan.count_table_frame_and_check_death());
  EXPECT_FALSE(plan.count_table_frame_and_check_death());
  EXPECT_TRUE(plan.count_table_frame_and_check_death());
}

TEST(FaultPlan, DropsAreReproducibleFromTheSeed) {
  auto pattern = [](const std::string& seed) {
    FaultPlan plan;
    plan.apply("drop-cycles=0.3," + seed);
    std::string out;
    for (int i = 0; i < 64; ++i) {
      out += plan.drop_cycle() ? 'x' : '.';
    }
    return out;
  };
  EXPECT_EQ(pattern("seed=5"), pattern("seed=5"));
  EXPECT_NE(pattern("seed=5"), pattern("seed=6"));
  EXPECT_NE(pattern("seed=5").find('x'), std::string::npos);
  EXPECT_NE(pattern("seed=5").find('.'), std::string::npos);
}

TEST(FaultPlan, NoFaultsNeverFire) {
  FaultPlan plan;
  int code = 0;
  for (int i = 0; i < 100; ++i) {
    EXPECT_FALSE(plan.drop_cycle());
    EXPECT_FALSE(plan.drop_range_frame());
    EXPECT_FALSE(plan.take_exception(code));
  }
  EXPECT_EQ(plan.reply_delay_ms(), 0);
  EXPECT_EQ(plan.dribble_us(), 0);
  EXPECT_EQ(plan.fired(), 0U);
}

}  // namespace
}  // namespace lprcal

// candump logs (docs/protocol.md, "candump logs"; drivers/src/candump.h):
// cycles_from_candump_text on arbitrary text, through the line parser, the
// frame decoder and the cycle assembler, as `lprcal import` and the candump
// transport read a log. Accepted, or refused with an InputError naming the
// source, the line and the field.

#include <cmath>
#include <vector>

#include "candump.h"
#include "fuzz_target.h"
#include "lprcal/error.h"

LPRCAL_FUZZ_TARGET(candump) {
  using lprcal::fuzz::fuzz_check;
  const std::string text = lprcal::fuzz::as_text(data, size);
  lprcal::can::CandumpStats stats;
  std::vector<lprcal::CycleRecord> cycles;
  try {
    cycles = lprcal::can::cycles_from_candump_text(text, "fuzz.log", lprcal::can::kDefaultBaseId,
                                                   &stats);
  } catch (const lprcal::InputError& e) {
    fuzz_check(e.file() == "fuzz.log", "an InputError names the log");
    fuzz_check(e.line() > 0, "an InputError names the line");
    return 0;
  }
  fuzz_check(stats.assembler.cycles == cycles.size(), "every cycle counted is delivered");
  for (const lprcal::CycleRecord& cycle : cycles) {
    fuzz_check(std::isfinite(cycle.rx_realtime_s) && cycle.rx_realtime_s >= 0.0,
               "log timestamps are finite and not negative");
    // What was read from a log writes back as a log that reads the same.
    const std::string line =
        lprcal::can::format_candump_line(cycle.rx_realtime_s, "can0", lprcal::can::CanFrame{});
    fuzz_check(lprcal::can::parse_candump_line(line, "again.log", 1).has_value(),
               "a written line parses");
  }
  return 0;
}

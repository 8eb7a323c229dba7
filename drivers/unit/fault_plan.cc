// Fault specs for lpr-unit: parsed strictly (a mistyped fault that silently
// did nothing would make a test pass for the wrong reason).

#include "fault_plan.h"

#include <charconv>
#include <cstdlib>
#include <limits>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace lprcal {
namespace {

constexpr const char* kKnown =
    "drop-frames=P, drop-cycles=P, bad-crc[=N], delay=MS, bus-off=MS@CYCLE, "
    "exception=CODE[:COUNT], no-reply=N, garbage=N, dribble=US, die-after-table-frames=N, "
    "seed=N, clear";

// Modbus exception codes libmodbus can send (modbus_reply_exception refuses
// MODBUS_EXCEPTION_MAX and above).
constexpr int kMaxExceptionCode = 11;

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) {
    s.remove_prefix(1);
  }
  while (!s.empty() &&
         (s.back() == ' ' || s.back() == '\t' || s.back() == '\r' || s.back() == '\n')) {
    s.remove_suffix(1);
  }
  return s;
}

class SpecError {
 public:
  explicit SpecError(std::string_view item) : item_(item) {}
  [[noreturn]] void fail(const std::string& problem) const {
    throw std::invalid_argument("fault '" + item_ + "': " + problem);
  }

 private:
  std::string item_;
};

template <typename Int>
Int parse_int(std::string_view text, Int min, Int max, const char* what, const SpecError& err) {
  Int value{};
  const char* end = text.data() + text.size();
  const auto result = std::from_chars(text.data(), end, value);
  if (text.empty() || result.ec != std::errc() || result.ptr != end || value < min || value > max) {
    err.fail(std::string(what) + " must be an integer " + std::to_string(min) + " to " +
             std::to_string(max) + ", got '" + std::string(text) + "'");
  }
  return value;
}

double parse_probability(std::string_view text, const SpecError& err) {
  const std::string copy(text);
  char* end = nullptr;
  const double value = std::strtod(copy.c_str(), &end);
  if (copy.empty() || end != copy.c_str() + copy.size() || !(value >= 0.0 && value <= 1.0)) {
    err.fail("the probability must be a number 0 to 1, got '" + copy + "'");
  }
  return value;
}

constexpr int kIntMax = std::numeric_limits<int>::max();

}  // namespace

void FaultPlan::apply(const std::string& spec) {
  std::lock_guard<std::mutex> lock(mutex_);
  // All items or none: a list with one bad item changes nothing.
  FaultSettings next = settings_;
  bool reseed = false;
  bool reset_frames = false;
  std::string_view rest(spec);
  if (trim(rest).empty()) {
    throw std::invalid_argument("fault '': empty fault spec (known: " + std::string(kKnown) + ")");
  }
  while (!rest.empty()) {
    const std::size_t comma = rest.find(',');
    const std::string_view item = trim(rest.substr(0, comma));
    rest = comma == std::string_view::npos ? std::string_view() : rest.substr(comma + 1);
    const SpecError err(item);
    const std::size_t eq = item.find('=');
    const std::string_view name = trim(item.substr(0, eq));
    const bool has_value = eq != std::string_view::npos;
    const std::string_view value = has_value ? trim(item.substr(eq + 1)) : std::string_view();
    auto need_value = [&] {
      if (!has_value) {
        err.fail(std::string(name) + " needs a value (known: " + kKnown + ")");
      }
    };

    if (name == "drop-frames") {
      need_value();
      next.drop_range_frames = parse_probability(value, err);
    } else if (name == "drop-cycles") {
      need_value();
      next.drop_cycles = parse_probability(value, err);
    } else if (name == "bad-crc") {
      next.corrupt_next_transfers = has_value ? parse_int(value, 0, kIntMax, "N", err) : 1;
    } else if (name == "delay") {
      need_value();
      next.reply_delay_ms = parse_int(value, 0, 60000, "the delay in ms", err);
    } else if (name == "bus-off") {
      need_value();
      const std::size_t at = value.find('@');
      if (at == std::string_view::npos) {
        err.fail("expected bus-off=MS@CYCLE, got '" + std::string(value) + "'");
      }
      next.bus_off_ms = parse_int(trim(value.substr(0, at)), 1, 60000, "MS", err);
      next.bus_off_at_cycle = parse_int<std::int64_t>(
          trim(value.substr(at + 1)), 0, std::numeric_limits<std::uint32_t>::max(), "CYCLE", err);
    } else if (name == "exception") {
      need_value();
      const std::size_t colon = value.find(':');
      next.exception_code =
          parse_int(trim(value.substr(0, colon)), 1, kMaxExceptionCode, "CODE", err);
      next.exception_count =
          colon == std::string_view::npos
              ? 1
              : parse_int(trim(value.substr(colon + 1)), 0, kIntMax, "COUNT", err);
    } else if (name == "no-reply") {
      need_value();
      next.no_reply_count = parse_int(value, 0, kIntMax, "N", err);
    } else if (name == "garbage") {
      need_value();
      next.garbage_count = parse_int(value, 0, kIntMax, "N", err);
    } else if (name == "dribble") {
      need_value();
      next.dribble_us = parse_int(value, 0, 1000000, "the gap in us", err);
    } else if (name == "die-after-table-frames") {
      need_value();
      next.die_after_table_frames = parse_int(value, 1, kIntMax, "N", err);
      reset_frames = true;
    } else if (name == "seed") {
      need_value();
      next.seed = parse_int<std::uint64_t>(value, 0, std::numeric_limits<std::uint64_t>::max(),
                                           "the seed", err);
      reseed = true;
    } else if (name == "clear") {
      if (has_value) {
        err.fail("clear takes no value");
      }
      const std::uint64_t seed = next.seed;
      next = FaultSettings{};
      next.seed = seed;
      reset_frames = true;
    } else if (name.empty()) {
      err.fail(std::string("empty fault name (known: ") + kKnown + ")");
    } else {
      err.fail("unknown fault '" + std::string(name) + "' (known: " + kKnown + ")");
    }
  }
  settings_ = next;
  if (reseed) {
    rng_.seed(settings_.seed);
  }
  if (reset_frames) {
    table_frames_seen_ = 0;
  }
}

FaultSettings FaultPlan::snapshot() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return settings_;
}

bool FaultPlan::drop_range_frame() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (settings_.drop_range_frames <= 0.0) {
    return false;
  }
  const bool drop =
      std::uniform_real_distribution<double>(0.0, 1.0)(rng_) < settings_.drop_range_frames;
  fired_ += drop ? 1 : 0;
  return drop;
}

bool FaultPlan::drop_cycle() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (settings_.drop_cycles <= 0.0) {
    return false;
  }
  const bool drop = std::uniform_real_distribution<double>(0.0, 1.0)(rng_) < settings_.drop_cycles;
  fired_ += drop ? 1 : 0;
  return drop;
}

bool FaultPlan::take_corrupt_transfer() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (settings_.corrupt_next_transfers <= 0) {
    return false;
  }
  --settings_.corrupt_next_transfers;
  ++fired_;
  return true;
}

bool FaultPlan::take_exception(int& code) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (settings_.exception_count <= 0 || settings_.exception_code == 0) {
    return false;
  }
  --settings_.exception_count;
  code = settings_.exception_code;
  ++fired_;
  return true;
}

bool FaultPlan::take_no_reply() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (settings_.no_reply_count <= 0) {
    return false;
  }
  --settings_.no_reply_count;
  ++fired_;
  return true;
}

bool FaultPlan::take_garbage() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (settings_.garbage_count <= 0) {
    return false;
  }
  --settings_.garbage_count;
  ++fired_;
  return true;
}

int FaultPlan::reply_delay_ms() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return settings_.reply_delay_ms;
}

int FaultPlan::dribble_us() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return settings_.dribble_us;
}

int FaultPlan::take_bus_off(std::int64_t cycle) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (settings_.bus_off_ms <= 0 || settings_.bus_off_at_cycle != cycle) {
    return 0;
  }
  const int ms = settings_.bus_off_ms;
  settings_.bus_off_ms = 0;
  settings_.bus_off_at_cycle = -1;
  ++fired_;
  return ms;
}

bool FaultPlan::count_table_frame_and_check_death() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (settings_.die_after_table_frames < 0) {
    return false;
  }
  ++table_frames_seen_;
  if (table_frames_seen_ < settings_.die_after_table_frames) {
    return false;
  }
  ++fired_;
  return true;
}

std::uint64_t FaultPlan::fired() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return fired_;
}

}  // namespace lprcal

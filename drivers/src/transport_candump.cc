// Replays a candump log as if it were the live bus: the same decoder and
// cycle assembler, cycles stamped with the log's own timestamps, paced by a
// timerfd (or as fast as the loop takes them) so the daemon cannot tell the
// difference except that the source ends.

#include <sys/timerfd.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "can_codec.h"
#include "candump.h"
#include "lprcal/error.h"
#include "transport_can.h"

namespace lprcal {
namespace {

// Records handled per service() call when unpaced: the loop stays responsive
// to its other fds while a long log streams through.
constexpr int kBatch = 4096;

class CandumpTransport final : public Transport {
 public:
  explicit CandumpTransport(const TransportConfig& config) : config_(config) {
    prefix_ = "candump " + config_.candump_path + ": ";
    if (config_.candump_path.empty()) {
      throw TransportError("candump: no log to replay (candump_path is empty)");
    }
    if (const std::string problem = can::base_id_problem(config_.can_base_id); !problem.empty()) {
      throw TransportError(prefix_ + problem);
    }
    if (!(config_.candump_speed >= 0.0) || !std::isfinite(config_.candump_speed)) {
      throw TransportError(prefix_ + "candump_speed must be >= 0 (0 = as fast as possible)");
    }
    timer_ = timerfd_create(CLOCK_MONOTONIC, TFD_NONBLOCK | TFD_CLOEXEC);
    if (timer_ < 0) {
      throw TransportError(prefix_ + "timerfd_create: " + std::strerror(errno));
    }
  }

  ~CandumpTransport() override { close(timer_); }

  std::string kind() const override { return "candump"; }

  void start() override {
    try {
      // One pass first, so a malformed line fails the start, not the replay
      // halfway through.
      can::CandumpReader check(config_.candump_path);
      can::CandumpRecord record;
      while (check.next(record)) {
        // Parsing is the check; the replay reads the file again.
      }
      reader_ = std::make_unique<can::CandumpReader>(config_.candump_path);
    } catch (const InputError& e) {
      throw TransportError(std::string("candump: ") + e.what());
    }
    decoder_ = std::make_unique<can::CandumpDecoder>(config_.can_base_id);
    pending_.reset();
    first_time_.reset();
    start_monotonic_ = monotonic_now_s();
    finished_ = false;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      status_ = TransportStatus{};
      status_.link_up = true;
    }
    arm(0.0);
  }

  void stop() override {
    disarm();
    reader_.reset();
    std::lock_guard<std::mutex> lock(mutex_);
    status_.link_up = false;
  }

  int event_fd() const override { return timer_; }

  void service(std::vector<CycleRecord>& out) override {
    std::uint64_t expirations = 0;
    (void)!read(timer_, &expirations, sizeof expirations);
    if (reader_ == nullptr || finished_) {
      return;
    }
    const bool paced = config_.candump_speed > 0.0;
    int handled = 0;
    try {
      for (;;) {
        if (!pending_.has_value()) {
          can::CandumpRecord record;
          if (!reader_->next(record)) {
            finish();
            break;
          }
          pending_ = std::move(record);
        }
        if (!first_time_.has_value()) {
          first_time_ = pending_->time_s;
        }
        if (paced) {
          const double due =
              start_monotonic_ + (pending_->time_s - *first_time_) / config_.candump_speed;
          const double now = monotonic_now_s();
          if (due > now) {
            arm(due - now);
            break;
          }
        } else if (handled >= kBatch) {
          arm(0.0);
          break;
        }
        CycleRecord cycle;
        if (decoder_->feed(*pending_, cycle)) {
          out.push_back(std::move(cycle));
        }
        pending_.reset();
        ++handled;
      }
    } catch (const InputError& e) {
      // The file changed since start() read it.
      finish();
      std::lock_guard<std::mutex> lock(mutex_);
      status_.last_error = std::string("candump: ") + e.what();
    }
    update_status();
  }

  TransportStatus status() const override {
    std::lock_guard<std::mutex> lock(mutex_);
    return status_;
  }

  bool finished() const override { return finished_; }

  void write_table(const TransponderTable&) override {
    throw TransportError(prefix_ + "a replayed log cannot take a table");
  }

  TransponderTable read_table() override {
    throw TransportError(prefix_ + "a replayed log holds no table to read back");
  }

 private:
  void arm(double seconds) {
    itimerspec spec{};
    // A zero it_value disarms a timerfd; the shortest real delay stands for "now".
    const double s = seconds > 1e-9 ? seconds : 1e-9;
    spec.it_value.tv_sec = static_cast<time_t>(s);
    spec.it_value.tv_nsec = static_cast<long>((s - std::floor(s)) * 1e9);
    if (spec.it_value.tv_sec == 0 && spec.it_value.tv_nsec == 0) {
      spec.it_value.tv_nsec = 1;
    }
    timerfd_settime(timer_, 0, &spec, nullptr);
  }

  void disarm() {
    itimerspec spec{};
    timerfd_settime(timer_, 0, &spec, nullptr);
  }

  void finish() {
    finished_ = true;
    disarm();
    std::lock_guard<std::mutex> lock(mutex_);
    status_.link_up = false;
  }

  void update_status() {
    const can::CandumpStats s = decoder_->stats();
    std::lock_guard<std::mutex> lock(mutex_);
    status_.cycles = s.assembler.cycles;
    status_.ranges = s.assembler.ranges;
    status_.missed_cycles = s.assembler.missed_cycles;
    status_.incomplete_cycles = s.assembler.incomplete_cycles;
    status_.lost_ranges = s.assembler.lost_ranges;
    status_.malformed = s.assembler.malformed;
    status_.bus_errors = s.error_frames;
    if (s.assembler.unit_restarts != status_.unit_restarts) {
      status_.last_error = prefix_ + "unit restarted (cycle counter went back)";
    }
    status_.unit_restarts = s.assembler.unit_restarts;
  }

  TransportConfig config_;
  std::string prefix_;
  int timer_ = -1;
  std::unique_ptr<can::CandumpReader> reader_;
  std::unique_ptr<can::CandumpDecoder> decoder_;
  std::optional<can::CandumpRecord> pending_;
  std::optional<double> first_time_;
  double start_monotonic_ = 0.0;
  std::atomic<bool> finished_{false};

  mutable std::mutex mutex_;
  TransportStatus status_;
};

}  // namespace

std::unique_ptr<Transport> make_candump_transport(const TransportConfig& config) {
  return std::make_unique<CandumpTransport>(config);
}

}  // namespace lprcal

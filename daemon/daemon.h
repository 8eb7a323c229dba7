#pragma once
// lprcald's state machine: idle -> recording -> calibrating -> calibrated ->
// writing -> written (+ failed), persisted in the store so a restart resumes
// where the daemon was. Everything runs on one EventLoop; the solver and the
// blocking table transfer run on one worker thread that reports back through
// an eventfd, and recorded cycles are committed by the CycleWriter's thread.

#include <atomic>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "config.h"
#include "control_server.h"
#include "cycle_writer.h"
#include "event_loop.h"
#include "lprcal/transport.h"
#include "store.h"

namespace lprcal {

class Daemon {
 public:
  // Opens the store (recovering what a kill left), the bus and the control
  // socket. Throws on what cannot work (the caller reports it and exits).
  explicit Daemon(DaemonConfig config);
  ~Daemon();
  Daemon(const Daemon&) = delete;
  Daemon& operator=(const Daemon&) = delete;

  // Runs until SIGTERM/SIGINT; returns the process exit code.
  int run();

 private:
  enum class JobKind { kNone, kCalibrate, kWrite, kRollback, kCompare, kCoverage, kReconcile };
  struct JobResult {
    bool ok = false;
    std::string message;
    nlohmann::json data;
  };
  struct Job {
    JobKind kind = JobKind::kNone;
    std::int64_t id = 0;  // calibration or table write
    std::thread thread;
    std::atomic<bool> cancel{false};
    std::mutex mutex;  // guards finishing, stage, fraction, result
    // Set, under the mutex, once the job has decided to keep its outcome: a
    // cancel after that is refused instead of acknowledged and ignored.
    bool finishing = false;
    std::string stage;
    double fraction = 0.0;
    std::optional<JobResult> result;
  };

  nlohmann::json handle(const nlohmann::json& request, const ControlPeer& peer);
  nlohmann::json cmd_status() const;
  nlohmann::json cmd_record_start(const nlohmann::json& request);
  nlohmann::json cmd_record_stop();
  nlohmann::json cmd_drives() const;
  nlohmann::json cmd_import(const nlohmann::json& request);
  nlohmann::json cmd_export(const nlohmann::json& request) const;
  nlohmann::json cmd_calibrate(const nlohmann::json& request);
  nlohmann::json cmd_cancel();
  nlohmann::json cmd_calibrations() const;
  nlohmann::json cmd_table(const nlohmann::json& request) const;
  nlohmann::json cmd_survey(const nlohmann::json& request) const;
  nlohmann::json cmd_write(const nlohmann::json& request);
  nlohmann::json cmd_rollback();
  nlohmann::json cmd_compare(const nlohmann::json& request);

  void on_bus();
  void on_tick();
  // Hands the received cycles and the missed-cycle count to the writer thread;
  // `all` (record stop, shutdown) waits until it has committed them.
  void commit_pending(bool all = false);
  // Logs the writer's refusals and recoveries (it has no log of its own: the
  // rate limiting lives on the loop).
  void report_writer_status();
  std::size_t cycles_not_committed() const;
  void set_state(const std::string& state, const std::string& detail);
  std::int64_t resolve_calibration(const nlohmann::json& request) const;
  bool job_running() const { return job_ != nullptr && !job_done_; }
  void start_job(JobKind kind, std::int64_t id, std::function<JobResult(Job&)> body);
  void on_job_done();
  void stop_job();

  DaemonConfig config_;
  EventLoop loop_;
  std::unique_ptr<Store> store_;
  std::unique_ptr<CycleWriter> writer_;
  std::unique_ptr<Transport> transport_;
  std::unique_ptr<ControlServer> control_;
  Fd signal_fd_;
  Fd tick_fd_;
  Fd commit_fd_;
  Fd job_fd_;
  DaemonState state_;
  std::string state_before_job_;
  std::vector<CycleRecord> pending_;  // received, not yet handed to writer_
  std::uint64_t missed_at_last_commit_ = 0;
  std::optional<std::uint32_t> last_recorded_cycle_;
  bool resumed_ = false;                  // recording resumed after a restart
  std::uint64_t downtime_missed_ = 0;     // cycles the unit sent while the daemon was down
  std::string last_commit_error_;         // the writer's refusal as last logged
  std::size_t writer_pending_bound_ = 0;  // the writer's count at the last hand-over, or more
  std::string state_save_error_;          // why the last state change is not in the store
  std::unique_ptr<Job> job_;
  bool job_done_ = false;
  nlohmann::json coverage_;
  double last_coverage_s_ = 0.0;
  double next_watchdog_s_ = 0.0;
  double watchdog_period_s_ = 0.0;
  int exit_code_ = 0;
};

}  // namespace lprcal

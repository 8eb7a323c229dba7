#include "daemon.h"

#include <sys/epoll.h>

#include <algorithm>
#include <cmath>
#include <csignal>
#include <stdexcept>

#include "log.h"
#include "lprcal/error.h"
#include "lprcal/io.h"
#include "lprcal/memory.h"
#include "lprcal/solve.h"
#include "survey_json.h"
#include "table_formats.h"

#ifndef LPRCAL_VERSION
#define LPRCAL_VERSION "unknown"
#endif

namespace lprcal {
namespace {

constexpr int kTickMs = 250;

class Cancelled : public std::runtime_error {
 public:
  Cancelled() : std::runtime_error("cancelled") {}
};

const char* job_name(int kind) {
  static const char* const names[] = {"none",    "calibrate", "write",    "rollback",
                                      "compare", "coverage",  "reconcile"};
  return names[kind];
}

nlohmann::json ok_reply() {
  return {{"ok", true}};
}

std::int64_t integer_field(const nlohmann::json& request, const char* name, std::int64_t fallback) {
  if (!request.contains(name) || request[name].is_null()) {
    return fallback;
  }
  if (!request[name].is_number_integer()) {
    throw std::invalid_argument(std::string("request field '") + name + "': must be an integer");
  }
  return request[name].get<std::int64_t>();
}

std::string string_field(const nlohmann::json& request, const char* name,
                         const std::string& fallback) {
  if (!request.contains(name) || request[name].is_null()) {
    return fallback;
  }
  if (!request[name].is_string()) {
    throw std::invalid_argument(std::string("request field '") + name + "': must be a string");
  }
  return request[name].get<std::string>();
}

bool bool_field(const nlohmann::json& request, const char* name) {
  if (!request.contains(name) || request[name].is_null()) {
    return false;
  }
  if (!request[name].is_boolean()) {
    throw std::invalid_argument(std::string("request field '") + name + "': must be true or false");
  }
  return request[name].get<bool>();
}

nlohmann::json drive_json(const DriveInfo& d) {
  return {{"id", d.id},
          {"name", d.name},
          {"origin", d.origin},
          {"state", d.state},
          {"source", d.source},
          {"started_at", d.started_at},
          {"ended_at", d.ended_at},
          {"cycles", d.cycles},
          {"ranges", d.ranges},
          {"missed_cycles", d.missed_cycles},
          {"lost_ranges", d.lost_ranges}};
}

nlohmann::json transport_json(const TransportStatus& s) {
  return {{"link_up", s.link_up},
          {"cycles", s.cycles},
          {"ranges", s.ranges},
          {"missed_cycles", s.missed_cycles},
          {"incomplete_cycles", s.incomplete_cycles},
          {"lost_ranges", s.lost_ranges},
          {"malformed", s.malformed},
          {"bus_errors", s.bus_errors},
          {"reopens", s.reopens},
          {"unit_restarts", s.unit_restarts},
          {"late_cycles", s.late_cycles},
          {"last_error", s.last_error}};
}

std::string solve_options_json(const SolveOptions& options) {
  return nlohmann::json({{"objective", to_string(options.objective)},
                         {"loss", to_string(options.loss)},
                         {"loss_scale_sigmas", options.loss_scale_sigmas},
                         {"reject_sigmas", options.reject_sigmas},
                         {"max_iterations", options.max_iterations},
                         {"linear_solver", to_string(options.linear_solver)},
                         {"threads", options.threads}})
      .dump();
}

bool all_ok_or_known(const Survey& survey) {
  for (const TransponderResult& t : survey.transponders) {
    if (t.status != TransponderStatus::kOk && t.status != TransponderStatus::kKnown) {
      return false;
    }
  }
  return !survey.transponders.empty();
}

nlohmann::json moved_json(const std::vector<MovedTransponder>& moved) {
  nlohmann::json out = nlohmann::json::array();
  for (const MovedTransponder& m : moved) {
    out.push_back(
        {{"transponder", m.id}, {"moved_m", m.distance_m}, {"allowance_m", m.allowance_m}});
  }
  return out;
}

}  // namespace

Daemon::Daemon(DaemonConfig config) : config_(std::move(config)) {
  // Before any thread starts (the bus driver's, the worker): threads inherit
  // the blocked mask, so SIGTERM reaches the signalfd and not a default action.
  signal_fd_ = make_signal_fd();
  store_ = std::make_unique<Store>(config_.database);
  state_ = store_->load_state();
  const bool resume_recording = state_.state == "recording" && state_.drive_id != 0;
  const std::string recovered = store_->recover_after_restart(resume_recording);
  if (!recovered.empty()) {
    log_line(LogPriority::kWarning, recovered);
  }
  writer_ = std::make_unique<CycleWriter>(config_.database,
                                          std::chrono::milliseconds(config_.commit_interval_ms));
  if (resume_recording) {
    writer_->begin(state_.drive_id);
    writer_pending_bound_ = 0;
    last_recorded_cycle_ = store_->last_unit_cycle(state_.drive_id);
    resumed_ = true;
    log_line(LogPriority::kNotice, "resuming the recording of drive " +
                                       std::to_string(state_.drive_id) + " after a restart");
  } else if (state_.state == "calibrating") {
    set_state("failed", "calibration " + std::to_string(state_.calibration_id) +
                            " was interrupted by a restart; run calibrate again");
  }
  transport_ = make_transport(config_.bus);
  transport_->start();
  missed_at_last_commit_ = transport_->status().missed_cycles;

  ControlServerOptions control_options;
  control_options.path = config_.control_socket;
  control_options.group = config_.control_group;
  control_options.max_clients = config_.control_max_clients;
  control_options.max_request_bytes = static_cast<std::size_t>(config_.control_max_request_bytes);
  control_options.idle_timeout_s = config_.control_idle_timeout_s;
  control_ = std::make_unique<ControlServer>(
      loop_, control_options, [this](const nlohmann::json& request, const ControlPeer& peer) {
        return handle(request, peer);
      });

  tick_fd_ = make_periodic_timer(kTickMs);
  commit_fd_ = make_periodic_timer(config_.commit_interval_ms);
  job_fd_ = make_event_fd();
  loop_.add(signal_fd_.get(), EPOLLIN, [this](std::uint32_t) {
    const int signal = read_signal(signal_fd_.get());
    if (signal == SIGTERM || signal == SIGINT) {
      log_line(LogPriority::kNotice, std::string("stopping on ") + strsignal(signal));
      loop_.stop();
    }
  });
  loop_.add(tick_fd_.get(), EPOLLIN, [this](std::uint32_t) {
    read_expirations(tick_fd_.get());
    on_tick();
  });
  loop_.add(commit_fd_.get(), EPOLLIN, [this](std::uint32_t) {
    read_expirations(commit_fd_.get());
    commit_pending();
    report_writer_status();
  });
  loop_.add(job_fd_.get(), EPOLLIN, [this](std::uint32_t) {
    drain_event_fd(job_fd_.get());
    on_job_done();
  });
  loop_.add(transport_->event_fd(), EPOLLIN, [this](std::uint32_t) { on_bus(); });

  const unsigned long long watchdog_us = watchdog_interval_us();
  watchdog_period_s_ = static_cast<double>(watchdog_us) / 2e6;

  if (state_.state == "writing") {
    // Whether the unit applied the interrupted write can only be learnt from the unit.
    start_job(JobKind::kReconcile, 0, [this](Job& job) {
      Store store(config_.database);
      std::optional<TableWriteRecord> last;
      for (const TableWriteRecord& w : store.table_writes()) {
        if (!last || w.id > last->id) {
          last = w;
        }
      }
      if (!last || last->state != "interrupted") {
        return JobResult{false,
                         "a table write was interrupted before its transfer began: the unit "
                         "holds its old table; run write again",
                         {}};
      }
      job.stage = "reading the unit's table";
      const std::uint32_t crc = table_crc(transport_->read_table());
      std::string message;
      bool ok = false;
      if (crc == last->written_crc) {
        message = "table write " + std::to_string(last->id) +
                  " was interrupted after the unit applied it: the unit holds the new table";
        ok = true;
      } else if (crc == last->previous_crc) {
        message = "table write " + std::to_string(last->id) +
                  " was interrupted: the unit holds its old table; run write again";
      } else {
        message = "table write " + std::to_string(last->id) +
                  " was interrupted and the unit holds neither the old nor the new table";
      }
      // The record stays "interrupted"; what the unit holds is this job's result.
      return JobResult{ok, message, {}};
    });
  }
}

Daemon::~Daemon() {
  stop_job();
  if (transport_) {
    transport_->stop();
  }
}

int Daemon::run() {
  notify_ready();
  notify_status(state_.state);
  log_line(LogPriority::kInfo, std::string("lprcald ") + LPRCAL_VERSION +
                                   " ready: " + config_.bus.kind + " bus, state " + state_.state +
                                   ", control socket " + config_.control_socket);
  loop_.run();
  notify_stopping();
  commit_pending(true);
  stop_job();
  return exit_code_;
}

void Daemon::set_state(const std::string& state, const std::string& detail) {
  state_.state = state;
  state_.detail = detail;
  state_.updated_at = realtime_now_s();
  // A full or read-only disk must not take the daemon down with the state it
  // could not save: the state holds in memory, and status says it is unsaved.
  try {
    store_->save_state(state_);
    state_save_error_.clear();
  } catch (const std::exception& e) {
    state_save_error_ = e.what();
    log_limited(LogPriority::kError, "save-state",
                "state " + state + " is not saved (" + state_save_error_ +
                    "); a restart now resumes the state saved before");
  }
  notify_status(detail.empty() ? state : state + ": " + detail);
  log_line(state == "failed" ? LogPriority::kError : LogPriority::kInfo,
           "state " + state + (detail.empty() ? "" : ": " + detail));
}

void Daemon::on_bus() {
  std::vector<CycleRecord> cycles;
  transport_->service(cycles);
  if (state_.state != "recording") {
    return;
  }
  for (CycleRecord& cycle : cycles) {
    // After a restart the unit may still show the cycle committed last.
    if (last_recorded_cycle_ && cycle.cycle == *last_recorded_cycle_) {
      continue;
    }
    // The transport counts gaps between the cycles it saw; the gap between
    // the last cycle stored before a restart and the first one after it
    // (the daemon's downtime) only the daemon can count.
    if (resumed_ && last_recorded_cycle_ && cycle.cycle > *last_recorded_cycle_) {
      downtime_missed_ += cycle.cycle - *last_recorded_cycle_ - 1;
    }
    resumed_ = false;
    last_recorded_cycle_ = cycle.cycle;
    pending_.push_back(std::move(cycle));
  }
  // The writer's count only falls between hand-overs, so the count taken at
  // the last one bounds it: its lock is taken only when the bound is reached.
  const std::size_t limit = static_cast<std::size_t>(config_.max_held_cycles);
  if (pending_.size() + writer_pending_bound_ > limit && cycles_not_committed() > limit) {
    pending_.clear();
    writer_pending_bound_ = 0;
    writer_->discard();
    set_state("failed", "recording of drive " + std::to_string(state_.drive_id) +
                            " stopped: the store refused cycles for too long (" +
                            last_commit_error_ + ")");
  }
}

void Daemon::commit_pending(bool all) {
  if (state_.state != "recording") {
    return;
  }
  const std::uint64_t missed = transport_->status().missed_cycles;
  writer_->hand_over(std::move(pending_), missed - missed_at_last_commit_ + downtime_missed_);
  pending_.clear();
  writer_pending_bound_ = writer_->status().pending_cycles;
  missed_at_last_commit_ = missed;
  downtime_missed_ = 0;
  if (all) {
    writer_->flush();
    report_writer_status();
  }
}

void Daemon::report_writer_status() {
  const CycleWriter::Status writer = writer_->status();
  if (!writer.store_error.empty()) {
    last_commit_error_ = writer.store_error;
    log_limited(LogPriority::kError, "commit",
                std::string("cannot commit ") + std::to_string(writer.pending_cycles) +
                    " recorded cycles, keeping them in memory: " + writer.store_error);
  } else if (!last_commit_error_.empty()) {
    log_line(LogPriority::kNotice, "store accepts cycles again");
    last_commit_error_.clear();
  }
}

std::size_t Daemon::cycles_not_committed() const {
  return pending_.size() + writer_->status().pending_cycles;
}

void Daemon::on_tick() {
  const double now = monotonic_now_s();
  if (watchdog_period_s_ > 0 && now >= next_watchdog_s_) {
    notify_watchdog();
    next_watchdog_s_ = now + watchdog_period_s_;
  }
  control_->expire_idle_clients();
  const TransportStatus bus = transport_->status();
  if (!bus.link_up && !bus.last_error.empty()) {
    log_limited(LogPriority::kWarning, "bus-down", "bus link down: " + bus.last_error, 30.0);
  }
  if (state_.state == "recording" && config_.coverage_interval_s > 0 && !job_running() &&
      now - last_coverage_s_ >= config_.coverage_interval_s) {
    last_coverage_s_ = now;
    commit_pending();
    const std::int64_t drive_id = state_.drive_id;
    start_job(JobKind::kCoverage, drive_id, [this, drive_id](Job& job) {
      Store store(config_.database);
      const Drive drive = store.load_drive(drive_id);
      const Site site = parse_site_toml(read_file(config_.site_file), config_.site_file);
      nlohmann::json per_transponder = nlohmann::json::object();
      for (const RangeMeasurement& r : drive.ranges) {
        auto& entry = per_transponder[std::to_string(r.transponder)];
        if (entry.is_null()) {
          entry = {{"ranges", 0}, {"status", "unobservable"}};
        }
        entry["ranges"] = entry["ranges"].get<int>() + 1;
      }
      std::string summary = "too few ranges yet";
      if (drive.ranges.size() >= 50) {
        SolveOptions options;
        options.threads = 1;  // leave the other core to the recording
        try {
          const Survey survey = solve(drive, site, options, [&job](const std::string&, double) {
            if (job.cancel) {
              throw Cancelled();
            }
          });
          summary = survey.summary.one_line();
          for (const TransponderResult& t : survey.transponders) {
            per_transponder[std::to_string(t.id)]["status"] =
                survey.summary.usable() ? to_string(t.status) : "undetermined";
          }
        } catch (const InputError& e) {
          summary = e.what();
        }
      }
      return JobResult{true,
                       summary,
                       {{"drive", drive_id},
                        {"cycles_so_far", drive.ranges.empty() ? 0 : drive.ranges.back().cycle + 1},
                        {"transponders", per_transponder}}};
    });
  }
}

void Daemon::start_job(JobKind kind, std::int64_t id, std::function<JobResult(Job&)> body) {
  stop_job();
  job_ = std::make_unique<Job>();
  job_done_ = false;
  job_->kind = kind;
  job_->id = id;
  Job* job = job_.get();
  const int notify_fd = job_fd_.get();
  job_->thread = std::thread([job, body = std::move(body), notify_fd]() {
    JobResult result;
    try {
      result = body(*job);
    } catch (const Cancelled&) {
      result = {false, "cancelled", {}};
    } catch (const std::exception& e) {
      result = {false, e.what(), {}};
    }
    // The daemon lives on between jobs: what the solve freed (a port's
    // calibration peaks near 400 MB) goes back to the kernel, not kept.
    lprcal::release_freed_memory();
    {
      const std::lock_guard<std::mutex> lock(job->mutex);
      job->result = std::move(result);
    }
    notify_event_fd(notify_fd);
  });
}

void Daemon::stop_job() {
  if (job_ && job_->thread.joinable()) {
    job_->cancel = true;
    job_->thread.join();
  }
}

void Daemon::on_job_done() {
  if (!job_ || job_done_) {
    return;
  }
  {
    const std::lock_guard<std::mutex> lock(job_->mutex);
    if (!job_->result) {
      return;
    }
  }
  // stop_job() may have joined it already (record stop during a coverage
  // solve); a second join would throw std::system_error (EINVAL).
  if (job_->thread.joinable()) {
    job_->thread.join();
  }
  job_done_ = true;
  const JobResult& result = *job_->result;
  const std::string id = std::to_string(job_->id);
  switch (job_->kind) {
    case JobKind::kCalibrate:
      if (result.ok) {
        set_state("calibrated", "calibration " + id + ": " + result.message);
      } else if (result.message == "cancelled") {
        set_state(state_before_job_, "calibration " + id + " cancelled");
      } else {
        set_state("failed", "calibration " + id + ": " + result.message);
      }
      break;
    case JobKind::kWrite:
    case JobKind::kRollback:
    case JobKind::kReconcile:
      set_state(result.ok ? "written" : "failed", result.message);
      break;
    case JobKind::kCoverage:
      coverage_ = result.data;
      coverage_["summary"] = result.message;
      break;
    case JobKind::kCompare:
    case JobKind::kNone:
      break;
  }
  // State changes log themselves; a comparison changes no state.
  if (job_->kind == JobKind::kCompare) {
    log_line(
        result.ok ? LogPriority::kInfo : LogPriority::kWarning,
        std::string(job_name(static_cast<int>(job_->kind))) + " " + id + ": " + result.message);
  }
}

nlohmann::json Daemon::handle(const nlohmann::json& request, const ControlPeer&) {
  // A job's thread stores its result before the loop hears of it: a request
  // in between would see the job finished and the daemon still in the state
  // the job was to end. Taken in first, no reply sees it half finished.
  on_job_done();
  const std::string cmd = request["cmd"].get<std::string>();
  if (cmd == "status") {
    return cmd_status();
  }
  if (cmd == "record-start") {
    return cmd_record_start(request);
  }
  if (cmd == "record-stop") {
    return cmd_record_stop();
  }
  if (cmd == "drives") {
    return cmd_drives();
  }
  if (cmd == "import") {
    return cmd_import(request);
  }
  if (cmd == "export") {
    return cmd_export(request);
  }
  if (cmd == "calibrate") {
    return cmd_calibrate(request);
  }
  if (cmd == "cancel") {
    return cmd_cancel();
  }
  if (cmd == "calibrations") {
    return cmd_calibrations();
  }
  if (cmd == "table") {
    return cmd_table(request);
  }
  if (cmd == "survey") {
    return cmd_survey(request);
  }
  if (cmd == "write") {
    return cmd_write(request);
  }
  if (cmd == "rollback") {
    return cmd_rollback();
  }
  if (cmd == "compare") {
    return cmd_compare(request);
  }
  return ControlServer::error_reply(
      "unknown command '" + cmd +
      "' (known: status, record-start, record-stop, drives, import, export, calibrate, cancel, "
      "calibrations, table, survey, write, rollback, compare)");
}

nlohmann::json Daemon::cmd_status() const {
  nlohmann::json reply = ok_reply();
  reply["version"] = LPRCAL_VERSION;
  reply["state"] = state_.state;
  reply["detail"] = state_.detail;
  reply["drive"] = state_.drive_id;
  reply["calibration"] = state_.calibration_id;
  if (!state_save_error_.empty()) {
    reply["state_save_error"] = state_save_error_;
  }
  reply["bus"] = transport_json(transport_->status());
  reply["bus"]["kind"] = config_.bus.kind;
  if (state_.state == "recording") {
    const CycleWriter::Status writer = writer_->status();
    nlohmann::json recording = {{"pending_cycles", pending_.size() + writer.pending_cycles},
                                {"store_error", writer.store_error}};
    if (const std::optional<DriveInfo> drive = store_->drive(state_.drive_id)) {
      recording["drive"] = drive_json(*drive);
    }
    reply["recording"] = recording;
    reply["coverage"] = coverage_;
  }
  if (job_) {
    const std::lock_guard<std::mutex> lock(job_->mutex);
    nlohmann::json job = {{"kind", job_name(static_cast<int>(job_->kind))},
                          {"id", job_->id},
                          {"running", !job_done_},
                          {"stage", job_->stage},
                          {"fraction", job_->fraction}};
    // Finished once the loop has taken the result in (on_job_done), not as
    // soon as the thread has stored it: the state changes with the former.
    if (job_done_ && job_->result) {
      job["ok"] = job_->result->ok;
      job["message"] = job_->result->message;
      job["data"] = job_->result->data;
    }
    reply["job"] = job;
  }
  return reply;
}

nlohmann::json Daemon::cmd_record_start(const nlohmann::json& request) {
  if (state_.state == "recording") {
    return ControlServer::error_reply("already recording drive " + std::to_string(state_.drive_id) +
                                      " (lprcal record stop ends it)");
  }
  if (job_running() && job_->kind != JobKind::kCoverage) {
    return ControlServer::error_reply(std::string("cannot record while a ") +
                                      job_name(static_cast<int>(job_->kind)) + " is running");
  }
  const std::string name = string_field(
      request, "name", "drive " + std::to_string(static_cast<long long>(realtime_now_s())));
  const std::string source = config_.bus.kind;
  state_.drive_id = store_->begin_drive(name, source);
  pending_.clear();
  writer_->begin(state_.drive_id);
  writer_pending_bound_ = 0;
  last_recorded_cycle_.reset();
  missed_at_last_commit_ = transport_->status().missed_cycles;
  coverage_ = nlohmann::json();
  last_coverage_s_ = monotonic_now_s();
  set_state("recording", "drive " + std::to_string(state_.drive_id) + " '" + name + "'");
  nlohmann::json reply = ok_reply();
  reply["drive"] = state_.drive_id;
  return reply;
}

nlohmann::json Daemon::cmd_record_stop() {
  if (state_.state != "recording") {
    return ControlServer::error_reply("not recording (state " + state_.state + ")");
  }
  // Whatever arrived up to now belongs to the drive.
  on_bus();
  commit_pending(true);
  if (const std::size_t left = cycles_not_committed(); left > 0) {
    return ControlServer::error_reply(
        "cannot stop: " + std::to_string(left) + " cycles are not yet committed (" +
        writer_->status().store_error + "); free the storage and stop again");
  }
  if (job_running()) {
    stop_job();
    on_job_done();
  }
  store_->finish_drive(state_.drive_id, "complete");
  const std::optional<DriveInfo> drive = store_->drive(state_.drive_id);
  set_state("idle", "drive " + std::to_string(state_.drive_id) +
                        " recorded: " + std::to_string(drive ? drive->cycles : 0) + " cycles, " +
                        std::to_string(drive ? drive->ranges : 0) + " ranges, " +
                        std::to_string(drive ? drive->missed_cycles : 0) + " missed cycles");
  nlohmann::json reply = ok_reply();
  reply["drive"] = drive ? drive_json(*drive) : nlohmann::json();
  return reply;
}

nlohmann::json Daemon::cmd_drives() const {
  nlohmann::json list = nlohmann::json::array();
  for (const DriveInfo& d : store_->drives()) {
    list.push_back(drive_json(d));
  }
  nlohmann::json reply = ok_reply();
  reply["drives"] = list;
  return reply;
}

nlohmann::json Daemon::cmd_import(const nlohmann::json& request) {
  const std::string csv = string_field(request, "csv", "");
  const std::string source = string_field(request, "source", "import.csv");
  const std::string name = string_field(request, "name", source);
  const Drive drive = parse_drive_csv(csv, source);  // InputError names source:line
  if (drive.ranges.empty()) {
    return ControlServer::error_reply(source + ": the drive has no ranges");
  }
  nlohmann::json reply = ok_reply();
  reply["drive"] = store_->import_drive(name, drive);
  return reply;
}

nlohmann::json Daemon::cmd_export(const nlohmann::json& request) const {
  const std::int64_t id = integer_field(request, "drive", state_.drive_id);
  if (!store_->drive(id)) {
    return ControlServer::error_reply("no drive " + std::to_string(id) +
                                      " (lprcal drives lists them)");
  }
  nlohmann::json reply = ok_reply();
  reply["csv"] = format_drive_csv(store_->load_drive(id));
  return reply;
}

nlohmann::json Daemon::cmd_calibrate(const nlohmann::json& request) {
  if (state_.state == "recording") {
    return ControlServer::error_reply("cannot calibrate while recording drive " +
                                      std::to_string(state_.drive_id) +
                                      ": stop the recording first (lprcal record stop)");
  }
  if (job_running()) {
    return ControlServer::error_reply(std::string("busy: a ") +
                                      job_name(static_cast<int>(job_->kind)) + " is running");
  }
  std::int64_t drive_id = integer_field(request, "drive", 0);
  if (drive_id == 0) {
    for (const DriveInfo& d : store_->drives()) {
      drive_id = std::max(drive_id, d.id);
    }
  }
  const std::optional<DriveInfo> drive = store_->drive(drive_id);
  if (!drive) {
    return ControlServer::error_reply(drive_id == 0 ? std::string("no drive recorded yet")
                                                    : "no drive " + std::to_string(drive_id));
  }
  const std::string site_text = read_file(config_.site_file);
  const Site site = parse_site_toml(site_text, config_.site_file);  // bad site: error reply
  SolveOptions options;
  options.threads = config_.solver_threads;
  const std::int64_t calibration_id = store_->begin_calibration(
      drive_id, config_.site_file, site_text, solve_options_json(options), LPRCAL_VERSION);
  state_.calibration_id = calibration_id;
  state_before_job_ = state_.state;
  set_state("calibrating", "calibration " + std::to_string(calibration_id) + " of drive " +
                               std::to_string(drive_id));
  start_job(JobKind::kCalibrate, calibration_id,
            [this, drive_id, site, options, calibration_id](Job& job) {
              Store store(config_.database);
              try {
                const Drive drive_data = store.load_drive(drive_id);
                const Survey survey =
                    solve(drive_data, site, options, [&job](const std::string& stage, double f) {
                      {
                        const std::lock_guard<std::mutex> lock(job.mutex);
                        job.stage = stage;
                        job.fraction = f;
                      }
                      if (job.cancel) {
                        throw Cancelled();
                      }
                    });
                {
                  // The last progress callback is behind us: decide here, under the
                  // lock cmd_cancel takes, whether a cancel came in time.
                  const std::lock_guard<std::mutex> lock(job.mutex);
                  if (job.cancel) {
                    throw Cancelled();
                  }
                  job.finishing = true;
                }
                const bool usable = survey.summary.usable();
                store.finish_calibration(calibration_id, usable ? "done" : "failed",
                                         survey.summary.one_line(), survey_to_json(survey), usable,
                                         all_ok_or_known(survey));
                return JobResult{usable, survey.summary.one_line(), {}};
              } catch (const Cancelled&) {
                store.finish_calibration(calibration_id, "cancelled", "cancelled", "", false,
                                         false);
                throw;
              } catch (const std::exception& e) {
                store.finish_calibration(calibration_id, "failed", e.what(), "", false, false);
                throw;
              }
            });
  nlohmann::json reply = ok_reply();
  reply["calibration"] = calibration_id;
  reply["drive"] = drive_id;
  return reply;
}

nlohmann::json Daemon::cmd_cancel() {
  if (!job_running() || job_->kind != JobKind::kCalibrate) {
    return ControlServer::error_reply("no calibration is running");
  }
  {
    const std::lock_guard<std::mutex> lock(job_->mutex);
    if (job_->finishing || job_->result) {
      return ControlServer::error_reply("calibration " + std::to_string(job_->id) +
                                        " has finished solving: too late to cancel");
    }
    job_->cancel = true;
  }
  return ok_reply();
}

nlohmann::json Daemon::cmd_calibrations() const {
  nlohmann::json list = nlohmann::json::array();
  for (const CalibrationRecord& c : store_->calibrations()) {
    list.push_back({{"id", c.id},
                    {"drive", c.drive_id},
                    {"state", c.state},
                    {"started_at", c.started_at},
                    {"finished_at", c.finished_at},
                    {"summary", c.summary_line},
                    {"usable", c.usable},
                    {"all_ok", c.all_ok},
                    {"version", c.program_version}});
  }
  nlohmann::json reply = ok_reply();
  reply["calibrations"] = list;
  return reply;
}

std::int64_t Daemon::resolve_calibration(const nlohmann::json& request) const {
  std::int64_t id = integer_field(request, "calibration", 0);
  if (id == 0) {
    for (const CalibrationRecord& c : store_->calibrations()) {
      if (c.state == "done") {
        id = std::max(id, c.id);
      }
    }
    if (id == 0) {
      throw std::invalid_argument("no finished calibration yet (lprcal calibrate makes one)");
    }
  }
  return id;
}

nlohmann::json Daemon::cmd_survey(const nlohmann::json& request) const {
  const std::int64_t id = resolve_calibration(request);
  const std::optional<CalibrationRecord> c = store_->calibration(id);
  if (!c) {
    return ControlServer::error_reply("no calibration " + std::to_string(id));
  }
  nlohmann::json reply = ok_reply();
  reply["calibration"] = id;
  reply["drive"] = c->drive_id;
  reply["state"] = c->state;
  reply["summary"] = c->summary_line;
  reply["site_source"] = c->site_source;
  reply["site"] = c->site_text;
  reply["options"] = c->options_json;
  reply["version"] = c->program_version;
  reply["started_at"] = c->started_at;
  reply["survey"] =
      c->survey_json.empty() ? nlohmann::json() : nlohmann::json::parse(c->survey_json);
  return reply;
}

nlohmann::json Daemon::cmd_table(const nlohmann::json& request) const {
  const std::int64_t id = resolve_calibration(request);
  const std::optional<CalibrationRecord> c = store_->calibration(id);
  if (!c) {
    return ControlServer::error_reply("no calibration " + std::to_string(id));
  }
  if (c->survey_json.empty()) {
    return ControlServer::error_reply("calibration " + std::to_string(id) + " has no table (" +
                                      c->state + ": " + c->summary_line + ")");
  }
  const Survey survey = survey_from_json(c->survey_json);
  const std::string format = string_field(request, "format", "csv");
  nlohmann::json reply = ok_reply();
  reply["calibration"] = id;
  if (format == "csv") {
    reply["text"] = format_table_csv(survey);
  } else if (format == "json") {
    reply["text"] = format_table_json(survey);
  } else if (format == "lpr2db") {
    reply["text"] =
        format_table_lpr2db(survey, static_cast<int>(integer_field(request, "cell", 1)));
  } else {
    return ControlServer::error_reply("request field 'format': must be csv, json or lpr2db, got '" +
                                      format + "'");
  }
  return reply;
}

nlohmann::json Daemon::cmd_write(const nlohmann::json& request) {
  if (state_.state == "recording" || job_running()) {
    return ControlServer::error_reply("cannot write the table now (state " + state_.state +
                                      (job_running() ? ", a job is running" : "") + ")");
  }
  if (store_->calibrations().empty()) {
    return ControlServer::error_reply("no calibration to write: run lprcal calibrate first");
  }
  const std::int64_t id = resolve_calibration(request);
  const std::optional<CalibrationRecord> c = store_->calibration(id);
  if (!c || c->state != "done" || !c->usable) {
    return ControlServer::error_reply(
        "calibration " + std::to_string(id) +
        " cannot be written: " + (c ? c->state + ": " + c->summary_line : "no such calibration"));
  }
  const bool force = bool_field(request, "force");
  if (!c->all_ok && !force) {
    return ControlServer::error_reply(
        "calibration " + std::to_string(id) +
        " has transponders that are not ok or known; lprcal table shows them; --force writes "
        "the ok, known and poor ones anyway");
  }
  const Survey survey = survey_from_json(c->survey_json);
  const TransponderTable table = table_from_survey(survey, force);
  // Like an unobservable one, an ambiguous transponder (two mirror images
  // fit) or a conflicting one (its ranges came from two places) has no
  // surveyed position: it is never written, and the log says so.
  std::string ambiguous;
  std::string conflicting;
  for (const TransponderResult& t : survey.transponders) {
    if (t.status == TransponderStatus::kAmbiguous) {
      ambiguous += (ambiguous.empty() ? "" : ", ") + std::to_string(t.id);
    } else if (t.status == TransponderStatus::kConflicting) {
      conflicting += (conflicting.empty() ? "" : ", ") + std::to_string(t.id);
    }
  }
  if (!ambiguous.empty()) {
    log_line(LogPriority::kWarning, "calibration " + std::to_string(id) +
                                        ": not writing the ambiguous transponders " + ambiguous +
                                        " (either side of the track fits their ranges)");
  }
  if (!conflicting.empty()) {
    log_line(LogPriority::kWarning,
             "calibration " + std::to_string(id) + ": not writing the conflicting transponders " +
                 conflicting +
                 " (their ranges came from two places: moved during the drive, or ids swapped)");
  }
  const std::string problem = table_problem(table);
  if (!problem.empty()) {
    return ControlServer::error_reply("calibration " + std::to_string(id) + ": " + problem);
  }
  const double tolerance = config_.move_tolerance_m > 0
                               ? config_.move_tolerance_m
                               : parse_site_toml(c->site_text, c->site_source).tolerance_m;
  state_before_job_ = state_.state;
  set_state("writing", "calibration " + std::to_string(id) + ": " + std::to_string(table.size()) +
                           " transponders");
  start_job(JobKind::kWrite, id, [this, id, survey, table, tolerance](Job& job) {
    Store store(config_.database);
    {
      const std::lock_guard<std::mutex> lock(job.mutex);
      job.stage = "reading the unit's table";
    }
    const TransponderTable previous = transport_->read_table();
    const std::vector<MovedTransponder> moved = moved_transponders(survey, previous, tolerance);
    const std::int64_t write_id = store.begin_table_write(id, "write", previous, table);
    {
      const std::lock_guard<std::mutex> lock(job.mutex);
      job.stage = "writing";
      job.fraction = 0.3;
    }
    try {
      transport_->write_table(table);
    } catch (const std::exception& e) {
      store.finish_table_write(write_id, "failed", e.what());
      throw;
    }
    std::string message = "calibration " + std::to_string(id) +
                          " written and verified: " + std::to_string(table.size()) +
                          " transponders (write " + std::to_string(write_id) + ")";
    if (!moved.empty()) {
      message += "; " + std::to_string(moved.size()) + " moved against the unit's old table";
    }
    store.finish_table_write(write_id, "verified", message);
    return JobResult{true, message, {{"write", write_id}, {"moved", moved_json(moved)}}};
  });
  nlohmann::json reply = ok_reply();
  reply["calibration"] = id;
  return reply;
}

nlohmann::json Daemon::cmd_rollback() {
  if (state_.state == "recording" || job_running()) {
    return ControlServer::error_reply("cannot roll back now (state " + state_.state + ")");
  }
  std::optional<TableWriteRecord> last;
  for (const TableWriteRecord& w : store_->table_writes()) {
    if (w.state == "verified" && (!last || w.id > last->id)) {
      last = w;
    }
  }
  if (!last) {
    return ControlServer::error_reply("no verified table write to roll back");
  }
  const TableWriteRecord undo = *last;
  state_before_job_ = state_.state;
  set_state("writing", "rollback of table write " + std::to_string(undo.id));
  start_job(JobKind::kRollback, undo.id, [this, undo](Job&) {
    Store store(config_.database);
    const TransponderTable current = transport_->read_table();
    const std::int64_t write_id = store.begin_table_write(0, "rollback", current, undo.previous);
    try {
      transport_->write_table(undo.previous);
    } catch (const std::exception& e) {
      store.finish_table_write(write_id, "failed", e.what());
      throw;
    }
    const std::string message = "rolled back table write " + std::to_string(undo.id) +
                                ": the unit holds its previous table again (" +
                                std::to_string(undo.previous.size()) + " transponders)";
    store.finish_table_write(write_id, "verified", message);
    return JobResult{true, message, {{"write", write_id}}};
  });
  return ok_reply();
}

nlohmann::json Daemon::cmd_compare(const nlohmann::json& request) {
  if (job_running()) {
    return ControlServer::error_reply("busy: a job is running");
  }
  const std::int64_t id = resolve_calibration(request);
  const std::optional<CalibrationRecord> c = store_->calibration(id);
  if (!c || c->survey_json.empty()) {
    return ControlServer::error_reply("calibration " + std::to_string(id) + " has no table");
  }
  const Survey survey = survey_from_json(c->survey_json);
  const double tolerance = config_.move_tolerance_m > 0
                               ? config_.move_tolerance_m
                               : parse_site_toml(c->site_text, c->site_source).tolerance_m;
  start_job(JobKind::kCompare, id, [this, survey, tolerance](Job&) {
    const TransponderTable unit_table = transport_->read_table();
    const std::vector<MovedTransponder> moved = moved_transponders(survey, unit_table, tolerance);
    const std::string message =
        moved.empty() ? "no transponder moved beyond " + std::to_string(tolerance) + " m"
                      : std::to_string(moved.size()) + " transponders moved";
    return JobResult{
        true, message, {{"moved", moved_json(moved)}, {"unit_entries", unit_table.size()}}};
  });
  nlohmann::json reply = ok_reply();
  reply["calibration"] = id;
  return reply;
}

}  // namespace lprcal

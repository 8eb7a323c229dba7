#include "client_commands.h"

#include <csignal>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <system_error>
#include <thread>

#include "control_server.h"
#include "lprcal/drive_cycles.h"
#include "lprcal/error.h"
#include "lprcal/io.h"
#include "lprcal/report.h"
#include "survey_json.h"

namespace lprcal {
namespace {

constexpr int kExitOk = 0;
constexpr int kExitRefused = 1;
constexpr int kExitOutputFailed = 3;
constexpr int kExitUnreachable = 4;

class Unreachable : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

volatile std::sig_atomic_t interrupted = 0;
void on_interrupt(int) {
  interrupted = 1;
}

nlohmann::json call(const ClientArguments& args, nlohmann::json request) {
  try {
    return control_request(args.socket, std::move(request));
  } catch (const std::runtime_error& e) {
    throw Unreachable(e.what());
  }
}

// Prints the daemon's refusal; true if the reply was ok.
bool check(const nlohmann::json& reply) {
  if (reply.value("ok", false)) {
    return true;
  }
  std::fprintf(stderr, "lprcal: %s\n", reply.value("error", std::string("refused")).c_str());
  return false;
}

void print_json(const nlohmann::json& value) {
  std::printf("%s\n", value.dump(2).c_str());
}

std::string count(const nlohmann::json& object, const char* key) {
  return object.contains(key) ? object[key].dump() : "?";
}

void print_status(const nlohmann::json& s) {
  std::printf("state:  %s%s%s\n", s.value("state", "?").c_str(),
              s.value("detail", "").empty() ? "" : " — ", s.value("detail", "").c_str());
  const nlohmann::json& bus = s["bus"];
  // The last error matters while the link is down; once up again it is history.
  const std::string link_problem = bus.value("link_up", false) ? "" : bus.value("last_error", "");
  std::printf("bus:    %s, link %s, %s cycles, %s missed, %s lost ranges, %s bus errors%s%s\n",
              bus.value("kind", "?").c_str(), bus.value("link_up", false) ? "up" : "DOWN",
              count(bus, "cycles").c_str(), count(bus, "missed_cycles").c_str(),
              count(bus, "lost_ranges").c_str(), count(bus, "bus_errors").c_str(),
              link_problem.empty() ? "" : "; ", link_problem.c_str());
  if (s.contains("recording") && s["recording"].contains("drive")) {
    const nlohmann::json& d = s["recording"]["drive"];
    std::printf("drive:  %s '%s': %s cycles, %s ranges, %s missed cycles\n", count(d, "id").c_str(),
                d.value("name", "").c_str(), count(d, "cycles").c_str(), count(d, "ranges").c_str(),
                count(d, "missed_cycles").c_str());
    const std::string store_error = s["recording"].value("store_error", "");
    if (!store_error.empty()) {
      std::printf("STORE:  %s (%s cycles held in memory)\n", store_error.c_str(),
                  count(s["recording"], "pending_cycles").c_str());
    }
  }
  if (s.contains("coverage") && s["coverage"].is_object() &&
      s["coverage"].contains("transponders")) {
    std::printf("coverage: %s\n", s["coverage"].value("summary", "").c_str());
    for (const auto& [id, t] : s["coverage"]["transponders"].items()) {
      std::printf("  transponder %6s  %-13s %s ranges\n", id.c_str(),
                  t.value("status", "?").c_str(), count(t, "ranges").c_str());
    }
  }
  if (s.contains("job")) {
    const nlohmann::json& job = s["job"];
    std::printf("job:    %s %s %s%s\n", job.value("kind", "?").c_str(), count(job, "id").c_str(),
                job.value("running", false) ? "running: " : "finished: ",
                job.value("running", false) ? job.value("stage", "").c_str()
                                            : job.value("message", "").c_str());
  }
}

// Polls status until the job `kind` `id` has finished; shows its progress.
int wait_for_job(const ClientArguments& args, const std::string& kind, long long id) {
  std::signal(SIGINT, on_interrupt);
  bool cancel_sent = false;
  std::string last_line;
  const auto deadline = std::chrono::steady_clock::now() +
                        std::chrono::milliseconds(static_cast<long long>(args.timeout_s * 1000));
  for (;;) {
    if (interrupted && !cancel_sent && kind == "calibrate") {
      std::fprintf(stderr, "\nlprcal: cancelling calibration %lld\n", id);
      check(call(args, {{"cmd", "cancel"}}));
      cancel_sent = true;
    }
    const nlohmann::json status = call(args, {{"cmd", "status"}});
    if (status.contains("job")) {
      const nlohmann::json& job = status["job"];
      const bool same = job.value("kind", "") == kind && (id == 0 || job.value("id", 0LL) == id);
      if (same && !job.value("running", true)) {
        if (!last_line.empty()) {
          std::fprintf(stderr, "\n");
        }
        const std::string message = job.value("message", "");
        std::printf("%s\n", message.c_str());
        if (job.contains("data") && job["data"].contains("moved")) {
          for (const auto& m : job["data"]["moved"]) {
            std::printf("  moved: transponder %s by %.3f m (allowance %.3f m)\n",
                        m["transponder"].dump().c_str(), m.value("moved_m", 0.0),
                        m.value("allowance_m", 0.0));
          }
        }
        return job.value("ok", false) ? kExitOk : kExitRefused;
      }
      if (same && !job.value("stage", "").empty()) {
        char line[160];
        std::snprintf(line, sizeof line, "%s %lld: %s %3.0f %%", kind.c_str(), id,
                      job.value("stage", "").c_str(), 100.0 * job.value("fraction", 0.0));
        if (line != last_line) {
          std::fprintf(stderr, "\r%s   ", line);
          last_line = line;
        }
      }
    }
    if (std::chrono::steady_clock::now() > deadline) {
      std::fprintf(stderr, "\nlprcal: gave up waiting after %.0f s; lprcal status shows the job\n",
                   args.timeout_s);
      return kExitRefused;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
}

int write_output(const std::string& path, const std::string& text) {
  if (path.empty() || path == "-") {
    std::fputs(text.c_str(), stdout);
    return kExitOk;
  }
  try {
    write_file_atomic(path, text);
  } catch (const std::system_error& e) {
    std::fprintf(stderr, "lprcal: %s\n", e.what());
    return kExitOutputFailed;
  }
  return kExitOk;
}

// `lprcal report`: the calibration's survey, site file and drive from the
// store, rendered by the same code as `lprcal solve --report`.
int run_report(const ClientArguments& args) {
  // Read first: a bad previous table is the user's input, not the daemon's.
  const std::vector<TransponderResult> previous =
      args.previous.empty() ? std::vector<TransponderResult>{} : read_table_csv(args.previous);
  nlohmann::json request = {{"cmd", "survey"}};
  if (args.calibration != 0) {
    request["calibration"] = args.calibration;
  }
  const nlohmann::json reply = call(args, request);
  if (!check(reply)) {
    return kExitRefused;
  }
  const long long calibration = reply.value("calibration", 0LL);
  const std::string state = reply.value("state", "");
  if (state == "running") {
    std::fprintf(stderr,
                 "lprcal: calibration %lld is still running: run lprcal report when it has "
                 "finished (lprcal status shows it)\n",
                 calibration);
    return kExitRefused;
  }
  const long long drive_id = reply.value("drive", 0LL);
  const nlohmann::json exported = call(args, {{"cmd", "export"}, {"drive", drive_id}});
  if (!check(exported)) {
    return kExitRefused;
  }
  const std::string drive_name = "lprcald drive " + std::to_string(drive_id);
  const Drive drive = parse_drive_csv(exported.value("csv", ""), drive_name);
  const std::string site_source = reply.value("site_source", "");
  const Site site = parse_site_toml(reply.value("site", ""), site_source);

  ReportInput input;
  input.drive = &drive;
  input.site = &site;
  Survey survey;
  if (reply.contains("survey") && reply["survey"].is_object()) {
    try {
      survey = survey_from_json(reply["survey"].dump());
    } catch (const std::invalid_argument& e) {
      std::fprintf(stderr, "lprcal: calibration %lld: stored survey: %s\n", calibration, e.what());
      return kExitRefused;
    }
    input.survey = &survey;
  } else {
    input.no_survey_reason = "calibration " + std::to_string(calibration) + " " + state + ": " +
                             reply.value("summary", std::string("no survey stored"));
  }
  if (!args.previous.empty()) {
    input.previous = &previous;
    input.previous_source = args.previous;
  }
  ReportProvenance& provenance = input.provenance;
  provenance.program_version = reply.value("version", "");
  provenance.drive = drive_name;
  // The drive's name and where it came from, if lprcald still lists it.
  const nlohmann::json drives = call(args, {{"cmd", "drives"}});
  if (drives.value("ok", false) && drives.contains("drives")) {
    for (const nlohmann::json& d : drives["drives"]) {
      if (d.value("id", 0LL) == drive_id) {
        const std::string name = d.value("name", "");
        if (!name.empty()) {
          provenance.drive += " \u201c" + name + "\u201d";
        }
        provenance.drive +=
            ", " + d.value("origin", "") + " from " + d.value("source", std::string("?"));
        const std::string started = report_utc_time(d.value("started_at", 0.0));
        if (!started.empty()) {
          provenance.drive += ", " + started;
        }
      }
    }
  }
  provenance.site_source = site_source;
  provenance.site_text = reply.value("site", "");
  provenance.options = reply.value("options", "");
  provenance.calibration =
      "lprcald calibration " + std::to_string(calibration) + " (" + state + ")";
  provenance.solved_at = report_utc_time(reply.value("started_at", 0.0));
  return write_output(args.out, render_report_html(input));
}

int run(const CLI::App& app, const ClientArguments& args) {
  // The parsed subcommand called `name`, or null.
  const auto parsed = [](const CLI::App& parent, const char* name) -> const CLI::App* {
    for (const CLI::App* sub : parent.get_subcommands()) {
      if (sub->get_name() == name) {
        return sub;
      }
    }
    return nullptr;
  };
  const auto given = [&](const char* name) { return parsed(app, name) != nullptr; };
  if (given("status")) {
    const nlohmann::json reply = call(args, {{"cmd", "status"}});
    if (!check(reply)) {
      return kExitRefused;
    }
    if (args.json) {
      print_json(reply);
    } else {
      print_status(reply);
    }
    return kExitOk;
  }
  if (given("record")) {
    if (parsed(*parsed(app, "record"), "start") != nullptr) {
      nlohmann::json request = {{"cmd", "record-start"}};
      if (!args.name.empty()) {
        request["name"] = args.name;
      }
      const nlohmann::json reply = call(args, request);
      if (!check(reply)) {
        return kExitRefused;
      }
      std::printf("recording drive %s\n", reply["drive"].dump().c_str());
      return kExitOk;
    }
    const nlohmann::json reply = call(args, {{"cmd", "record-stop"}});
    if (!check(reply)) {
      return kExitRefused;
    }
    const nlohmann::json& d = reply["drive"];
    std::printf("drive %s recorded: %s cycles, %s ranges, %s missed cycles\n",
                count(d, "id").c_str(), count(d, "cycles").c_str(), count(d, "ranges").c_str(),
                count(d, "missed_cycles").c_str());
    return kExitOk;
  }
  if (given("drives")) {
    const nlohmann::json reply = call(args, {{"cmd", "drives"}});
    if (!check(reply)) {
      return kExitRefused;
    }
    if (args.json) {
      print_json(reply["drives"]);
      return kExitOk;
    }
    std::printf("%5s  %-10s %-11s %9s %9s %7s  %s\n", "id", "origin", "state", "cycles", "ranges",
                "missed", "name");
    for (const auto& d : reply["drives"]) {
      std::printf("%5s  %-10s %-11s %9s %9s %7s  %s\n", count(d, "id").c_str(),
                  d.value("origin", "").c_str(), d.value("state", "").c_str(),
                  count(d, "cycles").c_str(), count(d, "ranges").c_str(),
                  count(d, "missed_cycles").c_str(), d.value("name", "").c_str());
    }
    return kExitOk;
  }
  if (given("import")) {
    // A candump log is decoded here, by the same decoder as the live CAN
    // driver, and travels as the drive CSV it amounts to.
    const std::string csv = args.candump
                                ? format_drive_csv(read_candump_drive(args.file, args.base_id))
                                : read_file(args.file);  // InputError names the file
    nlohmann::json request = {{"cmd", "import"}, {"csv", csv}, {"source", args.file}};
    if (!args.name.empty()) {
      request["name"] = args.name;
    }
    const nlohmann::json reply = call(args, request);
    if (!check(reply)) {
      return kExitRefused;
    }
    std::printf("imported %s as drive %s\n", args.file.c_str(), reply["drive"].dump().c_str());
    return kExitOk;
  }
  if (given("export")) {
    const nlohmann::json reply = call(args, {{"cmd", "export"}, {"drive", args.drive}});
    if (!check(reply)) {
      return kExitRefused;
    }
    return write_output(args.out, reply.value("csv", ""));
  }
  if (given("calibrate")) {
    nlohmann::json request = {{"cmd", "calibrate"}};
    if (args.drive != 0) {
      request["drive"] = args.drive;
    }
    const nlohmann::json reply = call(args, request);
    if (!check(reply)) {
      return kExitRefused;
    }
    const long long id = reply.value("calibration", 0LL);
    std::fprintf(stderr, "calibration %lld of drive %s started\n", id,
                 reply["drive"].dump().c_str());
    return args.no_wait ? kExitOk : wait_for_job(args, "calibrate", id);
  }
  if (given("calibrations")) {
    const nlohmann::json reply = call(args, {{"cmd", "calibrations"}});
    if (!check(reply)) {
      return kExitRefused;
    }
    if (args.json) {
      print_json(reply["calibrations"]);
      return kExitOk;
    }
    for (const auto& c : reply["calibrations"]) {
      std::printf("%5s  drive %-5s %-11s %s\n", count(c, "id").c_str(), count(c, "drive").c_str(),
                  c.value("state", "").c_str(), c.value("summary", "").c_str());
    }
    return kExitOk;
  }
  if (given("table")) {
    nlohmann::json request = {{"cmd", "table"}, {"format", args.format}, {"cell", args.cell}};
    if (args.calibration != 0) {
      request["calibration"] = args.calibration;
    }
    const nlohmann::json reply = call(args, request);
    if (!check(reply)) {
      return kExitRefused;
    }
    return write_output(args.out, reply.value("text", ""));
  }
  if (given("write")) {
    nlohmann::json request = {{"cmd", "write"}, {"force", args.force}};
    if (args.calibration != 0) {
      request["calibration"] = args.calibration;
    }
    const nlohmann::json reply = call(args, request);
    if (!check(reply)) {
      return kExitRefused;
    }
    return args.no_wait ? kExitOk : wait_for_job(args, "write", reply.value("calibration", 0LL));
  }
  if (given("rollback")) {
    const nlohmann::json reply = call(args, {{"cmd", "rollback"}});
    if (!check(reply)) {
      return kExitRefused;
    }
    return args.no_wait ? kExitOk : wait_for_job(args, "rollback", 0);
  }
  if (given("compare")) {
    nlohmann::json request = {{"cmd", "compare"}};
    if (args.calibration != 0) {
      request["calibration"] = args.calibration;
    }
    const nlohmann::json reply = call(args, request);
    if (!check(reply)) {
      return kExitRefused;
    }
    return wait_for_job(args, "compare", reply.value("calibration", 0LL));
  }
  if (given("report")) {
    return run_report(args);
  }
  return -1;
}

}  // namespace

void add_client_commands(CLI::App& app, ClientArguments& args) {
  const auto with_socket = [&args](CLI::App* sub) {
    sub->add_option("--socket", args.socket, "lprcald's control socket")
        ->envname("LPRCAL_SOCKET")
        ->capture_default_str();
    return sub;
  };
  CLI::App* status = with_socket(app.add_subcommand("status", "Show what lprcald is doing"));
  status->add_flag("--json", args.json, "The daemon's reply as JSON");
  CLI::App* record = with_socket(app.add_subcommand("record", "Start or stop recording a drive"));
  record->require_subcommand(1);
  with_socket(record->add_subcommand("start", "Start recording the reference drive"))
      ->add_option("--name", args.name, "Name of the drive");
  with_socket(record->add_subcommand("stop", "Stop recording; the drive is complete"));
  with_socket(app.add_subcommand("drives", "List the recorded and imported drives"))
      ->add_flag("--json", args.json, "As JSON");
  CLI::App* import = with_socket(app.add_subcommand("import", "Store a drive CSV in lprcald"));
  import->add_option("file", args.file, "Drive CSV (docs/formats.md)")->required();
  import->add_option("--name", args.name, "Name of the drive");
  import->add_flag("--candump", args.candump, "FILE is a `candump -l` log of the CAN bus");
  import->add_option("--base-id", args.base_id, "--candump: the unit's CAN base id")
      ->capture_default_str();
  CLI::App* exported = with_socket(app.add_subcommand("export", "Write a stored drive as CSV"));
  exported->add_option("--drive", args.drive, "Drive id")->required();
  exported->add_option("--out", args.out, "Drive CSV to write")->required();
  CLI::App* calibrate = with_socket(app.add_subcommand("calibrate", "Survey from a stored drive"));
  calibrate->add_option("--drive", args.drive, "Drive id (default: the latest)");
  calibrate->add_flag("--no-wait", args.no_wait, "Return once started");
  with_socket(app.add_subcommand("calibrations", "List the calibrations"))
      ->add_flag("--json", args.json, "As JSON");
  CLI::App* table = with_socket(app.add_subcommand("table", "Show a calibration's table"));
  table->add_option("--calibration", args.calibration, "Calibration id (default: the latest)");
  table->add_option("--format", args.format, "csv, json or lpr2db")
      ->check(CLI::IsMember({"csv", "json", "lpr2db"}));
  table->add_option("--cell", args.cell, "lpr2db: the cell number")->check(CLI::Range(0, 1022));
  table->add_option("--out", args.out, "Write to this file instead of stdout");
  CLI::App* write =
      with_socket(app.add_subcommand("write", "Write a calibration's table to the unit"));
  write->add_option("--calibration", args.calibration, "Calibration id (default: the latest)");
  write->add_flag("--force", args.force, "Write although some transponders are poor");
  write->add_flag("--no-wait", args.no_wait, "Return once started");
  with_socket(
      app.add_subcommand("rollback", "Put back the table the unit held before the last write"))
      ->add_flag("--no-wait", args.no_wait, "Return once started");
  with_socket(app.add_subcommand("compare", "Compare a calibration with the unit's table"))
      ->add_option("--calibration", args.calibration, "Calibration id (default: the latest)");
  CLI::App* report = with_socket(
      app.add_subcommand("report", "Write a calibration's report, one HTML file (docs/report.md)"));
  report->add_option("--calibration", args.calibration,
                     "Calibration id (default: the latest done)");
  report->add_option("--out", args.out, "Report HTML to write")->required();
  report->add_option("--previous", args.previous,
                     "An earlier table CSV to find moved transponders in");
}

std::optional<int> run_client_command(const CLI::App& app, const ClientArguments& args) {
  try {
    const int code = run(app, args);
    if (code < 0) {
      return std::nullopt;
    }
    return code;
  } catch (const Unreachable& e) {
    std::fprintf(stderr, "lprcal: %s\n", e.what());
    return kExitUnreachable;
  }
}

}  // namespace lprcal

// lprcald: the commissioning daemon. Reads /etc/lprcal/lprcald.toml (or
// --config), applies --set overrides, and serves until SIGTERM.
// Exit codes: 0 stopped cleanly, 1 runtime failure, 2 bad configuration.

#include <CLI/CLI.hpp>
#include <cstdio>
#include <string>
#include <vector>

#include "config.h"
#include "daemon.h"
#include "log.h"
#include "lprcal/error.h"
#include "lprcal/memory.h"

int main(int argc, char** argv) {
  // Freed memory is kept for reuse during a job and given back after it
  // (Daemon::start_job): lprcal/memory.h.
  lprcal::keep_freed_memory_for_reuse();
  CLI::App app{"lprcald: records the reference drive, calibrates, writes the table back"};
  std::string config_path = "/etc/lprcal/lprcald.toml";
  std::vector<std::string> overrides;
  bool reference = false;
  bool example = false;
  bool check = false;
  app.add_option("--config", config_path, "Configuration file");
  app.add_option("--set", overrides, "Override an option: section.key=value (repeatable)");
  app.add_flag("--config-reference", reference, "Print every option as a Markdown table");
  app.add_flag("--example-config", example, "Print an example configuration file");
  app.add_flag("--check-config", check, "Validate the configuration and exit");
  app.set_version_flag("--version", std::string("lprcald ") + LPRCAL_VERSION);
  CLI11_PARSE(app, argc, argv);

  if (reference) {
    std::fputs(lprcal::config_reference_markdown().c_str(), stdout);
    return 0;
  }
  if (example) {
    std::fputs(lprcal::example_config_toml().c_str(), stdout);
    return 0;
  }
  lprcal::DaemonConfig config;
  try {
    config = lprcal::read_daemon_config(config_path);
    for (const std::string& assignment : overrides) {
      lprcal::apply_config_override(config, assignment);
    }
    lprcal::validate_daemon_config(config, config_path);
  } catch (const lprcal::InputError& e) {
    lprcal::log_line(lprcal::LogPriority::kError, e.what());
    return 2;
  }
  if (check) {
    std::printf("%s: configuration ok\n", config_path.c_str());
    return 0;
  }
  try {
    lprcal::Daemon daemon(std::move(config));
    return daemon.run();
  } catch (const lprcal::InputError& e) {
    lprcal::log_line(lprcal::LogPriority::kError, e.what());
    return 2;
  } catch (const std::exception& e) {
    lprcal::log_line(lprcal::LogPriority::kError, e.what());
    return 1;
  }
}

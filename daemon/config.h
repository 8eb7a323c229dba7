#pragma once
// lprcald's configuration (/etc/lprcal/lprcald.toml). Every option is
// declared once, in config.cc's option table, with its name, type, default,
// bounds and one line of documentation; the TOML reader, the --set command
// line overrides and docs/config.md (lprcald --config-reference) all come
// from that table, so they cannot disagree.

#include <string>
#include <vector>

#include "lprcal/transport.h"

namespace lprcal {

struct DaemonConfig {
  DaemonConfig() { bus.kind = "modbus-tcp"; }
  TransportConfig bus;
  std::string site_file;  // required: heights, known coordinates, tolerance
  std::string database = "/var/lib/lprcal/lprcal.db";
  int commit_interval_ms = 1000;  // recorded cycles are committed at least this often
  int max_held_cycles = 1000000;  // held in memory while the store refuses them
  std::string control_socket = "/run/lprcal/control.sock";
  std::string control_group = "lprcal";  // besides root, members may send commands
  int control_max_clients = 16;
  int control_max_request_bytes = 64 << 20;  // imports carry a whole drive
  int control_idle_timeout_s = 60;           // a silent half-open client is dropped
  int coverage_interval_s = 5;               // live coverage solve while recording (0 = off)
  int solver_threads = 0;                    // 0 = all cores
  double move_tolerance_m = 0.0;             // moved-transponder check; 0 = the site tolerance
};

struct ConfigOption {
  const char* name;  // "section.key"
  const char* type;  // "string" | "integer" | "number" | "boolean" | one of "a|b|c"
  std::string default_value;
  std::string bounds;  // human-readable ("1..65535", "" when none)
  const char* doc;
};

// The option table, for docs and `lprcald --config-reference`.
std::vector<ConfigOption> config_options();
std::string config_reference_markdown();

// Reads the TOML file; every key must be one of the table's (a misspelt key is
// an error, not silently ignored), of its type and within its bounds. Throws
// InputError(path, line, "section.key", problem).
DaemonConfig read_daemon_config(const std::string& path);
DaemonConfig parse_daemon_config(const std::string& text, const std::string& source);
// Applies "section.key=value" (from --set); same checks, source "--set".
void apply_config_override(DaemonConfig& config, const std::string& assignment);
// Cross-option checks after all sources are applied (site file present, the
// bus kind built in, ...). Throws InputError naming the option.
void validate_daemon_config(const DaemonConfig& config, const std::string& source);
// The example file installed to /etc/lprcal/lprcald.toml: every option, commented.
std::string example_config_toml();

}  // namespace lprcal

#pragma once
// The `lprcal` commands that talk to a running lprcald over its control
// socket (docs/control.md): status, record, drives, import, export,
// calibrate, calibrations, table, write, rollback, compare, report.

#include <CLI/CLI.hpp>
#include <cstdint>
#include <optional>
#include <string>

namespace lprcal {

struct ClientArguments {
  std::string socket = "/run/lprcal/control.sock";
  bool json = false;
  std::string name;
  std::string file;
  std::string out;
  std::string previous;
  long long drive = 0;
  long long calibration = 0;
  std::string format = "csv";
  int cell = 1;
  bool force = false;
  bool no_wait = false;
  bool candump = false;
  std::uint32_t base_id = 0x300;
  double timeout_s = 3600.0;
};

// Adds the subcommands to `app`; they share `args`.
void add_client_commands(CLI::App& app, ClientArguments& args);
// Runs the client subcommand that was given, if any: its exit status
// (0 done, 1 refused or failed, 3 output not written, 4 lprcald unreachable).
std::optional<int> run_client_command(const CLI::App& app, const ClientArguments& args);

}  // namespace lprcal

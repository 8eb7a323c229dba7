#include "config.h"

#include <toml++/toml.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <functional>
#include <sstream>
#include <variant>

#include "lprcal/error.h"
#include "lprcal/io.h"

namespace lprcal {
namespace {

enum class Kind { kString, kInteger, kNumber, kBoolean, kChoice };
using Value = std::variant<std::string, long long, double, bool>;

struct OptionDef {
  const char* name;
  Kind kind;
  double min = 0.0;
  double max = 0.0;
  std::vector<std::string> choices;
  const char* doc;
  std::function<void(DaemonConfig&, const Value&)> set;
  std::function<Value(const DaemonConfig&)> get;
};

template <typename Member>
OptionDef string_option(const char* name, Member member, const char* doc) {
  return {name,
          Kind::kString,
          0,
          0,
          {},
          doc,
          [member](DaemonConfig& c, const Value& v) { member(c) = std::get<std::string>(v); },
          [member](const DaemonConfig& c) { return Value{member(c)}; }};
}

// A choice stored as a string; `set` and `get` convert where the member is not one.
OptionDef choice_option(const char* name, std::vector<std::string> choices,
                        std::function<void(DaemonConfig&, const std::string&)> set,
                        std::function<std::string(const DaemonConfig&)> get, const char* doc) {
  return {name,
          Kind::kChoice,
          0,
          0,
          std::move(choices),
          doc,
          [set](DaemonConfig& c, const Value& v) { set(c, std::get<std::string>(v)); },
          [get](const DaemonConfig& c) { return Value{get(c)}; }};
}

template <typename Member>
OptionDef integer_option(const char* name, long long min, long long max, Member member,
                         const char* doc) {
  return {name,
          Kind::kInteger,
          static_cast<double>(min),
          static_cast<double>(max),
          {},
          doc,
          [member](DaemonConfig& c, const Value& v) {
            auto& field = member(c);
            field = static_cast<std::remove_reference_t<decltype(field)>>(std::get<long long>(v));
          },
          [member](const DaemonConfig& c) { return Value{static_cast<long long>(member(c))}; }};
}

template <typename Member>
OptionDef number_option(const char* name, double min, double max, Member member, const char* doc) {
  return {name,
          Kind::kNumber,
          min,
          max,
          {},
          doc,
          [member](DaemonConfig& c, const Value& v) { member(c) = std::get<double>(v); },
          [member](const DaemonConfig& c) { return Value{member(c)}; }};
}

// The one table. Order is the order of the docs and the example file.
const std::vector<OptionDef>& option_table() {
  static const std::vector<OptionDef> table = {
      choice_option(
          "bus.kind", {"modbus-tcp", "modbus-rtu", "socketcan", "candump"},
          [](DaemonConfig& c, const std::string& v) { c.bus.kind = v; },
          [](const DaemonConfig& c) { return c.bus.kind; },
          "how the measuring unit is reached (a kind not built into this lprcald is an error)"),
      string_option(
          "bus.can_interface", [](auto& c) -> auto& { return c.bus.can_interface; },
          "socketcan: the CAN network interface"),
      integer_option(
          "bus.can_base_id", 0, 0x7E0, [](auto& c) -> auto& { return c.bus.can_base_id; },
          "socketcan, candump: CAN id of the RANGE frame; the protocol uses base..base+0x1F"),
      string_option(
          "bus.candump_path", [](auto& c) -> auto& { return c.bus.candump_path; },
          "candump: the `candump -l` log to replay as if it came from the bus"),
      number_option(
          "bus.candump_speed", 0.0, 1000.0, [](auto& c) -> auto& { return c.bus.candump_speed; },
          "candump: replay speed as a multiple of real time; 0 = as fast as it can be read"),
      string_option(
          "bus.modbus_host", [](auto& c) -> auto& { return c.bus.modbus_host; },
          "modbus-tcp: the unit's address"),
      integer_option(
          "bus.modbus_port", 1, 65535, [](auto& c) -> auto& { return c.bus.modbus_port; },
          "modbus-tcp: the unit's port"),
      string_option(
          "bus.serial_device", [](auto& c) -> auto& { return c.bus.serial_device; },
          "modbus-rtu: the RS-485 serial device"),
      integer_option(
          "bus.serial_baud", 1200, 4000000, [](auto& c) -> auto& { return c.bus.serial_baud; },
          "modbus-rtu: bit rate (19200 limits the cycle period to >= 150 ms, see protocol.md)"),
      choice_option(
          "bus.serial_parity", {"N", "E", "O"},
          [](DaemonConfig& c, const std::string& v) { c.bus.serial_parity = v[0]; },
          [](const DaemonConfig& c) { return std::string(1, c.bus.serial_parity); },
          "modbus-rtu: parity"),
      integer_option(
          "bus.serial_data_bits", 5, 8, [](auto& c) -> auto& { return c.bus.serial_data_bits; },
          "modbus-rtu: data bits"),
      integer_option(
          "bus.serial_stop_bits", 1, 2, [](auto& c) -> auto& { return c.bus.serial_stop_bits; },
          "modbus-rtu: stop bits"),
      integer_option(
          "bus.modbus_unit_id", 1, 247, [](auto& c) -> auto& { return c.bus.modbus_unit_id; },
          "modbus: the unit's server (slave) id"),
      integer_option(
          "bus.poll_interval_ms", 1, 10000, [](auto& c) -> auto& { return c.bus.poll_interval_ms; },
          "modbus: input-register poll period; keep it below half the unit's cycle period"),
      integer_option(
          "bus.response_timeout_ms", 10, 60000,
          [](auto& c) -> auto& { return c.bus.response_timeout_ms; },
          "Modbus response timeout and CAN table-transfer acknowledgement timeout"),
      integer_option(
          "bus.reopen_min_ms", 10, 60000, [](auto& c) -> auto& { return c.bus.reopen_min_ms; },
          "first delay before reopening a lost link; doubles on each failure"),
      integer_option(
          "bus.reopen_max_ms", 10, 600000, [](auto& c) -> auto& { return c.bus.reopen_max_ms; },
          "longest delay between reopen attempts"),
      string_option(
          "site.file", [](auto& c) -> auto& { return c.site_file; },
          "the site file (docs/formats.md): heights, known coordinates, tolerance; required"),
      string_option(
          "storage.database", [](auto& c) -> auto& { return c.database; },
          "the SQLite database holding drives, calibrations and table writes"),
      integer_option(
          "storage.commit_interval_ms", 50, 1000,
          [](auto& c) -> auto& { return c.commit_interval_ms; },
          "recorded cycles are committed at least this often (a crash loses at most this much)"),
      integer_option(
          "storage.max_held_cycles", 100, 100000000,
          [](auto& c) -> auto& { return c.max_held_cycles; },
          "cycles held in memory while the store refuses them (a full disk); beyond, the "
          "recording stops failed, the cycles committed before kept"),
      string_option(
          "control.socket", [](auto& c) -> auto& { return c.control_socket; },
          "the Unix control socket (mode 0660)"),
      string_option(
          "control.group", [](auto& c) -> auto& { return c.control_group; },
          "group owning the control socket; besides root only its members may send commands"),
      integer_option(
          "control.max_clients", 1, 1024, [](auto& c) -> auto& { return c.control_max_clients; },
          "control connections served at once; more are refused"),
      integer_option(
          "control.max_request_bytes", 1024, 1 << 30,
          [](auto& c) -> auto& { return c.control_max_request_bytes; },
          "longest control request line (an import carries a whole drive)"),
      integer_option(
          "control.idle_timeout_s", 1, 3600,
          [](auto& c) -> auto& { return c.control_idle_timeout_s; },
          "a control client silent this long in the middle of a request is dropped"),
      integer_option(
          "recording.coverage_interval_s", 0, 3600,
          [](auto& c) -> auto& { return c.coverage_interval_s; },
          "while recording, a quick solve this often reports coverage (0 = off)"),
      integer_option(
          "calibration.solver_threads", 0, 256, [](auto& c) -> auto& { return c.solver_threads; },
          "threads for the solver; 0 = all cores"),
      number_option(
          "calibration.move_tolerance_m", 0.0, 100.0,
          [](auto& c) -> auto& { return c.move_tolerance_m; },
          "a transponder farther than this from the unit's table is reported moved; "
          "0 = the site tolerance"),
  };
  return table;
}

const OptionDef* find_option(const std::string& name) {
  for (const OptionDef& option : option_table()) {
    if (name == option.name) {
      return &option;
    }
  }
  return nullptr;
}

std::string type_of(const OptionDef& option) {
  switch (option.kind) {
    case Kind::kString:
      return "string";
    case Kind::kInteger:
      return "integer";
    case Kind::kNumber:
      return "number";
    case Kind::kBoolean:
      return "boolean";
    case Kind::kChoice: {
      std::string out;
      for (const std::string& choice : option.choices) {
        out += (out.empty() ? "" : "|") + choice;
      }
      return out;
    }
  }
  return "";
}

std::string format_number(double v) {
  std::ostringstream out;
  out << v;
  return out.str();
}

std::string bounds_of(const OptionDef& option) {
  if (option.kind == Kind::kInteger) {
    return std::to_string(static_cast<long long>(option.min)) + ".." +
           std::to_string(static_cast<long long>(option.max));
  }
  if (option.kind == Kind::kNumber) {
    return format_number(option.min) + ".." + format_number(option.max);
  }
  return "";
}

std::string render(const Value& value, bool quoted) {
  if (const auto* s = std::get_if<std::string>(&value)) {
    return quoted ? "\"" + *s + "\"" : *s;
  }
  if (const auto* i = std::get_if<long long>(&value)) {
    return std::to_string(*i);
  }
  if (const auto* d = std::get_if<double>(&value)) {
    return format_number(*d);
  }
  return std::get<bool>(value) ? "true" : "false";
}

// Checks kind and bounds; "" if fine, else the problem.
std::string check(const OptionDef& option, const Value& value) {
  switch (option.kind) {
    case Kind::kChoice: {
      const std::string& s = std::get<std::string>(value);
      if (std::find(option.choices.begin(), option.choices.end(), s) == option.choices.end()) {
        return "must be one of " + type_of(option) + ", got '" + s + "'";
      }
      return "";
    }
    case Kind::kInteger: {
      const long long v = std::get<long long>(value);
      if (static_cast<double>(v) < option.min || static_cast<double>(v) > option.max) {
        return "must be within " + bounds_of(option) + ", got " + std::to_string(v);
      }
      return "";
    }
    case Kind::kNumber: {
      const double v = std::get<double>(value);
      if (!std::isfinite(v) || v < option.min || v > option.max) {
        return "must be within " + bounds_of(option) + ", got " + format_number(v);
      }
      return "";
    }
    case Kind::kString:
    case Kind::kBoolean:
      return "";
  }
  return "";
}

std::optional<Value> value_from_toml(const OptionDef& option, const toml::node& node) {
  switch (option.kind) {
    case Kind::kString:
    case Kind::kChoice:
      if (const auto* s = node.as_string()) {
        return Value{s->get()};
      }
      return std::nullopt;
    case Kind::kInteger:
      if (const auto* i = node.as_integer()) {
        return Value{static_cast<long long>(i->get())};
      }
      return std::nullopt;
    case Kind::kNumber:
      if (const auto* d = node.as_floating_point()) {
        return Value{d->get()};
      }
      if (const auto* i = node.as_integer()) {
        return Value{static_cast<double>(i->get())};
      }
      return std::nullopt;
    case Kind::kBoolean:
      if (const auto* b = node.as_boolean()) {
        return Value{b->get()};
      }
      return std::nullopt;
  }
  return std::nullopt;
}

std::optional<Value> value_from_text(const OptionDef& option, const std::string& text) {
  switch (option.kind) {
    case Kind::kString:
    case Kind::kChoice:
      return Value{text};
    case Kind::kInteger: {
      errno = 0;
      char* end = nullptr;
      const long long v = std::strtoll(text.c_str(), &end, 0);
      if (text.empty() || errno != 0 || *end != '\0') {
        return std::nullopt;
      }
      return Value{v};
    }
    case Kind::kNumber: {
      errno = 0;
      char* end = nullptr;
      const double v = std::strtod(text.c_str(), &end);
      if (text.empty() || errno != 0 || *end != '\0') {
        return std::nullopt;
      }
      return Value{v};
    }
    case Kind::kBoolean:
      if (text == "true" || text == "false") {
        return Value{text == "true"};
      }
      return std::nullopt;
  }
  return std::nullopt;
}

std::string known_keys_of(const std::string& section) {
  std::string out;
  for (const OptionDef& option : option_table()) {
    const std::string name = option.name;
    if (name.compare(0, section.size() + 1, section + ".") == 0) {
      out += (out.empty() ? "" : ", ") + name.substr(section.size() + 1);
    }
  }
  return out;
}

std::string known_sections() {
  std::string out;
  std::string last;
  for (const OptionDef& option : option_table()) {
    const std::string name = option.name;
    const std::string section = name.substr(0, name.find('.'));
    if (section != last) {
      out += (out.empty() ? "" : ", ") + section;
      last = section;
    }
  }
  return out;
}

int line_of(const toml::node& node) {
  return static_cast<int>(node.source().begin.line);
}

}  // namespace

std::vector<ConfigOption> config_options() {
  std::vector<ConfigOption> out;
  const DaemonConfig defaults;
  for (const OptionDef& option : option_table()) {
    out.push_back(
        {option.name, "", render(option.get(defaults), false), bounds_of(option), option.doc});
  }
  return out;
}

std::string config_reference_markdown() {
  std::string out =
      "| option | type | default | bounds | meaning |\n"
      "|--------|------|---------|--------|---------|\n";
  const DaemonConfig defaults;
  for (const OptionDef& option : option_table()) {
    out += "| `" + std::string(option.name) + "` | " + type_of(option) + " | `" +
           render(option.get(defaults), true) + "` | " + bounds_of(option) + " | " + option.doc +
           " |\n";
  }
  return out;
}

DaemonConfig parse_daemon_config(const std::string& text, const std::string& source) {
  toml::table root;
  try {
    root = toml::parse(text, source);
  } catch (const toml::parse_error& e) {
    throw InputError(source, static_cast<int>(e.source().begin.line), "",
                     std::string(e.description()));
  }
  DaemonConfig config;
  for (const auto& [section_key, section_node] : root) {
    const std::string section(section_key.str());
    const toml::table* section_table = section_node.as_table();
    if (section_table == nullptr) {
      throw InputError(source, line_of(section_node), section,
                       "expected a [section] (known: " + known_sections() + ")");
    }
    if (known_keys_of(section).empty()) {
      throw InputError(source, line_of(section_node), section,
                       "unknown section (known: " + known_sections() + ")");
    }
    for (const auto& [key, node] : *section_table) {
      const std::string name = section + "." + std::string(key.str());
      const OptionDef* option = find_option(name);
      if (option == nullptr) {
        throw InputError(
            source, line_of(node), name,
            "unknown option (known in [" + section + "]: " + known_keys_of(section) + ")");
      }
      const std::optional<Value> value = value_from_toml(*option, node);
      if (!value) {
        throw InputError(source, line_of(node), name, "must be " + type_of(*option));
      }
      const std::string problem = check(*option, *value);
      if (!problem.empty()) {
        throw InputError(source, line_of(node), name, problem);
      }
      option->set(config, *value);
    }
  }
  return config;
}

DaemonConfig read_daemon_config(const std::string& path) {
  return parse_daemon_config(read_file(path), path);
}

void apply_config_override(DaemonConfig& config, const std::string& assignment) {
  const std::size_t equals = assignment.find('=');
  if (equals == std::string::npos) {
    throw InputError("--set", 0, assignment, "expected section.key=value");
  }
  const std::string name = assignment.substr(0, equals);
  const std::string text = assignment.substr(equals + 1);
  const OptionDef* option = find_option(name);
  if (option == nullptr) {
    throw InputError("--set", 0, name, "unknown option (see lprcald --config-reference)");
  }
  const std::optional<Value> value = value_from_text(*option, text);
  if (!value) {
    throw InputError("--set", 0, name, "must be " + type_of(*option) + ", got '" + text + "'");
  }
  const std::string problem = check(*option, *value);
  if (!problem.empty()) {
    throw InputError("--set", 0, name, problem);
  }
  option->set(config, *value);
}

void validate_daemon_config(const DaemonConfig& config, const std::string& source) {
  if (config.site_file.empty()) {
    throw InputError(source, 0, "site.file", "is required: the site file of the survey");
  }
  const std::vector<std::string> built = built_transport_kinds();
  if (std::find(built.begin(), built.end(), config.bus.kind) == built.end()) {
    std::string list;
    for (const std::string& kind : built) {
      list += (list.empty() ? "" : ", ") + kind;
    }
    throw InputError(source, 0, "bus.kind",
                     "'" + config.bus.kind + "' is not built into this lprcald (built: " +
                         (list.empty() ? std::string("none") : list) + ")");
  }
  if (config.bus.kind == "candump" && config.bus.candump_path.empty()) {
    throw InputError(source, 0, "bus.candump_path", "is required with bus.kind = \"candump\"");
  }
  if (config.bus.reopen_min_ms > config.bus.reopen_max_ms) {
    throw InputError(
        source, 0, "bus.reopen_max_ms",
        "must not be below bus.reopen_min_ms (" + std::to_string(config.bus.reopen_min_ms) + ")");
  }
  if (config.database.empty()) {
    throw InputError(source, 0, "storage.database", "must not be empty");
  }
  if (config.control_socket.empty()) {
    throw InputError(source, 0, "control.socket", "must not be empty");
  }
}

std::string example_config_toml() {
  std::string out =
      "# lprcald configuration. Every option is shown with its default, commented\n"
      "# out; docs/config.md explains them. Only site.file is required.\n";
  const DaemonConfig defaults;
  std::string section;
  for (const OptionDef& option : option_table()) {
    const std::string name = option.name;
    const std::string this_section = name.substr(0, name.find('.'));
    if (this_section != section) {
      section = this_section;
      out += "\n[" + section + "]\n";
    }
    out += "# " + std::string(option.doc) + "\n";
    const std::string key = name.substr(name.find('.') + 1);
    if (name == "site.file") {
      out += key + " = \"/etc/lprcal/site.toml\"\n";
    } else {
      out += "#" + key + " = " + render(option.get(defaults), true) + "\n";
    }
  }
  return out;
}

}  // namespace lprcal

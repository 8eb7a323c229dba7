// lprcald's configuration: every option from one table; every bad value a
// one-line error naming the file, the line and the option.

#include <gtest/gtest.h>

#include <string>

#include "config.h"
#include "lprcal/error.h"
#include "support/process.h"

namespace lprcal {
namespace {

std::string error_of(const std::string& text) {
  try {
    const DaemonConfig config = parse_daemon_config(text, "lprcald.toml");
    validate_daemon_config(config, "lprcald.toml");
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(DaemonConfig, DefaultsComeFromTheTable) {
  const DaemonConfig config = parse_daemon_config("[site]\nfile = \"s.toml\"\n", "x.toml");
  EXPECT_EQ(config.bus.kind, "modbus-tcp");
  EXPECT_EQ(config.bus.modbus_port, 502);
  EXPECT_EQ(config.commit_interval_ms, 1000);
  EXPECT_EQ(config.control_socket, "/run/lprcal/control.sock");
  EXPECT_EQ(config.site_file, "s.toml");
}

TEST(DaemonConfig, ReadsEveryKind) {
  const DaemonConfig config = parse_daemon_config(
      "[bus]\nkind = \"modbus-rtu\"\nserial_device = \"/dev/ttyS3\"\nserial_parity = \"N\"\n"
      "serial_baud = 115200\ncan_base_id = 0x200\ncandump_speed = 2\n"
      "[site]\nfile = \"s.toml\"\n[calibration]\nmove_tolerance_m = 0.25\n",
      "x.toml");
  EXPECT_EQ(config.bus.kind, "modbus-rtu");
  EXPECT_EQ(config.bus.serial_device, "/dev/ttyS3");
  EXPECT_EQ(config.bus.serial_parity, 'N');
  EXPECT_EQ(config.bus.serial_baud, 115200);
  EXPECT_EQ(config.bus.can_base_id, 0x200u);
  EXPECT_DOUBLE_EQ(config.bus.candump_speed, 2.0);
  EXPECT_DOUBLE_EQ(config.move_tolerance_m, 0.25);
}

TEST(DaemonConfig, UnknownOptionIsNamedWithItsLine) {
  EXPECT_EQ(error_of("[site]\nfile = \"s\"\n[bus]\nmodbus_prot = 5020\n"),
            "lprcald.toml:4: field 'bus.modbus_prot': unknown option (known in [bus]: kind, "
            "can_interface, can_base_id, candump_path, candump_speed, modbus_host, modbus_port, "
            "serial_device, serial_baud, serial_parity, serial_data_bits, serial_stop_bits, "
            "modbus_unit_id, poll_interval_ms, response_timeout_ms, reopen_min_ms, reopen_max_ms)");
}

TEST(DaemonConfig, UnknownSectionIsNamed) {
  EXPECT_NE(error_of("[sight]\nfile = \"s\"\n").find("field 'sight': unknown section"),
            std::string::npos);
}

TEST(DaemonConfig, OutOfBoundsIsNamed) {
  EXPECT_EQ(error_of("[site]\nfile = \"s\"\n[bus]\nmodbus_port = 70000\n"),
            "lprcald.toml:4: field 'bus.modbus_port': must be within 1..65535, got 70000");
  EXPECT_EQ(error_of("[site]\nfile = \"s\"\n[storage]\ncommit_interval_ms = 5000\n"),
            "lprcald.toml:4: field 'storage.commit_interval_ms': must be within 50..1000, got "
            "5000");
}

TEST(DaemonConfig, WrongTypeIsNamed) {
  EXPECT_EQ(error_of("[site]\nfile = \"s\"\n[bus]\nmodbus_port = \"502\"\n"),
            "lprcald.toml:4: field 'bus.modbus_port': must be integer");
  EXPECT_EQ(error_of("[site]\nfile = 3\n"), "lprcald.toml:2: field 'site.file': must be string");
}

TEST(DaemonConfig, BadChoiceIsNamed) {
  EXPECT_EQ(error_of("[site]\nfile = \"s\"\n[bus]\nkind = \"profibus\"\n"),
            "lprcald.toml:4: field 'bus.kind': must be one of "
            "modbus-tcp|modbus-rtu|socketcan|candump, got 'profibus'");
}

TEST(DaemonConfig, TomlSyntaxErrorNamesTheLine) {
  EXPECT_NE(error_of("[site]\nfile = \"s\"\n[bus\n").find("lprcald.toml:3:"), std::string::npos);
}

TEST(DaemonConfig, CrossChecksNameTheOption) {
  EXPECT_EQ(error_of("[bus]\nkind = \"modbus-tcp\"\n"),
            "lprcald.toml: field 'site.file': is required: the site file of the survey");
  EXPECT_EQ(error_of("[site]\nfile = \"s\"\n[bus]\nkind = \"candump\"\n"),
            "lprcald.toml: field 'bus.candump_path': is required with bus.kind = \"candump\"");
  EXPECT_EQ(error_of("[site]\nfile = \"s\"\n[bus]\nreopen_min_ms = 900\nreopen_max_ms = 800\n"),
            "lprcald.toml: field 'bus.reopen_max_ms': must not be below bus.reopen_min_ms (900)");
}

TEST(DaemonConfig, OverridesUseTheSameChecks) {
  DaemonConfig config;
  apply_config_override(config, "bus.modbus_port=1502");
  EXPECT_EQ(config.bus.modbus_port, 1502);
  apply_config_override(config, "bus.can_base_id=0x100");
  EXPECT_EQ(config.bus.can_base_id, 0x100u);
  const auto error = [&config](const std::string& assignment) {
    try {
      apply_config_override(config, assignment);
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_EQ(error("bus.modbus_port=0"),
            "--set: field 'bus.modbus_port': must be within 1..65535, got 0");
  EXPECT_EQ(error("bus.modbus_port=12x"),
            "--set: field 'bus.modbus_port': must be integer, got '12x'");
  EXPECT_EQ(error("bus.nothing=1"),
            "--set: field 'bus.nothing': unknown option (see lprcald --config-reference)");
  EXPECT_EQ(error("bus.kind"), "--set: field 'bus.kind': expected section.key=value");
}

TEST(DaemonConfig, ExampleFileParsesToTheDefaults) {
  const DaemonConfig config = parse_daemon_config(example_config_toml(), "example");
  const DaemonConfig defaults;
  EXPECT_EQ(config.bus.kind, defaults.bus.kind);
  EXPECT_EQ(config.database, defaults.database);
  EXPECT_EQ(config.site_file, "/etc/lprcal/site.toml");
}

// docs/control.md carries the reference between two markers; it must be the
// table's own output, so the docs cannot drift from the code.
TEST(DaemonConfig, DocsCarryTheGeneratedReference) {
  const std::string doc = testing::read_text(LPRCAL_SOURCE_DIR "/docs/control.md");
  const std::string begin = "<!-- config-reference:begin -->\n";
  const std::string end = "<!-- config-reference:end -->";
  const std::size_t from = doc.find(begin);
  const std::size_t to = doc.find(end);
  ASSERT_NE(from, std::string::npos);
  ASSERT_NE(to, std::string::npos);
  EXPECT_EQ(doc.substr(from + begin.size(), to - from - begin.size()), config_reference_markdown())
      << "regenerate with: build/bin/lprcald --config-reference";
}

TEST(DaemonConfig, DaemonExitsTwoWithOneLineOnBadConfig) {
  testing::TempDir dir;
  testing::write_text(dir.file("bad.toml"), "[site]\nfile = \"s\"\n[bus]\nmodbus_port = -1\n");
  const testing::CommandResult result = testing::run_command(
      {LPRCAL_BIN_DIR "/lprcald", "--config", dir.file("bad.toml")}, std::chrono::seconds(10));
  EXPECT_EQ(result.exit_code, 2);
  EXPECT_EQ(result.err, "<3>lprcald: " + dir.file("bad.toml") +
                            ":4: field 'bus.modbus_port': must be within 1..65535, got -1\n");
  const testing::CommandResult missing = testing::run_command(
      {LPRCAL_BIN_DIR "/lprcald", "--config", dir.file("absent.toml")}, std::chrono::seconds(10));
  EXPECT_EQ(missing.exit_code, 2);
  EXPECT_NE(missing.err.find("absent.toml"), std::string::npos);
}

}  // namespace
}  // namespace lprcal

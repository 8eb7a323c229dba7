// lprcald's configuration (docs/control.md): the whole input as a TOML file
// through parse_daemon_config and validate_daemon_config, and each of its
// lines as a --set override through apply_config_override. Accepted or
// refused with an InputError naming the source and the option.

#include <string_view>

#include "config.h"
#include "fuzz_target.h"
#include "lprcal/error.h"

LPRCAL_FUZZ_TARGET(daemon_config) {
  using lprcal::fuzz::fuzz_check;
  const std::string text = lprcal::fuzz::as_text(data, size);
  lprcal::DaemonConfig config;
  try {
    config = lprcal::parse_daemon_config(text, "fuzz.toml");
    lprcal::validate_daemon_config(config, "fuzz.toml");
  } catch (const lprcal::InputError& e) {
    fuzz_check(e.file() == "fuzz.toml", "an InputError names the config file");
  }
  lprcal::DaemonConfig overridden;
  std::string_view rest = text;
  while (!rest.empty()) {
    const std::size_t end = rest.find('\n');
    const std::string line(rest.substr(0, end));
    rest = end == std::string_view::npos ? std::string_view() : rest.substr(end + 1);
    try {
      lprcal::apply_config_override(overridden, line);
    } catch (const lprcal::InputError& e) {
      fuzz_check(e.file() == "--set", "an InputError names --set");
    }
  }
  fuzz_check(overridden.control_max_clients >= 1 && overridden.control_max_clients <= 1024,
             "control.max_clients stays within its bounds");
  fuzz_check(overridden.bus.can_base_id <= 0x7E0, "bus.can_base_id stays within its bounds");
  fuzz_check(overridden.bus.serial_parity == 'N' || overridden.bus.serial_parity == 'E' ||
                 overridden.bus.serial_parity == 'O',
             "bus.serial_parity is N, E or O");
  return 0;
}

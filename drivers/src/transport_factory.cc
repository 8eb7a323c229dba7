// make_transport(): the one place that knows which transports this build has.
// A transport whose system support was missing at build time is not compiled
// in; asking for it is a configuration error that names what is built.

#include <memory>
#include <string>
#include <vector>

#include "lprcal/error.h"
#include "lprcal/transport.h"

#ifdef LPRCAL_HAVE_MODBUS
#include "transport_modbus.h"
#endif
#ifdef LPRCAL_HAVE_SOCKETCAN
#include "transport_can.h"
#endif

namespace lprcal {
namespace {

// Every kind lprcal knows, built or not, in the order messages list them.
const std::vector<std::string>& known_kinds() {
  static const std::vector<std::string> kinds = {"socketcan", "candump", "modbus-tcp",
                                                 "modbus-rtu"};
  return kinds;
}

std::string joined(const std::vector<std::string>& names) {
  std::string out;
  for (const std::string& name : names) {
    out += out.empty() ? name : ", " + name;
  }
  return out.empty() ? std::string("none") : out;
}

}  // namespace

std::vector<std::string> built_transport_kinds() {
  std::vector<std::string> kinds;
#ifdef LPRCAL_HAVE_SOCKETCAN
  kinds.emplace_back("socketcan");
  kinds.emplace_back("candump");
#endif
#ifdef LPRCAL_HAVE_MODBUS
  kinds.emplace_back("modbus-tcp");
  kinds.emplace_back("modbus-rtu");
#endif
  return kinds;
}

std::unique_ptr<Transport> make_transport(const TransportConfig& config) {
#ifdef LPRCAL_HAVE_SOCKETCAN
  if (config.kind == "socketcan") {
    return make_socketcan_transport(config);
  }
  if (config.kind == "candump") {
    return make_candump_transport(config);
  }
#endif
#ifdef LPRCAL_HAVE_MODBUS
  if (config.kind == "modbus-tcp" || config.kind == "modbus-rtu") {
    return make_modbus_transport(config);
  }
#endif
  for (const std::string& kind : known_kinds()) {
    if (kind == config.kind) {
      throw InputError(config.source, 0, "bus.kind",
                       "'" + config.kind + "' is not built into this lprcal (built: " +
                           joined(built_transport_kinds()) + ")");
    }
  }
  throw InputError(config.source, 0, "bus.kind",
                   "unknown bus kind '" + config.kind + "' (known: " + joined(known_kinds()) + ")");
}

}  // namespace lprcal

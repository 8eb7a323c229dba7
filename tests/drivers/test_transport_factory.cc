// make_transport(): the kinds this build has, and config errors for the rest.

#include <gtest/gtest.h>

#include <algorithm>
#include <string>
#include <vector>

#include "lprcal/error.h"
#include "lprcal/transport.h"

namespace lprcal {
namespace {

std::string error_of(const std::string& kind) {
  TransportConfig config;
  config.kind = kind;
  config.source = "lprcald.toml";
  try {
    make_transport(config);
  } catch (const InputError& e) {
    return e.what();
  }
  return "(no error)";
}

bool built(const std::string& kind) {
  const std::vector<std::string> kinds = built_transport_kinds();
  return std::find(kinds.begin(), kinds.end(), kind) != kinds.end();
}

TEST(TransportFactory, UnknownKindNamesTheKnownOnes) {
  EXPECT_EQ(error_of("modbus"),
            "lprcald.toml: field 'bus.kind': unknown bus kind 'modbus' (known: socketcan, "
            "candump, modbus-tcp, modbus-rtu)");
}

TEST(TransportFactory, BuiltKindsMatchTheBuild) {
#ifdef LPRCAL_HAVE_MODBUS
  EXPECT_TRUE(built("modbus-tcp"));
  EXPECT_TRUE(built("modbus-rtu"));
#else
  EXPECT_FALSE(built("modbus-tcp"));
  EXPECT_NE(error_of("modbus-tcp").find("'modbus-tcp' is not built into this lprcal (built: "),
            std::string::npos);
#endif
#ifdef LPRCAL_HAVE_SOCKETCAN
  EXPECT_TRUE(built("socketcan"));
  EXPECT_TRUE(built("candump"));
#else
  EXPECT_FALSE(built("socketcan"));
  EXPECT_NE(error_of("socketcan").find("'socketcan' is not built into this lprcal (built: "),
            std::string::npos);
#endif
}

#ifdef LPRCAL_HAVE_MODBUS
TEST(TransportFactory, MakesModbusTransports) {
  TransportConfig config;
  config.kind = "modbus-tcp";
  EXPECT_EQ(make_transport(config)->kind(), "modbus-tcp");
  config.kind = "modbus-rtu";
  EXPECT_EQ(make_transport(config)->kind(), "modbus-rtu");
}
#endif

}  // namespace
}  // namespace lprcal

#pragma once
// Modbus TCP and RTU transports (transport_modbus.cc), for make_transport().

#include <memory>

#include "lprcal/transport.h"

namespace lprcal {

// config.kind is "modbus-tcp" or "modbus-rtu".
std::unique_ptr<Transport> make_modbus_transport(const TransportConfig& config);

}  // namespace lprcal

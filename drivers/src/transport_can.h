#pragma once
// The two CAN transports (docs/protocol.md, "CAN" and "candump logs"):
//   socketcan  a live raw CAN socket (transport_socketcan.cc, Linux only)
//   candump    a replayed can-utils log (transport_candump.cc)
// make_transport() (transport_factory.cc) is the only caller.

#include <memory>

#include "lprcal/transport.h"

namespace lprcal {

// Uses can_interface, can_base_id, response_timeout_ms (per TABLE_ACK) and
// reopen_min_ms / reopen_max_ms. Throws TransportError for a base id without
// room for B+0x1F, an interface name that cannot exist, or non-positive timings.
std::unique_ptr<Transport> make_socketcan_transport(const TransportConfig& config);

// Uses candump_path, candump_speed (0: as fast as the loop takes them; else
// paced by the log's timestamps times this factor) and can_base_id. Every
// interface in the log is read. start() reads the whole log once and throws
// TransportError naming file:line for the first malformed line.
std::unique_ptr<Transport> make_candump_transport(const TransportConfig& config);

}  // namespace lprcal

#pragma once
// The unit's side of one transport, as lpr-unit runs it. The player thread
// publishes cycles at the drive's pace; the server answers table writes and
// reads (through UnitTable) on its own thread until stop().

#include <memory>
#include <string>

#include "fault_plan.h"
#include "lprcal/frames.h"
#include "unit_table.h"

namespace lprcal {

struct UnitServerOptions {
  std::string kind;  // "socketcan" | "modbus-tcp" | "modbus-rtu"
  std::string can_interface = "vcan0";
  std::uint32_t can_base_id = 0x300;
  std::string listen_host = "127.0.0.1";  // modbus-tcp
  int listen_port = 1502;
  std::string serial_device;  // modbus-rtu: the unit's end of the line (pty)
  int serial_baud = 19200;
  char serial_parity = 'E';
  int serial_data_bits = 8;
  int serial_stop_bits = 1;
  int modbus_unit_id = 1;
  // Past cycles the Modbus unit keeps for a late poll (docs/protocol.md,
  // "The cycle history"); 0 behaves as a unit without one.
  int modbus_history = 512;
};

class UnitServer {
 public:
  virtual ~UnitServer() = default;
  // Opens the bus / listening socket and starts serving; throws
  // std::runtime_error with a one-line reason (errno named) if it cannot.
  virtual void start() = 0;
  virtual void stop() = 0;
  // Puts one cycle on the bus (CAN: frames now; Modbus: the input registers
  // the next poll reads). Called from the player thread.
  virtual void publish(const CycleRecord& cycle) = 0;
  // True once a client is connected (Modbus) or always (CAN), so playback
  // can wait for the recorder.
  virtual bool client_present() const = 0;
  // Where clients reach the unit once started, e.g. "127.0.0.1:41234" (the
  // port the kernel chose for --listen HOST:0) or the serial device; for
  // the ready file. "" when there is nothing to say (CAN: the interface).
  virtual std::string endpoint() const { return ""; }
};

std::unique_ptr<UnitServer> make_modbus_unit_server(const UnitServerOptions& options,
                                                    UnitTable& table, FaultPlan& faults);
std::unique_ptr<UnitServer> make_can_unit_server(const UnitServerOptions& options, UnitTable& table,
                                                 FaultPlan& faults);

}  // namespace lprcal

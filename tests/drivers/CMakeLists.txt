# Driver and virtual-unit tests on this machine's kernel: the table codec and
# CRC, drive <-> cycles, the Modbus register map, lpr-unit's table store and
# fault specs, and the Modbus transports end to end against the real lpr-unit
# process (TCP on loopback, RTU on a pty pair). Files that need a transport
# this build leaves out are left out with it.
find_package(GTest REQUIRED)
include(GoogleTest)

file(GLOB LPRCAL_DRIVER_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cc)
if(NOT LPRCAL_WITH_MODBUS)
  list(FILTER LPRCAL_DRIVER_TEST_SOURCES EXCLUDE REGEX "modbus[^/]*$")
endif()
if(NOT LPRCAL_WITH_SOCKETCAN)
  list(FILTER LPRCAL_DRIVER_TEST_SOURCES EXCLUDE REGEX "(socketcan|candump|can_)[^/]*$")
endif()

add_executable(lprcal_driver_tests
  ${LPRCAL_DRIVER_TEST_SOURCES}
  ${CMAKE_CURRENT_SOURCE_DIR}/driver_test_support.cc
  # lpr-unit's table store and fault plan, tested without the process.
  ${PROJECT_SOURCE_DIR}/drivers/unit/unit_table.cc
  ${PROJECT_SOURCE_DIR}/drivers/unit/fault_plan.cc)
target_include_directories(lprcal_driver_tests PRIVATE
  ${CMAKE_CURRENT_SOURCE_DIR}
  ${PROJECT_SOURCE_DIR}/drivers/src
  ${PROJECT_SOURCE_DIR}/drivers/unit)
target_link_libraries(lprcal_driver_tests PRIVATE lprcal_drivers GTest::gtest_main Threads::Threads)
target_compile_definitions(lprcal_driver_tests PRIVATE
  LPRCAL_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}"
  LPRCAL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# The end-to-end tests run the real programs.
add_dependencies(lprcal_driver_tests lpr-unit lprcal)
# Every test bounds its own waits; the timeout only catches a hang nobody foresaw.
gtest_discover_tests(lprcal_driver_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 60
  TEST_FILTER "-ModbusEndToEnd.RtuOverAPtyPairRecordsTheDriveBitIdentical")
# Zero missed cycles at 10x over a pty relay needs the CPU for itself: on two
# cores shared with the solver's acceptance runs a 50 ms stall is possible, so
# this one runs while nothing else does.
add_test(NAME ModbusEndToEnd.RtuOverAPtyPairRecordsTheDriveBitIdentical
  COMMAND lprcal_driver_tests --gtest_filter=ModbusEndToEnd.RtuOverAPtyPairRecordsTheDriveBitIdentical)
set_tests_properties(ModbusEndToEnd.RtuOverAPtyPairRecordsTheDriveBitIdentical
  PROPERTIES RUN_SERIAL TRUE TIMEOUT 60)

# Daemon tests: store, config, control protocol, and the end-to-end runs of
# lprcald with lpr-unit.
file(GLOB LPRCAL_DAEMON_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cc)
if(LPRCAL_DAEMON_TEST_SOURCES)
  add_executable(lprcal_daemon_tests ${LPRCAL_DAEMON_TEST_SOURCES}
    ${PROJECT_SOURCE_DIR}/tests/support/process.cc)
  target_include_directories(lprcal_daemon_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  target_link_libraries(lprcal_daemon_tests PRIVATE lprcal_daemon GTest::gtest_main Threads::Threads)
  target_compile_definitions(lprcal_daemon_tests PRIVATE
    LPRCAL_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}"
    LPRCAL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  add_dependencies(lprcal_daemon_tests lprcald lprcal lpr-unit)
  # The clock-jump test preloads this into lprcald. It is left out of the
  # sanitizers: it only forwards clock_gettime, and an instrumented preload
  # would have to come after the ASan runtime.
  add_library(lprcal_clock_shift MODULE ${PROJECT_SOURCE_DIR}/tests/support/clock_shift.cc)
  target_compile_options(lprcal_clock_shift PRIVATE -fno-sanitize=all)
  target_link_libraries(lprcal_clock_shift PRIVATE ${CMAKE_DL_LIBS})
  add_dependencies(lprcal_daemon_tests lprcal_clock_shift)
  target_compile_definitions(lprcal_daemon_tests PRIVATE
    LPRCAL_CLOCK_SHIFT_LIBRARY="$<TARGET_FILE:lprcal_clock_shift>")
  gtest_discover_tests(lprcal_daemon_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
endif()

# The commissioning flow over Modbus TCP on loopback, as README's main command
# runs it (the same flow over CAN runs in the VM: tests/can).
add_test(NAME commissioning_demo_modbus_tcp
  COMMAND ${PROJECT_SOURCE_DIR}/scripts/commissioning-demo.sh
    --bin ${CMAKE_RUNTIME_OUTPUT_DIRECTORY} --transport modbus-tcp --speed 50)
set_tests_properties(commissioning_demo_modbus_tcp PROPERTIES TIMEOUT 300)

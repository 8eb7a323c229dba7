find_package(GTest REQUIRED)
include(GoogleTest)

file(GLOB LPRCAL_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cc)
add_executable(lprcal_tests ${LPRCAL_TEST_SOURCES} ${CMAKE_CURRENT_SOURCE_DIR}/support/test_support.cc)
target_include_directories(lprcal_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/solver/src)
target_link_libraries(lprcal_tests PRIVATE lprcal_solver lprcal_cholmod GTest::gtest_main Threads::Threads)
target_compile_definitions(lprcal_tests PRIVATE
  LPRCAL_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}"
  LPRCAL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(lprcal_tests lprcal)
# Acceptance runs solve whole simulated sites; allow them time on a loaded CI box.
gtest_discover_tests(lprcal_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)

# SocketCAN needs a kernel with CAN; this one may have none, so the probe runs
# in a throw-away qemu VM on a real vcan0 (tests/vm/README.md). The script
# exits 77 (skipped) where no VM can be had, and fails instead when CI=true.
add_executable(can_probe ${CMAKE_CURRENT_SOURCE_DIR}/vm/can_probe.cc)
add_test(NAME can_vm_probe
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/vm/can-vm.sh -- $<TARGET_FILE:can_probe>)
set_tests_properties(can_vm_probe PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 400)

# The benchmark's table and plot scripts (docs/performance.md), on a small output of their own.
find_package(Python3 COMPONENTS Interpreter)
if(Python3_FOUND)
  add_test(NAME benchmark_scripts
    COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/scripts/test_benchmark_scripts.py)
endif()

# The checked-in .clang-format is the style; a file that drifts from it fails here.
find_program(CLANG_FORMAT clang-format)
if(CLANG_FORMAT)
  file(GLOB_RECURSE LPRCAL_FORMATTED_SOURCES CONFIGURE_DEPENDS
    ${PROJECT_SOURCE_DIR}/solver/*.cc ${PROJECT_SOURCE_DIR}/solver/*.h
    ${PROJECT_SOURCE_DIR}/report/*.cc ${PROJECT_SOURCE_DIR}/report/*.h
    ${PROJECT_SOURCE_DIR}/cli/*.cc ${PROJECT_SOURCE_DIR}/bench/*.cc ${PROJECT_SOURCE_DIR}/bench/*.h
    ${PROJECT_SOURCE_DIR}/drivers/*.cc ${PROJECT_SOURCE_DIR}/drivers/*.h
    ${PROJECT_SOURCE_DIR}/daemon/*.cc ${PROJECT_SOURCE_DIR}/daemon/*.h
    ${PROJECT_SOURCE_DIR}/tests/*.cc ${PROJECT_SOURCE_DIR}/tests/*.h)
  add_test(NAME clang_format
    COMMAND ${CLANG_FORMAT} --dry-run --Werror ${LPRCAL_FORMATTED_SOURCES}
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
endif()

# Driver and virtual-unit tests on this machine's kernel (Modbus, codecs, candump).
add_subdirectory(drivers)
# Daemon tests.
add_subdirectory(daemon)
# The calibration report, in a real browser too.
add_subdirectory(report)
# SocketCAN tests: a real vcan bus, inside the throw-away VM of tests/vm.
add_subdirectory(can)
# Fuzz harnesses replayed on their crash inputs and seeds (docs/reliability.md).
add_subdirectory(fuzz)
# Load: an hour at 100 Hz x 30 transponders at 20x (label load, docs/reliability.md).
add_subdirectory(load)

# The service as installed: FHS places, systemd-analyze verify and security.
add_test(NAME systemd_unit COMMAND ${PROJECT_SOURCE_DIR}/tests/systemd/check-unit.sh ${CMAKE_BINARY_DIR})
set_tests_properties(systemd_unit PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 120)

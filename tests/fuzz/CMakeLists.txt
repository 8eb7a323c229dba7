# Fuzzing (docs/reliability.md). One harness per parser, fuzz_<target>.cc,
# built two ways:
#  - lprcal_fuzz_regression_tests (with the test suite, any compiler): replays
#    regressions/<target>/ and corpus/<target>/ through every harness;
#  - fuzz_<target> libFuzzer executables (LPRCAL_BUILD_FUZZERS=ON, clang):
#    scripts/fuzz.sh builds and runs them for a bounded time each.
file(GLOB LPRCAL_FUZZ_HARNESSES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_*.cc)

# The parsers' internal headers: the CAN codec, candump and Modbus map live in
# drivers/src, the daemon's config and control server in daemon/.
set(LPRCAL_FUZZ_INCLUDES ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/drivers/src)

if(LPRCAL_BUILD_TESTS)
  add_executable(lprcal_fuzz_regression_tests test_fuzz_regressions.cc ${LPRCAL_FUZZ_HARNESSES})
  target_include_directories(lprcal_fuzz_regression_tests PRIVATE ${LPRCAL_FUZZ_INCLUDES})
  target_link_libraries(lprcal_fuzz_regression_tests PRIVATE lprcal_daemon GTest::gtest_main)
  target_compile_definitions(lprcal_fuzz_regression_tests PRIVATE
    LPRCAL_FUZZ_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
  gtest_discover_tests(lprcal_fuzz_regression_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120)
endif()

if(LPRCAL_BUILD_FUZZERS)
  # Only the parsers and what they call, not the whole libraries: the solver's
  # numerics (Eigen, CHOLMOD) would triple the instrumented build that CI
  # waits for, and no parser reaches them. A parser that starts calling into
  # another file shows up here as a link error of its fuzz target.
  # Imported targets are seen only below the directory that found them.
  find_package(nlohmann_json 3 REQUIRED)
  if(LPRCAL_WITH_MODBUS)
    pkg_check_modules(LIBMODBUS REQUIRED IMPORTED_TARGET libmodbus)
  endif()
  set(solver_src ${PROJECT_SOURCE_DIR}/solver/src)
  set(drivers_src ${PROJECT_SOURCE_DIR}/drivers/src)
  set(daemon_src ${PROJECT_SOURCE_DIR}/daemon)
  set(parser_sources
    ${solver_src}/error.cc ${solver_src}/io_drive.cc ${solver_src}/io_site.cc
    ${solver_src}/io_tables.cc ${solver_src}/names.cc ${solver_src}/atomic_file.cc
    ${drivers_src}/frames.cc ${drivers_src}/table_status.cc ${drivers_src}/can_codec.cc
    ${drivers_src}/candump.cc ${drivers_src}/modbus_map.cc
    ${daemon_src}/config.cc ${daemon_src}/control_server.cc ${daemon_src}/event_loop.cc
    ${daemon_src}/log.cc)
  # validate_daemon_config() asks which transports are built in.
  set(transport_sources ${drivers_src}/transport_factory.cc ${drivers_src}/transport_candump.cc)
  if(LPRCAL_WITH_MODBUS)
    list(APPEND transport_sources ${drivers_src}/transport_modbus.cc)
  endif()
  if(LPRCAL_WITH_SOCKETCAN)
    list(APPEND transport_sources ${drivers_src}/transport_socketcan.cc)
  endif()
  add_library(lprcal_fuzz_parsers STATIC ${parser_sources} ${transport_sources})
  target_include_directories(lprcal_fuzz_parsers PUBLIC
    ${PROJECT_SOURCE_DIR}/solver/include ${solver_src}
    ${PROJECT_SOURCE_DIR}/drivers/include ${drivers_src} ${daemon_src})
  target_link_libraries(lprcal_fuzz_parsers PUBLIC
    Eigen3::Eigen nlohmann_json::nlohmann_json PkgConfig::TOMLPLUSPLUS Threads::Threads)
  if(LPRCAL_WITH_MODBUS)
    target_compile_definitions(lprcal_fuzz_parsers PUBLIC LPRCAL_HAVE_MODBUS=1)
    target_link_libraries(lprcal_fuzz_parsers PUBLIC PkgConfig::LIBMODBUS)
  endif()
  if(LPRCAL_WITH_SOCKETCAN)
    target_compile_definitions(lprcal_fuzz_parsers PUBLIC LPRCAL_HAVE_SOCKETCAN=1)
  endif()

  set(fuzzers)
  foreach(harness ${LPRCAL_FUZZ_HARNESSES})
    get_filename_component(name ${harness} NAME_WE)
    add_executable(${name} ${harness})
    target_include_directories(${name} PRIVATE ${LPRCAL_FUZZ_INCLUDES})
    target_compile_definitions(${name} PRIVATE LPRCAL_FUZZ_LIBFUZZER=1)
    target_link_libraries(${name} PRIVATE lprcal_fuzz_parsers)
    target_link_options(${name} PRIVATE -fsanitize=fuzzer)
    list(APPEND fuzzers ${name})
  endforeach()
  add_custom_target(lprcal_fuzzers DEPENDS ${fuzzers})
endif()

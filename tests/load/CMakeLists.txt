# Load tests (docs/reliability.md): an hour of a 100 Hz drive with 30
# transponders, replayed at 20x, and Modbus TCP at the multiple it follows.
# Label `load`: minutes long, so `./build.sh test` runs them only in its
# hardening stage (CI=true or LPRCAL_HARDENING=1), or `ctest -L load`.
add_executable(lprcal_load_tests test_load.cc ${PROJECT_SOURCE_DIR}/tests/support/process.cc)
target_include_directories(lprcal_load_tests PRIVATE
  ${PROJECT_SOURCE_DIR}/tests ${PROJECT_SOURCE_DIR}/drivers/src)
target_link_libraries(lprcal_load_tests PRIVATE lprcal_daemon GTest::gtest_main Threads::Threads)
target_compile_definitions(lprcal_load_tests PRIVATE
  LPRCAL_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
add_dependencies(lprcal_load_tests lprcald lpr-unit)
gtest_discover_tests(lprcal_load_tests DISCOVERY_TIMEOUT 60
  PROPERTIES TIMEOUT 900 LABELS load RUN_SERIAL TRUE)

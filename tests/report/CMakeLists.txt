# The calibration report: its text (test_report.cc), `lprcal solve --report`
# (test_report_cli.cc), the page in a real browser, its limits on a
# 10^6-cycle drive and `lprcal report` against a real lprcald
# (test_report_browser.cc). The browser tests skip without
# chromium, and fail instead when CI=true. zlib decodes the screenshots.
find_package(ZLIB)
if(NOT ZLIB_FOUND)
  message(WARNING "zlib not found: the report tests are not built (scripts/install-deps.sh)")
  return()
endif()
add_executable(lprcal_report_tests
  ${CMAKE_CURRENT_SOURCE_DIR}/test_report.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/test_report_browser.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/test_report_cli.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/browser.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/synthetic.cc
  ${PROJECT_SOURCE_DIR}/tests/support/process.cc)
target_include_directories(lprcal_report_tests PRIVATE
  ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/tests ${PROJECT_SOURCE_DIR}/report/src)
target_link_libraries(lprcal_report_tests PRIVATE
  lprcal_report lprcal_daemon ZLIB::ZLIB GTest::gtest_main Threads::Threads)
target_compile_definitions(lprcal_report_tests PRIVATE
  LPRCAL_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}"
  LPRCAL_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  LPRCAL_REPORT_TEST_OUTPUT="${CMAKE_CURRENT_BINARY_DIR}")
add_dependencies(lprcal_report_tests lprcal lprcald)
# GTEST_SKIP (no chromium) shows as skipped in ctest, not as passed.
gtest_discover_tests(lprcal_report_tests DISCOVERY_TIMEOUT 60
  PROPERTIES TIMEOUT 300 SKIP_REGULAR_EXPRESSION "\\[  SKIPPED \\]")

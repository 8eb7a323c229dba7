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

# The checked-in .clang-format is the style; a file that drifts from it fails here.
find_program(CLANG_FORMAT clang-format)
if(CLANG_FORMAT)
  file(GLOB_RECURSE LPRCAL_FORMATTED_SOURCES CONFIGURE_DEPENDS
    ${PROJECT_SOURCE_DIR}/solver/*.cc ${PROJECT_SOURCE_DIR}/solver/*.h
    ${PROJECT_SOURCE_DIR}/cli/*.cc ${PROJECT_SOURCE_DIR}/bench/*.cc
    ${PROJECT_SOURCE_DIR}/tests/*.cc ${PROJECT_SOURCE_DIR}/tests/*.h)
  add_test(NAME clang_format
    COMMAND ${CLANG_FORMAT} --dry-run --Werror ${LPRCAL_FORMATTED_SOURCES}
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
endif()

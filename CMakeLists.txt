cmake_minimum_required(VERSION 3.25)
project(lprcal VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

option(LPRCAL_BUILD_TESTS "Build the test suite" ON)
option(LPRCAL_BUILD_BENCHMARKS "Build the Google Benchmark cases" ON)
# libFuzzer targets of every parser (tests/fuzz, scripts/fuzz.sh): clang only,
# in a build directory of their own, because every library is instrumented.
option(LPRCAL_BUILD_FUZZERS "Build the libFuzzer targets (needs clang)" OFF)
if(LPRCAL_BUILD_FUZZERS)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "LPRCAL_BUILD_FUZZERS needs clang: -DCMAKE_CXX_COMPILER=clang++")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined
                      -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=address,undefined)
endif()

add_compile_options(-Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(Threads REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(TOMLPLUSPLUS REQUIRED IMPORTED_TARGET tomlplusplus)
find_package(CLI11 REQUIRED)
# Debian's SuiteSparse 5 ships no CMake config; CHOLMOD is found by hand.
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse REQUIRED)
find_library(CHOLMOD_LIBRARY cholmod REQUIRED)
add_library(lprcal_cholmod INTERFACE)
target_include_directories(lprcal_cholmod SYSTEM INTERFACE ${CHOLMOD_INCLUDE_DIR})
target_link_libraries(lprcal_cholmod INTERFACE ${CHOLMOD_LIBRARY})

add_subdirectory(solver)
add_subdirectory(report)
add_subdirectory(drivers)
add_subdirectory(daemon)
add_subdirectory(cli)

if(LPRCAL_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
elseif(LPRCAL_BUILD_FUZZERS)
  add_subdirectory(tests/fuzz)
endif()
if(LPRCAL_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()

# cmake --install: binaries, the systemd unit and sysusers file, the example
# configuration and the docs, in their FHS places (CMAKE_INSTALL_PREFIX=/usr
# for a system install).
include(GNUInstallDirs)
install(TARGETS lprcal RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
if(TARGET lprcald)
  install(TARGETS lprcald RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
  # The example configuration is the option table's own output, so it cannot drift.
  add_custom_command(OUTPUT ${CMAKE_BINARY_DIR}/lprcald.toml.example
    COMMAND lprcald --example-config > ${CMAKE_BINARY_DIR}/lprcald.toml.example
    DEPENDS lprcald VERBATIM)
  add_custom_target(lprcald_example_config ALL DEPENDS ${CMAKE_BINARY_DIR}/lprcald.toml.example)
  install(FILES ${CMAKE_BINARY_DIR}/lprcald.toml.example DESTINATION ${CMAKE_INSTALL_DOCDIR})
  # /etc/lprcal/lprcald.toml only if the site has none: an install never overwrites it.
  install(CODE "
    if(CMAKE_INSTALL_PREFIX STREQUAL \"/usr\")
      set(etc \"/etc\")
    else()
      set(etc \"\${CMAKE_INSTALL_PREFIX}/etc\")
    endif()
    if(NOT EXISTS \"\$ENV{DESTDIR}\${etc}/lprcal/lprcald.toml\")
      file(INSTALL \"${CMAKE_BINARY_DIR}/lprcald.toml.example\"
           DESTINATION \"\${etc}/lprcal\"
           RENAME lprcald.toml PERMISSIONS OWNER_READ OWNER_WRITE GROUP_READ WORLD_READ)
    endif()")
endif()
if(TARGET lpr-unit)
  install(TARGETS lpr-unit RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endif()
install(FILES systemd/lprcald.service DESTINATION lib/systemd/system)
install(FILES systemd/lprcal.sysusers.conf DESTINATION lib/sysusers.d RENAME lprcal.conf)
install(DIRECTORY docs/ DESTINATION ${CMAKE_INSTALL_DOCDIR} FILES_MATCHING PATTERN "*.md" PATTERN "*.png")
install(FILES README.md DESTINATION ${CMAKE_INSTALL_DOCDIR})

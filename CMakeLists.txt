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
add_subdirectory(drivers)
add_subdirectory(cli)

if(LPRCAL_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(LPRCAL_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()

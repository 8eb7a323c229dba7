# Google Benchmark cases (see docs/performance.md). The oracle cases time the
# refinement alone, so they use the solver's internals from solver/src.
find_package(benchmark REQUIRED)
# Ceres Solver is the benchmark's yardstick only: when it is installed the
# comparison cases are compiled in; the product never links it.
find_package(Ceres QUIET)

# The truth helpers of the tests (true state, errors against the truth) serve here too.
add_executable(lprcal_bench ${CMAKE_CURRENT_SOURCE_DIR}/bench_solver.cc
  ${PROJECT_SOURCE_DIR}/tests/support/test_support.cc)
target_include_directories(lprcal_bench PRIVATE ${PROJECT_SOURCE_DIR}/solver/src
  ${PROJECT_SOURCE_DIR}/tests)
target_link_libraries(lprcal_bench PRIVATE
  lprcal_solver lprcal_cholmod benchmark::benchmark Threads::Threads)
if(Ceres_FOUND)
  message(STATUS "Ceres ${Ceres_VERSION} found: lprcal_bench compares against it")
  target_sources(lprcal_bench PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/ceres_refine.cc)
  target_link_libraries(lprcal_bench PRIVATE Ceres::ceres)
  target_compile_definitions(lprcal_bench PRIVATE LPRCAL_BENCH_HAVE_CERES)
else()
  message(STATUS "Ceres not found: lprcal_bench without the Ceres comparison")
endif()

# Google Benchmark cases (see docs/performance.md). The oracle cases time the
# refinement alone, so they use the solver's internals from solver/src.
find_package(benchmark REQUIRED)

# The truth helpers of the tests (true state, errors against the truth) serve here too.
add_executable(lprcal_bench ${CMAKE_CURRENT_SOURCE_DIR}/bench_solver.cc
  ${PROJECT_SOURCE_DIR}/tests/support/test_support.cc)
target_include_directories(lprcal_bench PRIVATE ${PROJECT_SOURCE_DIR}/solver/src
  ${PROJECT_SOURCE_DIR}/tests)
target_link_libraries(lprcal_bench PRIVATE
  lprcal_solver lprcal_cholmod benchmark::benchmark Threads::Threads)

# The survey solver library: formats, simulator and solver. Public headers in
# include/lprcal, internals in src/ (not installed, not for callers).
file(GLOB LPRCAL_SOLVER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cc)
add_library(lprcal_solver STATIC ${LPRCAL_SOLVER_SOURCES})
target_include_directories(lprcal_solver
  PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(lprcal_solver
  PUBLIC Eigen3::Eigen
  PRIVATE PkgConfig::TOMLPLUSPLUS lprcal_cholmod Threads::Threads)
target_compile_definitions(lprcal_solver PRIVATE LPRCAL_VERSION="${PROJECT_VERSION}")

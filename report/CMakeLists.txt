# The calibration report (docs/report.md): one self-contained HTML page per
# survey. Public header in include/lprcal, internals in src/. The moved
# transponders come from the daemon library's table comparison, the one
# `lprcal compare` uses, so the two never disagree.
file(GLOB LPRCAL_REPORT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cc)
add_library(lprcal_report STATIC ${LPRCAL_REPORT_SOURCES})
target_include_directories(lprcal_report
  PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(lprcal_report PUBLIC lprcal_solver PRIVATE lprcal_daemon)
target_compile_definitions(lprcal_report PRIVATE LPRCAL_VERSION="${PROJECT_VERSION}")

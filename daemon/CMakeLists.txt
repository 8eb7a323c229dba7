# The commissioning daemon lprcald: library (store, config, control protocol,
# event loop pieces) and the program. The `lprcal` client commands link the
# library too.
find_package(nlohmann_json 3 REQUIRED)
pkg_check_modules(SQLITE3 REQUIRED IMPORTED_TARGET sqlite3)
pkg_check_modules(LIBSYSTEMD IMPORTED_TARGET libsystemd)

file(GLOB LPRCAL_DAEMON_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
list(FILTER LPRCAL_DAEMON_SOURCES EXCLUDE REGEX "lprcald_main\\.cc$")
add_library(lprcal_daemon STATIC ${LPRCAL_DAEMON_SOURCES})
target_include_directories(lprcal_daemon PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(lprcal_daemon
  PUBLIC lprcal_drivers lprcal_solver nlohmann_json::nlohmann_json
  PRIVATE PkgConfig::SQLITE3 PkgConfig::TOMLPLUSPLUS Threads::Threads)
target_compile_definitions(lprcal_daemon PRIVATE LPRCAL_VERSION="${PROJECT_VERSION}")
if(LIBSYSTEMD_FOUND)
  target_compile_definitions(lprcal_daemon PRIVATE LPRCAL_HAVE_LIBSYSTEMD=1)
  target_link_libraries(lprcal_daemon PRIVATE PkgConfig::LIBSYSTEMD)
endif()

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/lprcald_main.cc)
  add_executable(lprcald lprcald_main.cc)
  target_link_libraries(lprcald PRIVATE lprcal_daemon CLI11::CLI11)
  target_compile_definitions(lprcald PRIVATE LPRCAL_VERSION="${PROJECT_VERSION}")
endif()

# Bus drivers (lprcal side) and the virtual measuring unit lpr-unit (unit side).
# One file per transport; a transport whose system support is missing is left
# out of the build and make_transport() names it as not built (a config error).
#   *socketcan*.cc           : need <linux/can.h> (can_codec.cc and candump.cc are
#                              plain C++; unit_can.cc checks LPRCAL_HAVE_SOCKETCAN)
#   *modbus*.cc              : need libmodbus
include(CheckIncludeFileCXX)
check_include_file_cxx(linux/can/raw.h LPRCAL_HAVE_LINUX_CAN)
option(LPRCAL_WITH_SOCKETCAN "Build the SocketCAN transport" ${LPRCAL_HAVE_LINUX_CAN})
pkg_check_modules(LIBMODBUS IMPORTED_TARGET libmodbus)
option(LPRCAL_WITH_MODBUS "Build the Modbus TCP/RTU transports" ${LIBMODBUS_FOUND})

function(lprcal_filter_transport_sources out_var)
  set(kept)
  foreach(file ${ARGN})
    get_filename_component(name ${file} NAME)
    if(name MATCHES "socketcan" AND NOT LPRCAL_WITH_SOCKETCAN)
      continue()
    endif()
    if(name MATCHES "modbus" AND NOT LPRCAL_WITH_MODBUS)
      continue()
    endif()
    list(APPEND kept ${file})
  endforeach()
  set(${out_var} ${kept} PARENT_SCOPE)
endfunction()

file(GLOB LPRCAL_DRIVER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cc)
lprcal_filter_transport_sources(LPRCAL_DRIVER_SOURCES ${LPRCAL_DRIVER_SOURCES})
add_library(lprcal_drivers STATIC ${LPRCAL_DRIVER_SOURCES})
target_include_directories(lprcal_drivers
  PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(lprcal_drivers PUBLIC lprcal_solver PRIVATE Threads::Threads)
if(LPRCAL_WITH_SOCKETCAN)
  target_compile_definitions(lprcal_drivers PUBLIC LPRCAL_HAVE_SOCKETCAN=1)
endif()
if(LPRCAL_WITH_MODBUS)
  target_compile_definitions(lprcal_drivers PUBLIC LPRCAL_HAVE_MODBUS=1)
  target_link_libraries(lprcal_drivers PUBLIC PkgConfig::LIBMODBUS)
endif()

file(GLOB LPRCAL_UNIT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/unit/*.cc)
lprcal_filter_transport_sources(LPRCAL_UNIT_SOURCES ${LPRCAL_UNIT_SOURCES})
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/unit/lpr_unit_main.cc)
  add_executable(lpr-unit ${LPRCAL_UNIT_SOURCES})
  target_include_directories(lpr-unit PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/unit ${CMAKE_CURRENT_SOURCE_DIR}/src)
  target_link_libraries(lpr-unit PRIVATE lprcal_drivers CLI11::CLI11 Threads::Threads)
  target_compile_definitions(lpr-unit PRIVATE LPRCAL_VERSION="${PROJECT_VERSION}")
endif()

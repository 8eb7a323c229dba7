# CAN tests, in two executables:
#  lprcal_can_codec_tests  frames, cycle assembly, table transfer and candump
#                          logs as pure functions; runs here on any kernel.
#  lprcal_can_tests        the SocketCAN transport against lpr-unit on a real
#                          vcan0. This machine's kernel may have no CAN, so it
#                          runs in ONE throw-away qemu VM (tests/vm/can-vm.sh):
#                          one boot for all cases, because a boot costs seconds
#                          of emulation. Outside a VM every case skips.

add_executable(lprcal_can_codec_tests
  ${CMAKE_CURRENT_SOURCE_DIR}/test_can_codec.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/test_candump.cc)
target_include_directories(lprcal_can_codec_tests PRIVATE ${PROJECT_SOURCE_DIR}/drivers/src)
target_link_libraries(lprcal_can_codec_tests PRIVATE lprcal_drivers GTest::gtest_main)
gtest_discover_tests(lprcal_can_codec_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120)

if(LPRCAL_WITH_SOCKETCAN)
  add_executable(lprcal_can_tests ${CMAKE_CURRENT_SOURCE_DIR}/test_can_vm.cc)
  target_include_directories(lprcal_can_tests PRIVATE ${PROJECT_SOURCE_DIR}/drivers/src)
  target_link_libraries(lprcal_can_tests PRIVATE lprcal_drivers GTest::gtest_main
    Threads::Threads)
  add_dependencies(lprcal_can_tests lprcal)
  if(TARGET lpr-unit)
    add_dependencies(lprcal_can_tests lpr-unit)
  endif()
  # candump (can-utils) records one drive live when the host has it; the VM
  # gets a copy at the same path with --file.
  find_program(LPRCAL_CANDUMP candump)
  set(candump_file)
  if(LPRCAL_CANDUMP)
    set(candump_file --file ${LPRCAL_CANDUMP})
  endif()
  target_compile_definitions(lprcal_can_tests PRIVATE
    LPRCAL_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}"
    LPRCAL_CANDUMP_PATH="${LPRCAL_CANDUMP}")
  add_test(NAME can_vm_tests
    COMMAND ${PROJECT_SOURCE_DIR}/tests/vm/can-vm.sh --timeout 400
      --file ${CMAKE_RUNTIME_OUTPUT_DIRECTORY} ${candump_file}
      -- $<TARGET_FILE:lprcal_can_tests>)
  set_tests_properties(can_vm_tests PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 600 LABELS vm)
endif()

# The whole commissioning flow over CAN: lpr-unit plays a drive on vcan0,
# lprcald records it, calibrates, writes the table back over CAN, and the
# table lpr-unit holds is checked against the truth (scripts/commissioning-demo.sh).
if(LPRCAL_WITH_SOCKETCAN)
  add_test(NAME can_vm_commissioning
    COMMAND ${PROJECT_SOURCE_DIR}/tests/vm/can-vm.sh --timeout 400
      --file ${CMAKE_RUNTIME_OUTPUT_DIRECTORY} --file ${PROJECT_SOURCE_DIR}/scripts
      -- ${PROJECT_SOURCE_DIR}/scripts/commissioning-demo.sh
      --bin ${CMAKE_RUNTIME_OUTPUT_DIRECTORY} --transport socketcan --speed 20)
  set_tests_properties(can_vm_commissioning PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 600 LABELS vm)
endif()


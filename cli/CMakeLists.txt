add_executable(lprcal lprcal_main.cc client_commands.cc)
target_link_libraries(lprcal PRIVATE lprcal_solver lprcal_report lprcal_daemon CLI11::CLI11)
target_compile_definitions(lprcal PRIVATE LPRCAL_VERSION="${PROJECT_VERSION}")

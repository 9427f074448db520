# tools: the endocp command-line program, the only code that parses a command line.
# endocp_cli holds every command and the config reader; the program adds main(). The fuzz
# target tests/fuzz/fuzz_config.cpp links endocp_cli to drive the real parser.
find_package(nlohmann_json 3.11 REQUIRED)  # --json documents (tools/endocp/output_mode.h)
add_library(endocp_cli STATIC
  endocp/simulate.cpp
  endocp/train.cpp
  endocp/bench.cpp
  endocp/calibrate.cpp
  endocp/config_file.cpp
  endocp/config_registry.cpp
  endocp/output_mode.cpp
  endocp/progress.cpp
  endocp/shared_options.cpp
  endocp/summary_json.cpp
  endocp/toml_reader.cpp
  endocp/validators.cpp
  endocp/paper_tables.cpp
  endocp/reproduce.cpp
  endocp/verify.cpp
)
target_include_directories(endocp_cli PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(endocp_cli PUBLIC endocp_engine CLI11::CLI11 fmt::fmt TBB::tbb
  nlohmann_json::nlohmann_json)
set(endocp_build_definitions
  ENDOCP_VERSION="${PROJECT_VERSION}" ENDOCP_GIT_COMMIT="${ENDOCP_GIT_COMMIT}"
  ENDOCP_REPORT_SCRIPT="${PROJECT_SOURCE_DIR}/tools/report/endocp_report.py")
target_compile_definitions(endocp_cli PRIVATE ${endocp_build_definitions})

add_executable(endocp endocp/main.cpp endocp/cpu_check.cpp)
# The CPU check must itself run on any x86-64 CPU: the later -march wins.
set(endocp_isa_level 0)
if(ENDOCP_ISA STREQUAL "x86-64")
  set(endocp_isa_level 1)
elseif(ENDOCP_ISA MATCHES "^x86-64-v([234])$")
  set(endocp_isa_level ${CMAKE_MATCH_1})
endif()
set_source_files_properties(endocp/cpu_check.cpp PROPERTIES
  COMPILE_OPTIONS "-march=x86-64"
  COMPILE_DEFINITIONS "ENDOCP_ISA_LEVEL=${endocp_isa_level};ENDOCP_ISA_NAME=\"${ENDOCP_ISA}\"")
target_link_libraries(endocp PRIVATE endocp_cli)
target_compile_definitions(endocp PRIVATE ${endocp_build_definitions})

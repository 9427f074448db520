# tools: the endocp command-line program, the only code that parses a command line.
add_executable(endocp
  endocp/main.cpp
  endocp/simulate.cpp
  endocp/train.cpp
  endocp/bench.cpp
  endocp/calibrate.cpp
  endocp/config_file.cpp
  endocp/config_registry.cpp
  endocp/progress.cpp
  endocp/shared_options.cpp
  endocp/toml_reader.cpp
  endocp/validators.cpp
  endocp/paper_tables.cpp
  endocp/reproduce.cpp
)
target_include_directories(endocp PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(endocp PRIVATE endocp_engine CLI11::CLI11 fmt::fmt TBB::tbb)
target_compile_definitions(endocp PRIVATE
  ENDOCP_VERSION="${PROJECT_VERSION}" ENDOCP_GIT_COMMIT="${ENDOCP_GIT_COMMIT}"
  ENDOCP_REPORT_SCRIPT="${PROJECT_SOURCE_DIR}/tools/report/endocp_report.py")

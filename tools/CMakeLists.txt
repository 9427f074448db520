# tools: the endocp command-line program, the only code that parses a command line.
# endocp_cli holds every command and the config reader; the program adds main(). The fuzz
# target tests/fuzz/fuzz_config.cpp links endocp_cli to drive the real parser.

# Build provenance (tools/endocp/build_info.h). The commit is read at every build, and the
# generated .cpp changes only when a string in it does: a new commit recompiles that one
# file and relinks the programs, nothing else.
string(TOUPPER "${CMAKE_BUILD_TYPE}" endocp_build_type_upper)
get_directory_property(endocp_dir_options COMPILE_OPTIONS)
string(JOIN " " endocp_compile_flags ${CMAKE_CXX_FLAGS} ${CMAKE_CXX_FLAGS_${endocp_build_type_upper}}
       ${endocp_dir_options})
string(STRIP "${endocp_compile_flags}" endocp_compile_flags)
set(endocp_build_info_cpp ${CMAKE_CURRENT_BINARY_DIR}/generated/build_info.cpp)
add_custom_target(endocp_build_info_write
  COMMAND ${CMAKE_COMMAND}
          -DOUT=${endocp_build_info_cpp}
          -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
          -DVERSION=${PROJECT_VERSION}
          "-DCOMPILER=${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER_VERSION}"
          "-DFLAGS=${endocp_compile_flags}"
          -DISA=${ENDOCP_ISA}
          -DBUILD_TYPE=${CMAKE_BUILD_TYPE}
          -P ${PROJECT_SOURCE_DIR}/cmake/write_build_info.cmake
  BYPRODUCTS ${endocp_build_info_cpp}
  COMMENT "Reading the git commit for the build provenance"
  VERBATIM)
add_library(endocp_build_info STATIC ${endocp_build_info_cpp})
target_include_directories(endocp_build_info PRIVATE ${PROJECT_SOURCE_DIR})
add_dependencies(endocp_build_info endocp_build_info_write)

find_package(nlohmann_json 3.11 REQUIRED)  # --json documents (tools/endocp/output_mode.h)
add_library(endocp_cli STATIC
  endocp/simulate.cpp
  endocp/train.cpp
  endocp/bench.cpp
  endocp/calibrate.cpp
  endocp/config_file.cpp
  endocp/config_registry.cpp
  endocp/output_mode.cpp
  endocp/console.cpp
  endocp/outputs.cpp
  endocp/progress.cpp
  endocp/shared_options.cpp
  endocp/summary_json.cpp
  endocp/validators.cpp
  endocp/usage_errors.cpp
  endocp/paper_tables.cpp
  endocp/reproduce.cpp
  endocp/seed_tables.cpp
  endocp/verify.cpp
  endocp/merge.cpp
  endocp/processes.cpp
  endocp/plot.cpp
  endocp/version.cpp
  endocp/report_tool.cpp
)
target_include_directories(endocp_cli PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(endocp_cli PUBLIC endocp_engine CLI11::CLI11 fmt::fmt TBB::tbb
  nlohmann_json::nlohmann_json)
target_link_libraries(endocp_cli PRIVATE endocp_build_info tomlplusplus::tomlplusplus)

# The report tool is found relative to the binary (tools/endocp/report_tool.h): the data
# directory relative to the bin directory, which the build tree mirrors by staging the
# tool at <binary dir>/<that path>/report.
file(RELATIVE_PATH endocp_data_reldir ${CMAKE_INSTALL_FULL_BINDIR} ${CMAKE_INSTALL_FULL_DATADIR}/endocp)
set_source_files_properties(endocp/report_tool.cpp PROPERTIES
  COMPILE_DEFINITIONS "ENDOCP_DATA_RELDIR=\"${endocp_data_reldir}\"")
file(GLOB endocp_report_files CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/report/*.py)
set(endocp_staged_report "")
foreach(f ${endocp_report_files})
  get_filename_component(name ${f} NAME)
  set(staged ${CMAKE_CURRENT_BINARY_DIR}/${endocp_data_reldir}/report/${name})
  add_custom_command(OUTPUT ${staged} COMMAND ${CMAKE_COMMAND} -E copy ${f} ${staged}
                     DEPENDS ${f} VERBATIM)
  list(APPEND endocp_staged_report ${staged})
endforeach()
add_custom_target(endocp_report_tool ALL DEPENDS ${endocp_staged_report})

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
target_link_libraries(endocp PRIVATE endocp_cli endocp_cluster)
if(ENDOCP_HAVE_MPI)
  # MUMPS's sequential build (libdmumps_seq, which Ipopt links) defines MPI_* stubs of its
  # own; the dynamic linker binds each symbol to the first library that has it, so libmpi
  # must come first in the program's list (MUMPS itself calls only the Fortran names,
  # mpi_*_, which libmpi does not define). cluster/mpi_collective.cpp checks it at start-up.
  # Link options precede every library on the link line.
  target_link_options(endocp PRIVATE LINKER:--no-as-needed ${MPI_C_LIBRARIES})
endif()

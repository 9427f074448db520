# One GoogleTest executable per file. A test under tests/<lib>/ links only endocp_<lib>,
# so each library is tested without the layers above it; tests/cli/ drives the endocp
# executable as a user would.
find_package(GTest REQUIRED)
include(GoogleTest)

# A test's timeout catches hangs; it is not a speed check. Sanitized code runs several
# times slower (NativeSolver.RandomInstancesMatchIpopt took over 600 s under ASan on a
# loaded 2-core machine), so sanitizer builds allow three times as long.
if(ENDOCP_SANITIZE STREQUAL "")
  set(ENDOCP_TEST_TIMEOUT 600)
else()
  set(ENDOCP_TEST_TIMEOUT 1800)
endif()

function(endocp_add_tests folder library)
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${folder}/test_*.cpp)
  foreach(src ${sources})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE ${library} GTest::gtest GTest::gtest_main GTest::gmock)
    target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR})
    # The test programs themselves at -O1 (the libraries they test keep the build's level):
    # their code is assertions and set-up, and they compile in half to three quarters of the
    # time (test_checksum.cpp 7.5 s at -O1, 14.6 s at -O3; 11.9 s and 19.8 s under ASan at
    # -O1 -g1 and -O2 -g). Tests that compare the library's floating-point results bit for
    # bit with a reference they compute themselves keep the build's level: -O2 and above
    # contract a * b + c into a fused multiply-add, -O1 does not.
    if(NOT name IN_LIST ENDOCP_BIT_EXACT_TESTS)
      target_compile_options(${name} PRIVATE -O1)
    endif()
    target_compile_definitions(${name} PRIVATE
      ENDOCP_BINARY="$<TARGET_FILE:endocp>"
      ENDOCP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
    if(NOT ENDOCP_SANITIZE STREQUAL "")
      target_compile_definitions(${name} PRIVATE ENDOCP_TEST_SANITIZED=1)  # tests/test_sizes.h
    endif()
    set(serial FALSE)
    if(name IN_LIST ENDOCP_SERIAL_TESTS AND ENDOCP_SANITIZE STREQUAL "")
      set(serial TRUE)
    endif()
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 120 PROPERTIES TIMEOUT ${ENDOCP_TEST_TIMEOUT}
                         RUN_SERIAL ${serial})
  endforeach()
endfunction()

# Programs whose tests recompute the library's arithmetic and compare bit for bit.
set(ENDOCP_BIT_EXACT_TESTS test_adaptive_conformal test_aci_episode test_episode)

# Programs whose tests kill processes or measure a whole machine's worth of work: ctest
# runs each of their tests alone (RUN_SERIAL), so a parallel neighbour cannot skew them.
# Their checks wait for what the program prints (up to minutes), never for a time, so
# sanitizer builds, which look for memory and thread errors and measure nothing, run them
# beside the others: alone they left a core idle for a third of the ASan stage.
set(ENDOCP_SERIAL_TESTS test_crash_safety test_memory test_mpi)

endocp_add_tests(common endocp_common)
endocp_add_tests(calibration endocp_calibration)
endocp_add_tests(predictors endocp_predictors)
endocp_add_tests(solvers endocp_solvers)

# The native core compiled a second time under Eigen's malloc guard, for the no-allocation
# test in test_native_solver.cpp (docs/native_solver.md, "No heap allocation"). The guard
# header is force-included, so these files see the same EIGEN_RUNTIME_NO_MALLOC and
# eigen_assert as the test, and native_core.h puts them in their own inline namespace.
add_library(endocp_native_nomalloc STATIC
  ${ENDOCP_NATIVE_CORE_SOURCES}
  ${CMAKE_CURRENT_SOURCE_DIR}/solvers/eigen_malloc_guard.cpp)
target_compile_options(endocp_native_nomalloc PRIVATE
  -include ${CMAKE_CURRENT_SOURCE_DIR}/solvers/eigen_malloc_guard.h)
target_link_libraries(endocp_native_nomalloc PUBLIC endocp_solvers)
target_link_libraries(test_native_solver PRIVATE endocp_native_nomalloc)
endocp_add_tests(engine endocp_engine)
endocp_add_tests(cli endocp_engine)

# mpirun for tests/cli/test_mpi.cpp ("" without MPI: the tests skip, saying so).
set(endocp_mpirun "")
if(ENDOCP_HAVE_MPI AND MPIEXEC_EXECUTABLE)
  set(endocp_mpirun "${MPIEXEC_EXECUTABLE}")
endif()
target_compile_definitions(test_mpi PRIVATE ENDOCP_MPIRUN="${endocp_mpirun}")

# Tests that build or inspect files with the raw HDF5 C API.
foreach(t test_h5_output test_chunk_filters test_protocol test_hostile_inputs test_cli
          test_config_roundtrip test_write_failure test_checksum test_crash_safety
          test_hdf5_write_driver test_provenance)
  target_link_libraries(${t} PRIVATE hdf5::hdf5)
endforeach()

# The --json documents, parsed as a script would (tools/endocp/output_mode.h).
find_package(nlohmann_json 3.11 REQUIRED)
target_link_libraries(test_json_output PRIVATE nlohmann_json::nlohmann_json hdf5::hdf5)
target_link_libraries(test_plot PRIVATE nlohmann_json::nlohmann_json)
target_link_libraries(test_newcomer PRIVATE nlohmann_json::nlohmann_json)

# The corruption sweep (tests/corruption/corruption_sweep.cpp): every metadata byte of a
# small file flipped in turn, through verify and a reader. The suite runs it on a sample of
# the bytes; scripts/corruption_sweep.sh runs every byte (docs/fuzzing.md, "Metadata
# corruption").
add_executable(corruption_sweep corruption/corruption_sweep.cpp)
target_link_libraries(corruption_sweep PRIVATE endocp_engine hdf5::hdf5 hdf5::hdf5_hl)
target_include_directories(corruption_sweep PRIVATE ${PROJECT_SOURCE_DIR})
# A sample of the metadata bytes (a prime stride, so each structure is hit at several
# offsets): about 550 cases of the set file, 300 of the model file (the full sweep is
# docs/fuzzing.md's); sanitizer builds take a quarter of them.
if(ENDOCP_SANITIZE STREQUAL "")
  set(endocp_sweep_stride_set 151)
  set(endocp_sweep_stride_model 61)
else()
  set(endocp_sweep_stride_set 601)
  set(endocp_sweep_stride_model 241)
endif()
foreach(kind set model)
  add_test(NAME Corruption.MetadataSweepOfA_${kind}_file
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/corruption/sweep_test.sh $<TARGET_FILE:endocp>
            $<TARGET_FILE:corruption_sweep> ${CMAKE_CURRENT_BINARY_DIR}/corruption_${kind}
            ${kind} ${endocp_sweep_stride_${kind}})
  set_tests_properties(Corruption.MetadataSweepOfA_${kind}_file PROPERTIES TIMEOUT ${ENDOCP_TEST_TIMEOUT})
endforeach()

# Fuzz targets and the seed corpus they replay as tests (docs/fuzzing.md).
add_subdirectory(fuzz)

# The installed package as a user's project sees it: `cmake --install` into a temporary
# prefix, then a tiny outside project (tests/downstream/) finds endocp, links
# endocp::calibration and checks a quantile; also the pkg-config file, the man pages and
# the installed files (tests/downstream/run.cmake).
find_program(ENDOCP_PKG_CONFIG pkg-config)
set(endocp_man_commands "")
if(ENDOCP_HELP2MAN)
  string(JOIN "," endocp_man_commands ${ENDOCP_MAN_COMMANDS})
endif()
add_test(NAME Downstream.FindPackageLinksCalibration
  COMMAND ${CMAKE_COMMAND}
          -DBUILD_DIR=${PROJECT_BINARY_DIR}
          -DSOURCE=${CMAKE_CURRENT_SOURCE_DIR}/downstream
          -DWORK=${CMAKE_CURRENT_BINARY_DIR}/downstream
          -DCXX=${CMAKE_CXX_COMPILER}
          -DLAUNCHER=${CMAKE_CXX_COMPILER_LAUNCHER}
          -DPKG_CONFIG=${ENDOCP_PKG_CONFIG}
          -DLIBDIR=${CMAKE_INSTALL_LIBDIR}
          -DMANDIR=${CMAKE_INSTALL_MANDIR}
          "-DMAN_COMMANDS=${endocp_man_commands}"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/downstream/run.cmake)
set_tests_properties(Downstream.FindPackageLinksCalibration PROPERTIES TIMEOUT 300)

# The bash completion script parses and completes subcommands and options.
add_test(NAME Completion.ParsesAndCompletesSubcommandsAndOptions
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/completion/test_completion.sh
          ${PROJECT_SOURCE_DIR}/tools/completion/endocp.bash $<TARGET_FILE:endocp>)

# The report tool's lookup functions live in the CLI library.
target_link_libraries(test_report_tool PRIVATE endocp_cli)

# The self-describing HDF5 files as xarray (h5netcdf) and h5py read them
# (docs/file_format.md, "Self-description"). Debian's interpreter sees python3-xarray and
# python3-h5netcdf; the script exits 77, a skip, without them.
find_program(ENDOCP_TEST_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT ENDOCP_TEST_PYTHON)
  find_program(ENDOCP_TEST_PYTHON NAMES python3)
endif()
add_test(NAME Python.SelfDescribingFilesOpenInXarray
  COMMAND ${ENDOCP_TEST_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/python/test_self_describing.py
          $<TARGET_FILE:endocp> ${CMAKE_CURRENT_BINARY_DIR}/python_self_describing)
set_tests_properties(Python.SelfDescribingFilesOpenInXarray PROPERTIES
  TIMEOUT 300 SKIP_RETURN_CODE 77)

# The report tool's gamma-study and Fig. 2 case figures, against a brute-force case scan.
add_test(NAME Python.ReportGammaStudyAndCaseFigures
  COMMAND ${ENDOCP_TEST_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/python/test_report_figures.py
          $<TARGET_FILE:endocp> ${PROJECT_SOURCE_DIR} ${CMAKE_CURRENT_BINARY_DIR}/python_report_figures)
set_tests_properties(Python.ReportGammaStudyAndCaseFigures PROPERTIES
  TIMEOUT 300 SKIP_RETURN_CODE 77)

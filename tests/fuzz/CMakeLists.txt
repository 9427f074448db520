# Fuzzing every file endocp reads (docs/fuzzing.md). Three targets, each one
# LLVMFuzzerTestOneInput in fuzz_<target>.cpp:
#   episode_set  HDF5 episode sets (EpisodeSetReader, H5TrajectorySource, CalibrateFromFile,
#                ReadRunProvenance)
#   model_file   LSTM model files (LoadLstmModel(path), LoadLstmModel(path, group))
#   config       TOML config files through the endocp command-line parser (toml++)
#
# Any compiler: fuzz_corpus_<target> = the target + corpus_runner.cpp's main(), run on
# corpus/<target>/ as the ctest `fuzz_corpus.<target>`.
# Clang with -DENDOCP_FUZZ=ON: also fuzz_<target>, the libFuzzer binary (ASan + UBSan),
# linked against instrumented copies of the libraries it reads with, and the ctest
# `fuzz_libfuzzer.<target>` that replays the corpus through it.
option(ENDOCP_FUZZ "Build the libFuzzer targets (clang only)" OFF)

set(endocp_fuzz_targets episode_set model_file config)
set(endocp_fuzz_corpus ${CMAKE_CURRENT_SOURCE_DIR}/corpus)

# Per-target libraries. config drives the real command-line parser: endocp_cli is the
# endocp program without main.cpp (tools/CMakeLists.txt), so no command runs.
set(endocp_fuzz_libs_episode_set endocp_engine)
set(endocp_fuzz_libs_model_file endocp_predictors)
set(endocp_fuzz_libs_config endocp_cli)

foreach(t ${endocp_fuzz_targets})
  add_executable(fuzz_corpus_${t} corpus_runner.cpp fuzz_${t}.cpp)
  target_include_directories(fuzz_corpus_${t} PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_libraries(fuzz_corpus_${t} PRIVATE ${endocp_fuzz_libs_${t}} hdf5::hdf5)
  add_test(NAME fuzz_corpus.${t}
           COMMAND fuzz_corpus_${t} ${endocp_fuzz_corpus}/${t})
  set_tests_properties(fuzz_corpus.${t} PROPERTIES TIMEOUT 120)
endforeach()

# The seed-corpus generator (run by hand: docs/fuzzing.md); not part of `all`.
add_executable(fuzz_make_corpus EXCLUDE_FROM_ALL make_corpus.cpp)
target_include_directories(fuzz_make_corpus PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(fuzz_make_corpus PRIVATE endocp_engine hdf5::hdf5)
target_compile_definitions(fuzz_make_corpus PRIVATE ENDOCP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

if(ENDOCP_FUZZ AND NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(WARNING "ENDOCP_FUZZ=ON needs clang (libFuzzer); configure with CC=clang CXX=clang++. "
                  "Only the corpus runners are built.")
elseif(ENDOCP_FUZZ)
  set(endocp_fuzz_instrument -fsanitize=fuzzer-no-link,address,undefined
      -fno-sanitize-recover=undefined -fno-omit-frame-pointer -g)

  # An instrumented copy of library `lib`, named `lib`_fuzz: the same sources, include
  # directories, definitions and options, linked to the _fuzz copies of the libraries in
  # endocp_fuzz_copies. The normal libraries stay uninstrumented for the rest of the build.
  # Copied: the libraries that read files (predictors: model files; engine: episode sets;
  # the CLI). calibration and solvers only compute and are linked as they are (calibration's
  # Boost::headers target is local to its directory and could not be linked from here).
  set(endocp_fuzz_copies endocp_predictors endocp_engine endocp_cli)
  # toml++ is a shared library in Debian, built without coverage; the config target reads
  # configs with its header-only form instead (the same 3.3 sources), compiled into the
  # instrumented endocp_cli_fuzz, so that libFuzzer sees the parser's branches.
  get_target_property(endocp_toml_includes tomlplusplus::tomlplusplus INTERFACE_INCLUDE_DIRECTORIES)
  add_library(endocp_toml_instrumented INTERFACE)
  target_include_directories(endocp_toml_instrumented INTERFACE ${endocp_toml_includes})
  target_compile_definitions(endocp_toml_instrumented INTERFACE TOML_HEADER_ONLY=1)
  function(endocp_fuzz_copy lib)
    get_target_property(sources ${lib} SOURCES)
    get_target_property(dir ${lib} SOURCE_DIR)
    set(abs "")
    foreach(s ${sources})
      if(IS_ABSOLUTE ${s})
        list(APPEND abs ${s})
      else()
        list(APPEND abs ${dir}/${s})
      endif()
    endforeach()
    add_library(${lib}_fuzz STATIC EXCLUDE_FROM_ALL ${abs})
    foreach(prop INCLUDE_DIRECTORIES COMPILE_DEFINITIONS COMPILE_OPTIONS
                 INTERFACE_INCLUDE_DIRECTORIES INTERFACE_COMPILE_DEFINITIONS)
      get_target_property(value ${lib} ${prop})
      if(value)
        set_property(TARGET ${lib}_fuzz PROPERTY ${prop} ${value})
      endif()
    endforeach()
    get_target_property(links ${lib} LINK_LIBRARIES)
    set(mapped "")
    foreach(l ${links})
      if(l IN_LIST endocp_fuzz_copies)
        list(APPEND mapped ${l}_fuzz)
      elseif(l STREQUAL "tomlplusplus::tomlplusplus")
        list(APPEND mapped endocp_toml_instrumented)
      else()
        list(APPEND mapped ${l})
      endif()
    endforeach()
    target_link_libraries(${lib}_fuzz PUBLIC ${mapped})
    target_compile_options(${lib}_fuzz PRIVATE ${endocp_fuzz_instrument})
  endfunction()
  foreach(lib ${endocp_fuzz_copies})
    endocp_fuzz_copy(${lib})
  endforeach()

  foreach(t ${endocp_fuzz_targets})
    set(libs "")
    foreach(l ${endocp_fuzz_libs_${t}})
      list(APPEND libs ${l}_fuzz)
    endforeach()
    add_executable(fuzz_${t} fuzz_${t}.cpp)
    target_include_directories(fuzz_${t} PRIVATE ${PROJECT_SOURCE_DIR})
    target_compile_options(fuzz_${t} PRIVATE ${endocp_fuzz_instrument})
    target_link_libraries(fuzz_${t} PRIVATE ${libs} hdf5::hdf5)
    target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer,address,undefined)
    add_test(NAME fuzz_libfuzzer.${t}
             COMMAND fuzz_${t} -runs=0 -rss_limit_mb=2048 -timeout=20 ${endocp_fuzz_corpus}/${t})
    set_tests_properties(fuzz_libfuzzer.${t} PROPERTIES TIMEOUT 300
      ENVIRONMENT "LSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/lsan.supp")
  endforeach()
endif()

# `cmake --install build --prefix P` (README, "Installing"): the endocp program, the report
# tool under share/endocp, the configs and docs, the man pages and bash completion, and
# the libraries with their headers as a CMake package (endocp::<library>) and a pkg-config
# file. Paths come from GNUInstallDirs, relative to the prefix, so any --prefix works.
# The Python module's rule is in python/CMakeLists.txt, beside its target (component python).
include(CMakePackageConfigHelpers)

set(endocp_libraries common calibration predictors solvers engine)
set(endocp_include_root ${CMAKE_INSTALL_INCLUDEDIR}/endocp)  # #include "calibration/conformal.h"

# What a consumer of the installed static libraries must compile and link with besides
# their dependencies: the ISA level (Eigen's fixed-size types change alignment with it)
# and the sanitizer runtime of a sanitizer build.
set(endocp_consumer_compile_options "")
if(NOT ENDOCP_ISA STREQUAL "none")
  list(APPEND endocp_consumer_compile_options -march=${ENDOCP_ISA})
endif()
set(endocp_consumer_link_options "")
if(ENDOCP_SANITIZE STREQUAL "address")
  list(APPEND endocp_consumer_link_options -fsanitize=address,undefined)
elseif(ENDOCP_SANITIZE STREQUAL "thread")
  list(APPEND endocp_consumer_link_options -fsanitize=thread)
endif()

foreach(lib ${endocp_libraries})
  set_target_properties(endocp_${lib} PROPERTIES EXPORT_NAME ${lib})
  target_include_directories(endocp_${lib} INTERFACE $<INSTALL_INTERFACE:${endocp_include_root}>)
  install(DIRECTORY ${PROJECT_SOURCE_DIR}/${lib}/ DESTINATION ${endocp_include_root}/${lib}
          FILES_MATCHING PATTERN "*.h")
endforeach()
target_compile_features(endocp_common INTERFACE cxx_std_17)
target_compile_options(endocp_common INTERFACE
  "$<INSTALL_INTERFACE:${endocp_consumer_compile_options}>")
target_link_options(endocp_common INTERFACE "$<INSTALL_INTERFACE:${endocp_consumer_link_options}>")

list(TRANSFORM endocp_libraries PREPEND endocp_ OUTPUT_VARIABLE endocp_library_targets)
install(TARGETS endocp ${endocp_library_targets} EXPORT endocpTargets
        RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR}
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})

set(endocp_cmake_dir ${CMAKE_INSTALL_LIBDIR}/cmake/endocp)
install(EXPORT endocpTargets NAMESPACE endocp:: DESTINATION ${endocp_cmake_dir})
configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/endocpConfig.cmake.in
  ${PROJECT_BINARY_DIR}/endocpConfig.cmake INSTALL_DESTINATION ${endocp_cmake_dir})
write_basic_package_version_file(${PROJECT_BINARY_DIR}/endocpConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/endocpConfig.cmake ${PROJECT_BINARY_DIR}/endocpConfigVersion.cmake
        DESTINATION ${endocp_cmake_dir})

# pkg-config: relocatable (the prefix is found from the .pc file's own directory).
file(RELATIVE_PATH ENDOCP_PC_TO_PREFIX ${CMAKE_INSTALL_FULL_LIBDIR}/pkgconfig ${CMAKE_INSTALL_PREFIX})
string(REGEX REPLACE "/$" "" ENDOCP_PC_TO_PREFIX "${ENDOCP_PC_TO_PREFIX}")
string(JOIN " " ENDOCP_PC_CFLAGS ${endocp_consumer_compile_options})
string(JOIN " " ENDOCP_PC_LIBS ${endocp_consumer_link_options})
configure_file(${PROJECT_SOURCE_DIR}/cmake/endocp.pc.in ${PROJECT_BINARY_DIR}/endocp.pc @ONLY)
install(FILES ${PROJECT_BINARY_DIR}/endocp.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)

# Data beside the program: the report tool (found relative to the binary,
# tools/endocp/report_tool.h), the configs, the docs.
install(PROGRAMS ${PROJECT_SOURCE_DIR}/tools/report/endocp_report.py
                 ${PROJECT_SOURCE_DIR}/tools/report/endocp_plot.py
        DESTINATION ${CMAKE_INSTALL_DATADIR}/endocp/report)
install(FILES ${PROJECT_SOURCE_DIR}/tools/report/make_synthetic_run.py
        DESTINATION ${CMAKE_INSTALL_DATADIR}/endocp/report)
install(DIRECTORY ${PROJECT_SOURCE_DIR}/configs/ DESTINATION ${CMAKE_INSTALL_DATADIR}/endocp/configs
        FILES_MATCHING PATTERN "*.toml")
install(FILES ${PROJECT_SOURCE_DIR}/README.md DESTINATION ${CMAKE_INSTALL_DOCDIR})
# The docs with the figures they show (docs/figures/*.png: reproduction.md's images).
install(DIRECTORY ${PROJECT_SOURCE_DIR}/docs/ DESTINATION ${CMAKE_INSTALL_DOCDIR}
        FILES_MATCHING PATTERN "*.md" PATTERN "*.png")

# Bash completion: the script asks the program for its subcommands and options, so it
# stays true as they change. bash-completion loads it from this directory of any prefix
# on XDG_DATA_DIRS (/usr/local/share and /usr/share by default).
install(FILES ${PROJECT_SOURCE_DIR}/tools/completion/endocp.bash
        DESTINATION ${CMAKE_INSTALL_DATADIR}/bash-completion/completions RENAME endocp)

# Man pages generated from --help by help2man at build time: endocp(1) and one page per
# subcommand, endocp-<command>(1), each from that command's --help (the page's title and
# version line given, as help2man would name it "endocp" after --version's first line). Without
# help2man the build says so once and installs no man page.
set(ENDOCP_MAN_COMMANDS simulate train bench calibrate reproduce verify merge plot)
find_program(ENDOCP_HELP2MAN help2man)
if(ENDOCP_HELP2MAN)
  set(man_dir ${PROJECT_BINARY_DIR}/man)
  set(pages "")
  foreach(command "" ${ENDOCP_MAN_COMMANDS})
    if(command STREQUAL "")
      set(name endocp)
      set(program $<TARGET_FILE:endocp>)
      set(summary "safe multi-agent planning under endogenous distribution shift")
      set(version_option "")  # the first line of --version, "endocp <version>", names it
    else()
      set(name endocp-${command})
      # help2man runs `<program> --help`; a wrapper named endocp-<command> runs the command.
      set(program ${man_dir}/bin/${name})
      file(GENERATE OUTPUT ${program}
           CONTENT "#!/bin/sh\nexec '$<TARGET_FILE:endocp>' ${command} \"$@\"\n"
           FILE_PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE
                            WORLD_READ WORLD_EXECUTE)
      set(summary "the ${command} command of endocp")
      set(version_option "--version-string=endocp-${command} ${PROJECT_VERSION}")
    endif()
    add_custom_command(OUTPUT ${man_dir}/${name}.1
      COMMAND ${ENDOCP_HELP2MAN} --no-info --no-discard-stderr --section=1
              --name=${summary} ${version_option} --output=${man_dir}/${name}.1 ${program}
      DEPENDS endocp
      COMMENT "Generating the man page ${name}(1) with help2man"
      VERBATIM)
    list(APPEND pages ${man_dir}/${name}.1)
  endforeach()
  add_custom_target(endocp_man ALL DEPENDS ${pages})
  install(FILES ${pages} DESTINATION ${CMAKE_INSTALL_MANDIR}/man1)
else()
  message(STATUS "help2man not found: no man pages are built or installed "
                 "(apt-get install help2man, or scripts/install-deps.sh)")
endif()

# Test driver (cmake -P): install the build into WORK/prefix, then configure, build and run
# the downstream project against it, and check the pkg-config file and the installed files.
# In: BUILD_DIR, SOURCE (this folder), WORK, CXX, LAUNCHER and PKG_CONFIG (may be empty),
# LIBDIR, MANDIR (GNUInstallDirs), MAN_COMMANDS (the subcommands with a man page; empty
# without help2man).
function(run)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "failed (${rc}): ${ARGN}\n${out}")
  endif()
  set(last_output "${out}" PARENT_SCOPE)
endfunction()

file(REMOVE_RECURSE ${WORK})
set(prefix ${WORK}/prefix)
run(${CMAKE_COMMAND} --install ${BUILD_DIR} --prefix ${prefix})

foreach(f bin/endocp share/endocp/report/endocp_report.py share/endocp/report/endocp_plot.py
          share/endocp/configs/paper-2agent.toml
          share/doc/endocp/README.md share/doc/endocp/file_format.md
          share/doc/endocp/figures/q_icp_2agent.png
          share/bash-completion/completions/endocp include/endocp/calibration/conformal.h
          ${LIBDIR}/cmake/endocp/endocpConfig.cmake ${LIBDIR}/pkgconfig/endocp.pc)
  if(NOT EXISTS ${prefix}/${f})
    message(FATAL_ERROR "not installed: ${prefix}/${f}")
  endif()
endforeach()
# Every image an installed doc shows is installed beside it (reproduction.md's figures).
file(GLOB installed_docs ${prefix}/share/doc/endocp/*.md)
set(images 0)
foreach(doc ${installed_docs})
  file(READ ${doc} text)
  string(REGEX MATCHALL "figures/[A-Za-z0-9_.-]+[.]png" links "${text}")
  foreach(image ${links})
    math(EXPR images "${images} + 1")
    if(NOT EXISTS ${prefix}/share/doc/endocp/${image})
      message(FATAL_ERROR "${doc} shows ${image}, which is not installed")
    endif()
  endforeach()
endforeach()
if(images EQUAL 0)
  message(FATAL_ERROR "no installed doc shows a figure: the check above found nothing to check")
endif()
file(GLOB_RECURSE static_libs ${prefix}/${LIBDIR}/libendocp_*.a)
list(LENGTH static_libs n)
if(NOT n EQUAL 5)
  message(FATAL_ERROR "expected the 5 libraries under ${prefix}/${LIBDIR}, found: ${static_libs}")
endif()
# Man pages (help2man, at build time): endocp(1) and endocp-<command>(1), each with the
# command's options.
string(REPLACE "," ";" MAN_COMMANDS "${MAN_COMMANDS}")  # comma-separated
foreach(command ${MAN_COMMANDS})
  set(page ${prefix}/${MANDIR}/man1/endocp-${command}.1)
  if(NOT EXISTS ${page})
    message(FATAL_ERROR "no man page ${page}")
  endif()
  file(READ ${page} text)
  string(TOUPPER "endocp-${command}" title)
  if(NOT text MATCHES "\\.TH ${title} \"1\"" OR NOT text MATCHES "\\\\-\\\\-help")
    message(FATAL_ERROR "${page} is not a man page of endocp ${command}'s --help:\n${text}")
  endif()
endforeach()
if(MAN_COMMANDS AND NOT EXISTS ${prefix}/${MANDIR}/man1/endocp.1)
  message(FATAL_ERROR "no man page endocp.1")
endif()

run(${prefix}/bin/endocp simulate --version)
if(NOT last_output MATCHES "^endocp [0-9]")
  message(FATAL_ERROR "installed endocp simulate --version printed: ${last_output}")
endif()

set(launcher "")
if(LAUNCHER)
  set(launcher -DCMAKE_CXX_COMPILER_LAUNCHER=${LAUNCHER})
endif()
run(${CMAKE_COMMAND} -S ${SOURCE} -B ${WORK}/build -DCMAKE_PREFIX_PATH=${prefix}
    -DCMAKE_CXX_COMPILER=${CXX} ${launcher} -DCMAKE_BUILD_TYPE=Release)
run(${CMAKE_COMMAND} --build ${WORK}/build)
run(${WORK}/build/quantile)
message(STATUS "${last_output}")

# pkg-config: the relocatable file gives the installed include directory and libraries.
if(PKG_CONFIG)
  set(ENV{PKG_CONFIG_PATH} ${prefix}/${LIBDIR}/pkgconfig)
  run(${PKG_CONFIG} --cflags --libs endocp)
  file(REAL_PATH ${prefix} real_prefix)
  if(NOT last_output MATCHES "-I[^ ]*/include/endocp" OR NOT last_output MATCHES "-lendocp_calibration")
    message(FATAL_ERROR "pkg-config --cflags --libs endocp printed: ${last_output}")
  endif()
  string(REGEX MATCH "-I([^ ]*)/include/endocp" include_flag "${last_output}")
  file(REAL_PATH ${CMAKE_MATCH_1} pc_prefix)
  if(NOT pc_prefix STREQUAL real_prefix)
    message(FATAL_ERROR "pkg-config's prefix ${pc_prefix} is not the install prefix ${real_prefix}")
  endif()
endif()

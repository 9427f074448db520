# python: the endocp Python module (docs/python.md), built with pybind11 from the same
# libraries as the endocp program. simulate(), train() and reproduce() run the CLI's own
# commands (endocp_cli) in-process, their options set one by one, so every option, check
# and message is the program's.
#
# The interpreter is Python3_EXECUTABLE when given (-DPython3_EXECUTABLE=...); otherwise
# Debian's /usr/bin/python3, whose python3-numpy and python3-pytest the tests use, if it
# exists, and FindPython's choice if not.
if(NOT ENDOCP_SANITIZE STREQUAL "")
  # An instrumented module cannot be loaded by an uninstrumented interpreter (the sanitizer
  # runtime must come first in the process), so a sanitizer build has none.
  message(STATUS "endocp Python module: not built in a sanitizer build")
  return()
endif()
if(NOT DEFINED Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python3_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Python interpreter the endocp module is built for")
endif()
find_package(Python3 COMPONENTS Interpreter Development.Module)
if(Python3_FOUND)
  set(PYBIND11_FINDPYTHON ON)  # pybind11 uses the Python3 found above
  find_package(pybind11 2.10 CONFIG)
endif()
if(NOT Python3_FOUND OR NOT pybind11_FOUND)
  message(STATUS "endocp Python module: not built (needs python3-dev and pybind11-dev; "
                 "scripts/install-deps.sh installs them)")
  return()
endif()

# NO_EXTRAS: no link-time optimisation (the libraries it links are not LTO objects).
pybind11_add_module(endocp_python NO_EXTRAS module.cpp cli_runner.cpp)
set_target_properties(endocp_python PROPERTIES OUTPUT_NAME endocp)  # import endocp
target_include_directories(endocp_python PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(endocp_python PRIVATE ENDOCP_PYTHON_EXECUTABLE="${Python3_EXECUTABLE}")
target_link_libraries(endocp_python PRIVATE endocp_cli endocp_engine)
# Export only PyInit_endocp: the static libraries' symbols (endocp's, fmt's) stay inside,
# so they cannot clash with another extension module's in the same process.
target_link_options(endocp_python PRIVATE -Wl,--exclude-libs,ALL)

# Where `cmake --install` puts the module, relative to the prefix: lib/python3.X/
# site-packages (the posix_prefix scheme), or on Debian lib/python3.X/dist-packages, the
# directory its python3 reads under /usr/local (the default prefix). Another prefix needs
# PYTHONPATH=<prefix>/<this directory> (README, "The Python module").
if(NOT DEFINED ENDOCP_PYTHON_INSTALL_DIR)
  execute_process(
    COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/install_dir.py
    OUTPUT_VARIABLE endocp_python_platlib OUTPUT_STRIP_TRAILING_WHITESPACE
    RESULT_VARIABLE endocp_python_platlib_status)
  if(NOT endocp_python_platlib_status EQUAL 0 OR endocp_python_platlib STREQUAL "")
    set(endocp_python_platlib
        lib/python${Python3_VERSION_MAJOR}.${Python3_VERSION_MINOR}/site-packages)
  endif()
  set(ENDOCP_PYTHON_INSTALL_DIR ${endocp_python_platlib} CACHE STRING
      "Install directory of the endocp Python module, relative to the prefix")
endif()
install(TARGETS endocp_python LIBRARY DESTINATION ${ENDOCP_PYTHON_INSTALL_DIR} COMPONENT python)

if(ENDOCP_BUILD_TESTS)
  # The pytest suite, with the module's directory on PYTHONPATH, the endocp program for the
  # independent side of the comparisons, and the build tree for an install of the module
  # (test_install.py). Without pytest or numpy it reports itself skipped.
  add_test(NAME python_module
           COMMAND ${CMAKE_COMMAND} -E env
                   PYTHONPATH=$<TARGET_FILE_DIR:endocp_python>
                   ENDOCP_BINARY=$<TARGET_FILE:endocp>
                   ENDOCP_SOURCE_DIR=${PROJECT_SOURCE_DIR}
                   ENDOCP_BUILD_DIR=${PROJECT_BINARY_DIR}
                   ENDOCP_PYTHON_INSTALL_DIR=${ENDOCP_PYTHON_INSTALL_DIR}
                   ENDOCP_CMAKE=${CMAKE_COMMAND}
                   ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/tests/run_pytest.py
                   ${CMAKE_CURRENT_SOURCE_DIR}/tests)
  set_tests_properties(python_module PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 900)
endif()

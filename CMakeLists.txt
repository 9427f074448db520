cmake_minimum_required(VERSION 3.18)
project(endocp VERSION 0.1.0 LANGUAGES C CXX)

# Build type: Release unless asked otherwise. ENDOCP_SANITIZE=address|thread picks a
# sanitizer build (address means ASan + UBSan).
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(ENDOCP_SANITIZE "" CACHE STRING "Sanitizer build: empty, 'address' (ASan+UBSan) or 'thread'")
option(ENDOCP_BUILD_TESTS "Build the GoogleTest suite" ON)
option(ENDOCP_BUILD_BENCH "Build the Google Benchmark programs" ON)
option(ENDOCP_WERROR "Treat warnings as errors" OFF)
# MPI (cluster/): AUTO builds with it when CMake's FindMPI finds one (Open MPI from
# scripts/install-deps.sh), ON requires it, OFF builds without (a run under mpirun is then
# refused with a message). A run without mpirun never starts MPI either way.
set(ENDOCP_MPI "AUTO" CACHE STRING "Build with MPI: AUTO (default), ON or OFF")
set_property(CACHE ENDOCP_MPI PROPERTY STRINGS AUTO ON OFF)
option(ENDOCP_BUILD_PYTHON "Build the endocp Python module (python/; needs pybind11-dev and python3-dev)" ON)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
include(GNUInstallDirs)  # the install layout (README, "Installing")

add_compile_options(-Wall -Wextra)

# Instruction-set level. The default, x86-64-v3 (AVX2, FMA, BMI2: Intel Haswell 2013 and
# later, AMD Excavator / Zen and later), lets Eigen use 256-bit fused multiply-add; the
# binary refuses to start, with a message, on a CPU without them (common/cpu_check.h).
# 'x86-64' is the generic baseline (SSE2) for any 64-bit x86 CPU; 'native' tunes for the
# build machine; 'none' passes no -march. Results are deterministic for a given build (any
# thread count), but the level changes the rounding of fused operations, so builds of
# different levels give slightly different numbers.
set(ENDOCP_ISA "x86-64-v3" CACHE STRING "Instruction-set level: x86-64-v3 (default), x86-64-v2, x86-64, native or none")
set_property(CACHE ENDOCP_ISA PROPERTY STRINGS x86-64-v3 x86-64-v2 x86-64 native none)
if(ENDOCP_ISA MATCHES "^(x86-64|x86-64-v2|x86-64-v3|x86-64-v4|native)$")
  add_compile_options(-march=${ENDOCP_ISA})
elseif(NOT ENDOCP_ISA STREQUAL "none")
  message(FATAL_ERROR "ENDOCP_ISA must be x86-64-v3, x86-64-v2, x86-64, x86-64-v4, native or none, got '${ENDOCP_ISA}'")
endif()
if(ENDOCP_WERROR)
  add_compile_options(-Werror)
endif()
# Sanitizer builds keep line tables only (-g1): reports still carry file:line, and the
# build takes about 40 % less time than with full debug information (-g) once the test
# programs are also built at -O1 (tests/CMakeLists.txt).
if(NOT ENDOCP_SANITIZE STREQUAL "")
  add_compile_options(-g1)
endif()
if(ENDOCP_SANITIZE STREQUAL "address")
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
elseif(ENDOCP_SANITIZE STREQUAL "thread")
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer)
  add_link_options(-fsanitize=thread)
elseif(NOT ENDOCP_SANITIZE STREQUAL "")
  message(FATAL_ERROR "ENDOCP_SANITIZE must be empty, 'address' or 'thread', got '${ENDOCP_SANITIZE}'")
endif()

# Every dependency is a Debian 12 package (scripts/install-deps.sh); nothing is downloaded.
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(TBB REQUIRED)
find_package(fmt REQUIRED)
find_package(CLI11 REQUIRED)
find_package(tomlplusplus 3.3 REQUIRED)  # config files (tools/endocp/config_file.cpp)
find_package(HDF5 REQUIRED COMPONENTS C HL)  # HL: the dimension scales (H5DS) of engine/h5_schema.cpp
find_package(PkgConfig REQUIRED)
pkg_check_modules(IPOPT REQUIRED IMPORTED_TARGET ipopt)
# HDF5's deflate, done by the writer's workers (engine/chunk_filters.cpp) with libdeflate.
pkg_check_modules(LIBDEFLATE REQUIRED IMPORTED_TARGET libdeflate)
set(ENDOCP_HAVE_MPI OFF)
if(ENDOCP_MPI STREQUAL "ON")
  find_package(MPI REQUIRED COMPONENTS C)
  set(ENDOCP_HAVE_MPI ON)
elseif(ENDOCP_MPI STREQUAL "AUTO")
  find_package(MPI COMPONENTS C)
  set(ENDOCP_HAVE_MPI ${MPI_C_FOUND})
elseif(NOT ENDOCP_MPI STREQUAL "OFF")
  message(FATAL_ERROR "ENDOCP_MPI must be AUTO, ON or OFF, got '${ENDOCP_MPI}'")
endif()
message(STATUS "endocp: MPI ${ENDOCP_HAVE_MPI}")

# Provenance: the git commit is read at build time, not here (tools/CMakeLists.txt,
# cmake/write_build_info.cmake), so a rebuild after a commit records the new one.

# Library DAG: common <- (nothing); calibration, predictors, solvers <- common;
# engine <- solvers, predictors, calibration; cluster <- common; tools/tests/bench <- engine,
# cluster.
add_subdirectory(common)
add_subdirectory(calibration)
add_subdirectory(predictors)
add_subdirectory(solvers)
add_subdirectory(engine)
add_subdirectory(cluster)
add_subdirectory(tools)
include(cmake/install.cmake)  # install rules, the CMake package, pkg-config, man pages

if(ENDOCP_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(ENDOCP_BUILD_BENCH)
  add_subdirectory(bench)
endif()
# After enable_testing(): the module adds its pytest suite to ctest.
if(ENDOCP_BUILD_PYTHON)
  add_subdirectory(python)
endif()

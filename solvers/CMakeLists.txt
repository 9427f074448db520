# solvers: the MPC problem (dynamics, cost, constraints, derivatives) and its backends.
# Depends only on endocp_common. Ipopt headers appear only in ipopt_solver.cpp.

# The native core, one file per role (solvers/native_core.h). tests/CMakeLists.txt
# compiles the same files a second time under Eigen's malloc guard.
set(native_core_sources
  native_eval.cpp
  native_kkt.cpp
  native_riccati.cpp
  native_line_search.cpp
  native_start.cpp
  native_dual_cache.cpp
  native_solve.cpp
)
list(TRANSFORM native_core_sources PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/)
set(ENDOCP_NATIVE_CORE_SOURCES ${native_core_sources} PARENT_SCOPE)

add_library(endocp_solvers
  mpc_problem.cpp
  mpc_solver.cpp
  ipopt_solver.cpp
  native_solver.cpp
  ${native_core_sources}
)
target_include_directories(endocp_solvers PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>)
target_link_libraries(endocp_solvers PUBLIC endocp_common Eigen3::Eigen PRIVATE PkgConfig::IPOPT)
# glibc's vector math library: the native core's trigonometry, 4 stages per call, in
# builds whose ISA level has AVX2 (native_eval.cpp). Public: the library is static.
if(CMAKE_SYSTEM_NAME STREQUAL "Linux" AND CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  target_link_libraries(endocp_solvers PUBLIC mvec)
endif()

# solvers: the MPC problem (dynamics, cost, constraints, derivatives) and its backends.
# Depends only on endocp_common. Ipopt headers appear only in ipopt_solver.cpp.
add_library(endocp_solvers
  mpc_problem.cpp
  mpc_solver.cpp
  ipopt_solver.cpp
  native_solver.cpp
)
target_include_directories(endocp_solvers PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(endocp_solvers PUBLIC endocp_common Eigen3::Eigen PRIVATE PkgConfig::IPOPT)

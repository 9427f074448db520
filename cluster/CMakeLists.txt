# cluster: running one command over several processes (MPI ranks). launch.cpp starts MPI
# only when an MPI launcher started the process; the Collective it returns (common/
# collective.h) is all the other libraries see. Without MPI (ENDOCP_MPI=OFF, or none found)
# the library still builds, and a run under mpirun is refused.
add_library(endocp_cluster launch.cpp)
target_include_directories(endocp_cluster PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>)
target_link_libraries(endocp_cluster PUBLIC endocp_common PRIVATE fmt::fmt)
if(ENDOCP_HAVE_MPI)
  target_sources(endocp_cluster PRIVATE mpi_collective.cpp)
  target_link_libraries(endocp_cluster PRIVATE MPI::MPI_C)
  # The C API only: no deprecated C++ bindings (libmpi_cxx).
  target_compile_definitions(endocp_cluster PRIVATE ENDOCP_HAVE_MPI=1 OMPI_SKIP_MPICXX=1 MPICH_SKIP_MPICXX=1)
else()
  target_compile_definitions(endocp_cluster PRIVATE ENDOCP_HAVE_MPI=0)
endif()

#include "cluster/launch.h"

#include <cstdlib>
#include <stdexcept>

#include <fmt/format.h>

#if ENDOCP_HAVE_MPI
#include "cluster/mpi_collective.h"
#endif

namespace endocp {

LaunchEnvironment DetectLaunch() {
  // Open MPI, MPICH/Intel MPI (Hydra) and Slurm's PMI-1/2, PMIx (Open MPI 5, Slurm).
  for (const char* name : {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK"}) {
    const char* value = std::getenv(name);
    if (value == nullptr) continue;
    LaunchEnvironment env;
    env.variable = name;
    if (name[3] != 'X') env.size = std::atoi(value);  // PMIX_RANK gives no size
    return env;
  }
  return {};
}

std::unique_ptr<Collective> StartProcesses(int* argc, char*** argv) {
  const LaunchEnvironment env = DetectLaunch();
  if (env.variable.empty() || env.size == 1) return std::make_unique<SerialCollective>();
#if ENDOCP_HAVE_MPI
  return StartMpi(argc, argv);
#else
  (void)argc;
  (void)argv;
  throw std::runtime_error(fmt::format(
      "started by an MPI launcher ({} is set) but this endocp was built without MPI "
      "(ENDOCP_MPI=OFF, or no MPI was found at configure time): every process would run the "
      "whole job; rebuild with MPI (scripts/install-deps.sh installs Open MPI), or run without "
      "mpirun",
      env.variable));
#endif
}

void AbortProcesses(const Collective& processes, int code) {
#if ENDOCP_HAVE_MPI
  if (processes.distributed()) AbortMpi(code);
#else
  (void)processes;
#endif
  std::_Exit(code);
}

}  // namespace endocp

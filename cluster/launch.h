// Start-up of a run's processes. Under mpirun (or srun) the launcher sets environment
// variables before the program starts; StartProcesses reads them first and calls MPI_Init
// only when they are there, so a run without mpirun never touches MPI and costs nothing more.
#pragma once

#include <memory>
#include <string>

#include "common/collective.h"

namespace endocp {

// The launcher variable that says this process was started by an MPI launcher, and the
// run's size it gives (0 when it gives none), or an empty name when no launcher started it.
struct LaunchEnvironment {
  std::string variable;  // e.g. "OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK"
  int size = 0;
};
LaunchEnvironment DetectLaunch();

// The processes of this run: SerialCollective when no launcher started the process (or it
// started one process), else the MPI world (MPI_Init_thread, FUNNELED: only the main thread
// communicates), finalized when the object is destroyed. Throws std::runtime_error when a
// launcher started several processes and this build has no MPI (ENDOCP_MPI=OFF), so that
// R independent copies never write the same output.
std::unique_ptr<Collective> StartProcesses(int* argc, char*** argv);

// Ends every process of the run with `code` (MPI_Abort when distributed; std::_Exit else).
// For a failure on one process that the others, waiting in a collective, cannot see.
[[noreturn]] void AbortProcesses(const Collective& processes, int code);

}  // namespace endocp

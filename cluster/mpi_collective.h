// Collective over MPI_COMM_WORLD (cluster/launch.h starts it). Only the thread that started
// MPI calls these (MPI_THREAD_FUNNELED); the TBB workers never communicate.
#pragma once

#include <memory>

#include "common/collective.h"

namespace endocp {

// MPI_Init_thread (FUNNELED) and the world communicator; MPI_Finalize on destruction.
// Throws std::runtime_error if MPI cannot start or gives less than FUNNELED.
std::unique_ptr<Collective> StartMpi(int* argc, char*** argv);
[[noreturn]] void AbortMpi(int code);

}  // namespace endocp

#include "cluster/mpi_collective.h"

#include <dlfcn.h>
#include <unistd.h>

#include <climits>
#include <stdexcept>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <mpi.h>

namespace endocp {
namespace {

void Check(int rc, const char* what) {
  if (rc == MPI_SUCCESS) return;
  char text[MPI_MAX_ERROR_STRING];
  int len = 0;
  MPI_Error_string(rc, text, &len);
  throw std::runtime_error(fmt::format("MPI: {} failed: {}", what, std::string(text, len)));
}

class MpiCollective final : public Collective {
 public:
  MpiCollective() {
    Check(MPI_Comm_rank(MPI_COMM_WORLD, &rank_), "MPI_Comm_rank");
    Check(MPI_Comm_size(MPI_COMM_WORLD, &size_), "MPI_Comm_size");
    char host[256] = {};
    gethostname(host, sizeof host - 1);
    describe_ = fmt::format("rank {} of {} on {}", rank_, size_, host);
  }
  ~MpiCollective() override { MPI_Finalize(); }

  int rank() const override { return rank_; }
  int size() const override { return size_; }

  void AllGather(void* data, const std::vector<int64_t>& offsets) override {
    ++operations_;
    if (offsets.size() != static_cast<size_t>(size_) + 1)
      throw std::invalid_argument("Collective::AllGather: size() + 1 offsets needed");
    counts_.resize(size_);
    displs_.resize(size_);
    for (int r = 0; r < size_; ++r) {
      const int64_t n = offsets[r + 1] - offsets[r];
      if (n < 0 || offsets[r + 1] > INT_MAX)
        throw std::invalid_argument("Collective::AllGather: parts above 2 GiB are not supported");
      counts_[r] = static_cast<int>(n);
      displs_[r] = static_cast<int>(offsets[r]);
    }
    Check(MPI_Allgatherv(MPI_IN_PLACE, 0, MPI_DATATYPE_NULL, data, counts_.data(), displs_.data(),
                         MPI_BYTE, MPI_COMM_WORLD),
          "MPI_Allgatherv");
  }

  void Broadcast(std::string& bytes, int root) override {
    ++operations_;
    long long n = static_cast<long long>(bytes.size());
    Check(MPI_Bcast(&n, 1, MPI_LONG_LONG, root, MPI_COMM_WORLD), "MPI_Bcast");
    if (n > INT_MAX) throw std::invalid_argument("Collective::Broadcast: above 2 GiB");
    bytes.resize(static_cast<size_t>(n));
    if (n > 0)
      Check(MPI_Bcast(bytes.data(), static_cast<int>(n), MPI_BYTE, root, MPI_COMM_WORLD),
            "MPI_Bcast");
  }

  bool AnyOf(bool flag) override {
    ++operations_;
    int in = flag ? 1 : 0, out = 0;
    Check(MPI_Allreduce(&in, &out, 1, MPI_INT, MPI_LOR, MPI_COMM_WORLD), "MPI_Allreduce");
    return out != 0;
  }

  std::string Describe() const override { return describe_; }
  int64_t operations() const override { return operations_; }

 private:
  int rank_ = 0, size_ = 1;
  std::string describe_;
  std::vector<int> counts_, displs_;
  int64_t operations_ = 0;
};


// The library the program's MPI_Comm_rank is bound to: the MPI library, unless a library
// with MPI stubs of its own (MUMPS's sequential build, which Ipopt links) comes first in the
// program's list of libraries, which would make every rank rank 0 of a world of its own.
void CheckMpiBinding() {
  Dl_info ours{}, world{};
  const auto rank_fn = &MPI_Comm_rank;
  const auto init_fn = &MPI_Init_thread;
  if (dladdr(reinterpret_cast<void*>(rank_fn), &ours) == 0 ||
      dladdr(reinterpret_cast<void*>(init_fn), &world) == 0)
    return;  // nothing known: the ranks' own check (distinct ranks) remains
  if (ours.dli_fname != nullptr && world.dli_fname != nullptr &&
      std::string(ours.dli_fname) != world.dli_fname)
    throw std::runtime_error(fmt::format(
        "MPI: MPI_Comm_rank is bound to {} instead of the MPI library {} (a library with MPI "
        "stubs, such as MUMPS's sequential build, comes first in the link order: link the "
        "MPI library first)",
        ours.dli_fname, world.dli_fname));
}

}  // namespace

std::unique_ptr<Collective> StartMpi(int* argc, char*** argv) {
  CheckMpiBinding();
  int provided = 0;
  Check(MPI_Init_thread(argc, argv, MPI_THREAD_FUNNELED, &provided), "MPI_Init_thread");
  if (provided < MPI_THREAD_FUNNELED) {
    MPI_Finalize();
    throw std::runtime_error("MPI: the library does not support MPI_THREAD_FUNNELED");
  }
  // Errors come back as codes (Check turns them into exceptions) instead of aborting.
  MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN);
  return std::make_unique<MpiCollective>();
}

void AbortMpi(int code) {
  MPI_Abort(MPI_COMM_WORLD, code);
  std::_Exit(code);  // MPI_Abort does not return; this keeps [[noreturn]] true
}

}  // namespace endocp

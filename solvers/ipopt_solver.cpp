// Ipopt backend of MpcSolver. The TNLP below is a thin adapter: every number it hands
// to Ipopt comes from the flat NLP view of MpcProblem, so the problem is defined once
// and the backend only moves vectors around.
//
// Ipopt headers appear only in this file (the library links Ipopt privately).

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <cmath>
#include <exception>
#include <memory>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <string>

#include <IpIpoptApplication.hpp>
#include <IpSolveStatistics.hpp>
#include <IpTNLP.hpp>
#include <IpoptConfig.h>

#include "common/stopwatch.h"
#include "solvers/mpc_solver.h"

namespace endocp {
namespace {

// Ipopt 3.11.9 drives MUMPS 5.5.1 (libdmumps_seq), which keeps a process-global table
// of solver instances with no lock; Ipopt itself only gained a lock around MUMPS in
// 3.14. Measured on this machine: two threads, each with its own IpoptApplication,
// abort ("PB allocation in DMUMPS_LOAD_INIT") or segfault within seconds in MUMPS.
// MUMPS instances are created when an application is built/initialised and on every
// OptimizeTNLP, and released when the algorithm or the application is destroyed, so all
// of these run under this one process-wide mutex. The price is that solves never
// overlap: the backend does not scale across threads (see docs/solvers.md).
std::mutex& IpoptMutex() {
  static std::mutex mutex;
  return mutex;
}

// Threads inside the locked region now, the most seen at once and the entries since the
// last ResetIpoptLockStatistics(): an always-on check (two relaxed atomics per solve)
// that the lock really serialises every MUMPS call (tests/solvers/test_ipopt_solver.cpp).
std::atomic<int> g_inside{0};
std::atomic<int> g_max_inside{0};
std::atomic<int64_t> g_entries{0};

// The locked region: holds IpoptMutex() and counts itself in the statistics above.
class IpoptRegion {
 public:
  IpoptRegion() : lock_(IpoptMutex()) {
    const int now = g_inside.fetch_add(1, std::memory_order_relaxed) + 1;
    int seen = g_max_inside.load(std::memory_order_relaxed);
    while (now > seen && !g_max_inside.compare_exchange_weak(seen, now, std::memory_order_relaxed)) {
    }
    g_entries.fetch_add(1, std::memory_order_relaxed);
  }
  ~IpoptRegion() { g_inside.fetch_sub(1, std::memory_order_relaxed); }
  IpoptRegion(const IpoptRegion&) = delete;
  IpoptRegion& operator=(const IpoptRegion&) = delete;

 private:
  std::lock_guard<std::mutex> lock_;
};

// Maps Ipopt's vectors onto the MpcProblem flat view for one solve at a time. Bind()
// points it at the data of the next solve; nothing here owns problem data.
class MpcTnlp : public Ipopt::TNLP {
 public:
  void Bind(const MpcProblem* problem, const MpcParameters* params, const MpcPlan* start,
            MpcPlan* result) {
    problem_ = problem;
    params_ = params;
    start_ = start;
    result_ = result;
    finalized_ = false;
  }
  void Unbind() { Bind(nullptr, nullptr, nullptr, nullptr); }
  // True once Ipopt handed back a final point for the bound solve.
  bool finalized() const { return finalized_; }

  bool get_nlp_info(Ipopt::Index& n, Ipopt::Index& m, Ipopt::Index& nnz_jac_g,
                    Ipopt::Index& nnz_h_lag, IndexStyleEnum& index_style) override {
    const int obstacles = params_->num_obstacles;
    n = problem_->NumVariables(obstacles);
    m = problem_->NumConstraints(obstacles);
    nnz_jac_g = problem_->NumJacobianNonzeros(obstacles);
    nnz_h_lag = problem_->NumHessianNonzeros();
    index_style = C_STYLE;
    return true;
  }

  bool get_bounds_info(Ipopt::Index /*n*/, Ipopt::Number* x_l, Ipopt::Number* x_u,
                       Ipopt::Index /*m*/, Ipopt::Number* g_l,
                       Ipopt::Number* g_u) override {
    problem_->VariableBounds(params_->num_obstacles, x_l, x_u);
    problem_->ConstraintBounds(params_->num_obstacles, g_l, g_u);
    return true;
  }

  bool get_starting_point(Ipopt::Index n, bool init_x, Ipopt::Number* x, bool init_z,
                          Ipopt::Number* z_l, Ipopt::Number* z_u, Ipopt::Index m,
                          bool init_lambda, Ipopt::Number* lambda) override {
    if (init_x) problem_->PackPlan(*start_, params_->num_obstacles, x);
    // Only the primal point is warm-started (warm_start_init_point stays "no"), so Ipopt
    // does not ask for duals; answer neutrally if an option ever makes it ask.
    if (init_z) {
      for (Ipopt::Index i = 0; i < n; ++i) z_l[i] = z_u[i] = 1.0;
    }
    if (init_lambda) {
      for (Ipopt::Index i = 0; i < m; ++i) lambda[i] = 0.0;
    }
    return true;
  }

  bool eval_f(Ipopt::Index /*n*/, const Ipopt::Number* x, bool /*new_x*/,
              Ipopt::Number& obj_value) override {
    obj_value = problem_->FlatObjective(*params_, x);
    return true;
  }

  bool eval_grad_f(Ipopt::Index /*n*/, const Ipopt::Number* x, bool /*new_x*/,
                   Ipopt::Number* grad_f) override {
    problem_->FlatGradient(*params_, x, grad_f);
    return true;
  }

  bool eval_g(Ipopt::Index /*n*/, const Ipopt::Number* x, bool /*new_x*/,
              Ipopt::Index /*m*/, Ipopt::Number* g) override {
    problem_->FlatConstraints(*params_, x, g);
    return true;
  }

  bool eval_jac_g(Ipopt::Index /*n*/, const Ipopt::Number* x, bool /*new_x*/,
                  Ipopt::Index /*m*/, Ipopt::Index /*nele_jac*/, Ipopt::Index* i_row,
                  Ipopt::Index* j_col, Ipopt::Number* values) override {
    if (values == nullptr) {
      problem_->JacobianStructure(params_->num_obstacles, i_row, j_col);
    } else {
      problem_->JacobianValues(*params_, x, values);
    }
    return true;
  }

  bool eval_h(Ipopt::Index /*n*/, const Ipopt::Number* x, bool /*new_x*/,
              Ipopt::Number obj_factor, Ipopt::Index /*m*/, const Ipopt::Number* lambda,
              bool /*new_lambda*/, Ipopt::Index /*nele_hess*/, Ipopt::Index* i_row,
              Ipopt::Index* j_col, Ipopt::Number* values) override {
    if (values == nullptr) {
      problem_->HessianStructure(params_->num_obstacles, i_row, j_col);
    } else {
      problem_->HessianValues(*params_, x, obj_factor, lambda, values);
    }
    return true;
  }

  // Called on success and on most failures alike; the last iterate is stored either way
  // so that callers can inspect (or, for kMaxIterations, apply) it.
  void finalize_solution(Ipopt::SolverReturn /*status*/, Ipopt::Index /*n*/,
                         const Ipopt::Number* x, const Ipopt::Number* /*z_l*/,
                         const Ipopt::Number* /*z_u*/, Ipopt::Index /*m*/,
                         const Ipopt::Number* /*g*/, const Ipopt::Number* /*lambda*/,
                         Ipopt::Number /*obj_value*/, const Ipopt::IpoptData* /*ip_data*/,
                         Ipopt::IpoptCalculatedQuantities* /*ip_cq*/) override {
    if (x == nullptr || result_ == nullptr) return;
    problem_->UnpackPlan(x, params_->num_obstacles, *result_);
    finalized_ = true;
  }

 private:
  const MpcProblem* problem_ = nullptr;
  const MpcParameters* params_ = nullptr;
  const MpcPlan* start_ = nullptr;
  MpcPlan* result_ = nullptr;
  bool finalized_ = false;
};

SolveStatus MapStatus(Ipopt::ApplicationReturnStatus status) {
  switch (status) {
    case Ipopt::Solve_Succeeded: return SolveStatus::kConverged;
    case Ipopt::Solved_To_Acceptable_Level: return SolveStatus::kAcceptable;
    case Ipopt::Maximum_Iterations_Exceeded:
    case Ipopt::Maximum_CpuTime_Exceeded: return SolveStatus::kMaxIterations;
    default: return SolveStatus::kNumericalFailure;
  }
}

class IpoptSolver : public MpcSolver {
 public:
  explicit IpoptSolver(const IpoptSettings& settings) {
    IpoptRegion region;
    // No console journal is created when the level is 0, so nothing at all reaches
    // stdout, not even messages Ipopt prints before the options are read.
    app_ = new Ipopt::IpoptApplication(/*create_console_out=*/settings.print_level > 0);
    SetInt("print_level", settings.print_level);
    // "sb" (skip banner) silences the "This program contains Ipopt" banner, which is
    // printed at an unsuppressible level otherwise.
    SetString("sb", "yes");
    SetNum("tol", settings.tolerance);
    SetNum("acceptable_tol", settings.acceptable_tolerance);
    SetInt("max_iter", settings.max_iterations);
    SetNum("max_cpu_time", settings.max_cpu_time);
    SetString("hessian_approximation", "exact");
    SetString("linear_solver", "mumps");
    if (!settings.derivative_test.empty()) {
      SetString("derivative_test", settings.derivative_test);
    }
    if (!settings.output_file.empty()) {
      SetString("output_file", settings.output_file);
      // Without it the file inherits print_level, and at 0 an explicitly requested file
      // would stay empty; 5 is Ipopt's default console level (iterations, derivative
      // checker report, exit message).
      SetInt("file_print_level", std::max(settings.print_level, 5));
    }
    // Options come only from the settings: an empty stream instead of Initialize()'s
    // default "ipopt.opt" keeps a stray options file in the working directory from
    // changing the solver.
    std::istringstream no_options_file;
    if (app_->Initialize(no_options_file) != Ipopt::Solve_Succeeded) {
      app_ = nullptr;
      throw std::invalid_argument("IpoptSolver: Ipopt rejected its options (see output_file)");
    }
    tnlp_ = new MpcTnlp();
  }

  ~IpoptSolver() override {
    // Destroying the application releases its MUMPS instance: same lock as the solves.
    IpoptRegion region;
    app_ = nullptr;
    tnlp_ = nullptr;
  }

  IpoptSolver(const IpoptSolver&) = delete;
  IpoptSolver& operator=(const IpoptSolver&) = delete;

  std::string Name() const override { return "ipopt"; }

  SolveInfo Solve(const MpcProblem& problem, const MpcParameters& params,
                  MpcPlan& plan) override {
    // solve_time_s excludes the wait for the process-wide lock (reported separately as
    // lock_wait_s), so it measures Ipopt itself whatever the thread count.
    Stopwatch clock;
    SolveInfo info;
    if (!problem.ParametersFinite(params)) {
      info.status = SolveStatus::kInvalidInput;
      info.solve_time_s = clock.Seconds();
      return info;
    }
    const int m = params.num_obstacles;

    // Ipopt reads the start while it writes the result into `plan`, so it starts from a
    // copy. A missing or non-finite warm start falls back to the cold-start guess
    // rather than feeding NaN to Ipopt.
    MpcPlan start;
    if (plan.valid && problem.PlanFinite(plan, m)) {
      start = plan;
    } else {
      problem.InitialGuess(params, start);
    }

    Ipopt::ApplicationReturnStatus status = Ipopt::Internal_Error;
    bool finalized = false;
    {
      IpoptRegion region;
      info.lock_wait_s = clock.Seconds();
      clock.Restart();
      tnlp_->Bind(&problem, &params, &start, &plan);
      try {
        status = app_->OptimizeTNLP(Ipopt::SmartPtr<Ipopt::TNLP>(Ipopt::GetRawPtr(tnlp_)));
        Ipopt::SmartPtr<Ipopt::SolveStatistics> stats = app_->Statistics();
        if (Ipopt::IsValid(stats)) info.iterations = stats->IterationCount();
      } catch (...) {
        // Ipopt catches its own exceptions; anything escaping (e.g. std::bad_alloc) is
        // still a failed solve, never an exception out of Solve().
        status = Ipopt::Unrecoverable_Exception;
      }
      finalized = tnlp_->finalized();
      tnlp_->Unbind();
    }

    info.status = MapStatus(status);
    if (!finalized) {
      // No final point came back: there is nothing trustworthy to apply.
      if (IsUsable(info.status)) info.status = SolveStatus::kNumericalFailure;
    } else if (!problem.PlanFinite(plan, m)) {
      info.status = SolveStatus::kNumericalFailure;
    }
    if (plan.valid) {
      info.objective = problem.Objective(params, plan);
      info.constraint_violation = problem.ConstraintViolation(params, plan);
    }
    info.solve_time_s = clock.Seconds();
    return info;
  }

 private:
  // Option setters fail loudly: a misspelt or out-of-range option is a configuration
  // error, found when the backend is built rather than as odd solves later.
  void SetInt(const std::string& name, int value) {
    if (!app_->Options()->SetIntegerValue(name, value)) Reject(name, std::to_string(value));
  }
  void SetNum(const std::string& name, double value) {
    if (!app_->Options()->SetNumericValue(name, value)) Reject(name, std::to_string(value));
  }
  void SetString(const std::string& name, const std::string& value) {
    if (!app_->Options()->SetStringValue(name, value)) Reject(name, value);
  }
  [[noreturn]] void Reject(const std::string& name, const std::string& value) {
    app_ = nullptr;  // the caller holds the lock
    throw std::invalid_argument("IpoptSolver: invalid Ipopt option " + name + " = " + value);
  }

  Ipopt::SmartPtr<Ipopt::IpoptApplication> app_;
  Ipopt::SmartPtr<MpcTnlp> tnlp_;
};

}  // namespace

std::unique_ptr<MpcSolver> MakeIpoptSolver(const IpoptSettings& settings) {
  return std::make_unique<IpoptSolver>(settings);
}

IpoptLockStats IpoptLockStatistics() {
  return {g_max_inside.load(std::memory_order_relaxed), g_entries.load(std::memory_order_relaxed)};
}

void ResetIpoptLockStatistics() {
  g_max_inside.store(0, std::memory_order_relaxed);
  g_entries.store(0, std::memory_order_relaxed);
}

std::string IpoptVersion() {
#ifdef IPOPT_VERSION
  return IPOPT_VERSION;
#else
  return "3.11.9";  // pkg-config --modversion ipopt on the build machine
#endif
}

}  // namespace endocp

// Settings of the native structured MPC backend (solvers/native_solver.h); kept apart so
// that SolverSettings (mpc_solver.h) can hold them without a circular include.
#pragma once

namespace endocp {

struct NativeSettings {
  // ---- Termination
  int max_iterations = 100;            // Newton iterations per solve (cap → kMaxIterations)
  double tolerance = 1e-8;             // scaled KKT error for kConverged [-] (see docs)
  double acceptable_tolerance = 1e-6;  // KKT error reported kAcceptable on a stall [-]

  // ---- Barrier parameter μ (monotone Fiacco–McCormick update, as Ipopt)
  double mu_init = 3.0;                // μ₀ of a cold start [scaled cost units]
  double mu_init_warm = 1e-9;          // μ₀ when duals are warm-started [scaled cost units]
                                       // (= tolerance / 10, the smallest μ: a warm solve
                                       // starts on the final barrier problem)
  double warm_far_error = 10.0;        // a warm start with E_0 above this is far from its
                                       // solution and starts at mu_rescue instead [-]
  int warm_rescue_iterations = 20;     // a warm solve not converged after this many
                                       // iterations raises μ once to mu_rescue [-]
  double mu_rescue = 1e-3;             // μ of both rescues [scaled cost units]
  double mu_linear_decrease = 0.2;     // κ_μ: μ ← min(κ_μ μ, μ^θ_μ) [-]
  double mu_superlinear_power = 1.5;   // θ_μ [-]
  double barrier_tolerance_factor = 10.0;  // κ_ε: μ decreases once E_μ ≤ κ_ε μ [-]
  double tau_min = 0.99;               // fraction-to-boundary τ = max(τ_min, 1 − μ) [-]
  double dual_safeguard = 1e10;        // κ_Σ: z_i kept in [μ/(κ_Σ t_i), κ_Σ μ/t_i] [-]

  // ---- Scaling
  double max_gradient = 100.0;         // σ_f = min(1, this / ‖∇J(w₀)‖∞), as Ipopt [cost/unit]

  // ---- Starting point
  double bound_push = 1e-2;            // cold: t ≥ this, u this·max(1,|bound|) inside its box
  double bound_push_warm = 1e-4;       // the same with warm duals [units of d]
  bool adjoint_init = true;            // cold: costates from the adjoint recursion at the start
  double costate_init_max = 1e3;       // cold: drop adjoint costates larger than this [cost/unit]
  bool warm_start_duals = true;        // reuse duals of the solve that produced the plan
  double warm_key_tolerance = 1e-6;    // |Δu| [rad, m/s²] for a plan to match cached duals
  double warm_state_tolerance = 1e-3;  // |x0 − cached x_1| [m, rad, m/s] for a match

  // ---- Filter line search on (θ, φ) = (‖h‖₁ + ‖d − t‖₁, σ_f J − μ Σ log t) (Ipopt's)
  double filter_gamma_theta = 1e-5;    // γ_θ: required relative decrease of θ [-]
  double filter_gamma_phi = 1e-8;      // γ_φ: required decrease of φ per unit θ [-]
  double filter_delta = 1.0;           // δ of the switching condition [-]
  double filter_s_theta = 1.1;         // s_θ of the switching condition [-]
  double filter_s_phi = 2.3;           // s_φ of the switching condition [-]
  double filter_eta_phi = 1e-8;        // η_φ: Armijo fraction on φ in f-type steps [-]
  double filter_theta_max_factor = 1e4;  // θ_max = this · max(1, θ₀) [-]
  double filter_theta_min_factor = 1e-4; // θ_min = this · max(1, θ₀) [-]
  double backtrack = 0.5;              // step-length reduction per rejected trial [-]
  double min_step = 1e-14;             // floor on the smallest trial step α_min [-]
  bool second_order_correction = true; // one SOC trial when the full step is rejected
  int max_forced_steps = 10;           // filter-rejected steps taken anyway per solve

  // ---- Hessian regularisation W + δI when a Riccati pivot is not positive definite
  double reg_first = 1e-4;             // first δ tried [cost units]
  double reg_min = 1e-20;              // smallest δ kept between iterations [cost units]
  double reg_max = 1e20;               // δ beyond this is a numerical failure [cost units]
  double reg_first_growth = 100.0;     // κ̄⁺: growth when no δ was needed before [-]
  double reg_growth = 8.0;             // κ⁺: growth per failed factorisation [-]
  double reg_decrease = 1.0 / 3.0;     // κ⁻: next iteration starts from κ⁻ δ_last [-]
  double pivot_tolerance = 1e-12;      // Riccati 2×2 pivot must exceed this [cost units]

  // Throws std::invalid_argument naming the first bad field.
  void Validate() const;
};

}  // namespace endocp

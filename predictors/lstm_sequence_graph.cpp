#include "predictors/lstm_sequence_graph.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <type_traits>

#include "predictors/lstm_cell.h"
#include "predictors/predictor.h"

namespace endocp {

namespace {

// Windows of one sequence are rolled out this many at a time (bounds the workspace).
constexpr int kWindowBlock = 64;

// The parameter blocks of a flat vector laid out as LstmModel::params(): the weights (Mat =
// const matrix, P = const T*) or a gradient (Mat = matrix, P = T*).
template <class Mat, class Vec, class P>
struct ParamViews {
  ParamViews(const LstmModel& m, P p) : model(m), base(p) {}
  Eigen::Map<Mat> W(int l) const {
    return {base + model.w_offset(l), 4 * model.hidden(), model.layer_input(l)};
  }
  Eigen::Map<Mat> U(int l) const {
    return {base + model.u_offset(l), 4 * model.hidden(), model.hidden()};
  }
  Eigen::Map<Vec> B(int l) const { return {base + model.b_offset(l), 4 * model.hidden()}; }
  Eigen::Map<Mat> Wout() const { return {base + model.out_w_offset(), kLstmOutputs, model.hidden()}; }
  Eigen::Map<Vec> Bout() const { return {base + model.out_b_offset(), kLstmOutputs}; }
  const LstmModel& model;
  P base;
};

template <class T>
using Weights = ParamViews<const Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic>,
                           const Eigen::Matrix<T, Eigen::Dynamic, 1>, const T*>;
template <class T>
using Gradient = ParamViews<Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic>,
                            Eigen::Matrix<T, Eigen::Dynamic, 1>, T*>;

// dz (4H, cols) of one cell given dh, dc (total, including carries) and the step's
// activations: ∂/∂z of i, f, g, o.
template <class G, class DC, class DH, class CP, class TC, class DZ>
void GateGradient(const Eigen::MatrixBase<G>& gates, const Eigen::MatrixBase<DC>& dc,
                  const Eigen::MatrixBase<DH>& dh, const Eigen::MatrixBase<CP>& c_prev,
                  const Eigen::MatrixBase<TC>& tc, int n, Eigen::MatrixBase<DZ>& dz) {
  using S = typename G::Scalar;
  const S one(1);
  const auto i = gates.middleRows(0, n).array();
  const auto f = gates.middleRows(n, n).array();
  const auto g = gates.middleRows(2 * n, n).array();
  const auto o = gates.middleRows(3 * n, n).array();
  dz.middleRows(0, n).array() = dc.array() * g * i * (one - i);
  dz.middleRows(n, n).array() = dc.array() * c_prev.array() * f * (one - f);
  dz.middleRows(2 * n, n).array() = dc.array() * i * (one - g.square());
  dz.middleRows(3 * n, n).array() = dh.array() * tc.array() * o * (one - o);
}

// The loss target of window t at roll-out step k: the observed position p_{t+k} (2).
template <class T>
Eigen::Matrix<T, 2, 1> Target(const AgentSequence& s, int t, int k) {
  const FramePoint& p = s.self[t + k];
  return Eigen::Matrix<T, 2, 1>(static_cast<T>(p.px), static_cast<T>(p.py));
}

// x̃ = (x − μ_x) / σ_x of raw features x (F), in double, rounded to T into `out`.
template <class T>
void Normalise(const LstmNormalization& nz, const double* x, int f, T* out) {
  for (int i = 0; i < f; ++i) out[i] = static_cast<T>((x[i] - nz.input_mean[i]) / nz.input_std[i]);
}

}  // namespace

// ---------------------------------------------------------------------------------------
// Data

void MakeAgentSequence(const Trajectory& tr, int agent, double dt, AgentSequence& out) {
  const int n = tr.num_agents, rows = tr.num_rows;
  const double* s0 = tr.state.data() + 4 * agent;
  const double c0 = std::cos(s0[2]), sn0 = std::sin(s0[2]);
  out.rows = rows;
  out.num_others = n - 1;
  out.self.resize(rows);
  out.others.resize(static_cast<size_t>(rows) * (n - 1));
  for (int r = 0; r < rows; ++r) {
    const double* row = tr.state.data() + static_cast<size_t>(r) * n * 4;
    out.self[r] = ToAgentFrame(c0, sn0, row + 4 * agent, dt);
    int m = 0;
    for (int j = 0; j < n; ++j) {
      if (j == agent) continue;
      out.others[static_cast<size_t>(r) * (n - 1) + m++] = ToAgentFrame(c0, sn0, row + 4 * j, dt);
    }
  }
}

int NumWindows(int rows, int horizon, int stride) {
  const int last = rows - 1 - horizon;  // largest t with t + H ≤ rows − 1
  return last < 0 ? 0 : last / stride + 1;
}

// ---------------------------------------------------------------------------------------
// Forward / backward of one agent-episode

template <class T>
void LstmSequenceGraphT<T>::ForwardPrefix(const LstmModel& m, const T* p, const AgentSequence& s,
                                          int steps, Prefix& out) {
  const int f = m.num_features(), n = m.hidden(), layers = m.num_layers();
  const int k_nb = m.config().neighbours, no = s.num_others;
  const Weights<T> wt(m, p);
  out.x.resize(f, steps);
  int slots[kLstmMaxNeighbours];
  double x[kLstmMaxFeatures];
  for (int t = 0; t < steps; ++t) {
    const FramePoint& q = s.self[t];
    BuildLstmFeatures(q.px, q.py, q.dx, q.dy, s.others.data() + static_cast<size_t>(t) * no, no,
                      k_nb, x, slots);
    Normalise(m.normalization, x, f, out.x.col(t).data());
  }
  out.layers.resize(layers);
  for (int l = 0; l < layers; ++l) {
    Layer& ly = out.layers[l];
    const Matrix& in = l == 0 ? out.x : out.layers[l - 1].h;
    ly.gates.resize(4 * n, steps);
    ly.c.resize(n, steps);
    ly.tc.resize(n, steps);
    ly.h.resize(n, steps);
    ly.gates.noalias() = wt.W(l) * in;
    ly.gates.colwise() += wt.B(l);
    const auto U = wt.U(l);
    for (int t = 0; t < steps; ++t) {
      auto z = ly.gates.col(t);
      auto c = ly.c.col(t);
      auto tc = ly.tc.col(t);
      auto h = ly.h.col(t);
      if (t > 0) {
        z.noalias() += U * ly.h.col(t - 1);
        LstmCellGates(z, ly.c.col(t - 1), c, tc, h);
      } else {
        LstmCellGates(z, LstmZeroCell{}, c, tc, h);
      }
    }
  }
}

template <class T>
void LstmSequenceGraphT<T>::RollOutBlock(const LstmModel& m, const T* p, const AgentSequence& s,
                                         const int* times, int count, int horizon,
                                         const Prefix& prefix, RollOut& out) {
  const int f = m.num_features(), n = m.hidden(), layers = m.num_layers(), top = layers - 1;
  const int k_nb = m.config().neighbours, no = s.num_others, H = horizon;
  const int R = H - 2;  // roll-out cell steps k = 1..H−2
  const LstmNormalization& nz = m.normalization;
  const Eigen::Matrix<T, 2, 1> mu_y = nz.output_mean.cast<T>(), sd_y = nz.output_std.cast<T>();
  const Weights<T> wt(m, p);
  const int M = count;

  out.y.resize(H + 1);
  out.d.resize(std::max(H, 1));
  for (auto& v : out.y) v.resize(2, M);
  for (auto& v : out.d) v.resize(2, M);
  for (int w = 0; w < M; ++w) {
    const FramePoint& q = s.self[times[w]];
    out.d[0].col(w) << static_cast<T>(q.dx), static_cast<T>(q.dy);
    out.y[1].col(w) << static_cast<T>(q.px + q.dx), static_cast<T>(q.py + q.dy);  // kinematic
  }
  if (H >= 2) {
    htop_.resize(n, M);
    for (int w = 0; w < M; ++w) htop_.col(w) = prefix.layers[top].h.col(times[w]);
    out0_.noalias() = wt.Wout() * htop_;
    out0_.colwise() += wt.Bout();
    out.d[1] = out.d[0] + ((sd_y.asDiagonal() * out0_).colwise() + mu_y);
  }
  if (R >= 1) {
    out.layers.resize(static_cast<size_t>(R + 1) * layers);
    out.x.resize(R + 1);
    out.present.resize(R + 1);
    for (int l = 0; l < layers; ++l) {
      Layer& b0 = out.layers[l];
      b0.h.resize(n, M);
      b0.c.resize(n, M);
      for (int w = 0; w < M; ++w) {
        b0.h.col(w) = prefix.layers[l].h.col(times[w]);
        b0.c.col(w) = prefix.layers[l].c.col(times[w]);
      }
    }
  }
  FramePoint shifted[kMaxPredictedAgents];
  int slots[kLstmMaxNeighbours];
  double x[kLstmMaxFeatures];
  for (int k = 1; k <= H - 1; ++k) {
    out.y[k + 1] = out.y[k] + out.d[k];  // Ŷ_{k+1} = Ŷ_k + d̂_k
    if (k > R) continue;
    Matrix& X = out.x[k];
    X.resize(f, M);
    out.present[k].assign(static_cast<size_t>(k_nb) * M, 0);
    for (int w = 0; w < M; ++w) {
      const FramePoint* o = s.others.data() + static_cast<size_t>(times[w]) * no;
      for (int j = 0; j < no; ++j) shifted[j] = ExtrapolateConstantVelocity(o[j], k);
      BuildLstmFeatures(out.y[k](0, w), out.y[k](1, w), out.d[k](0, w), out.d[k](1, w), shifted,
                        no, k_nb, x, slots);
      Normalise(nz, x, f, X.col(w).data());
      for (int q = 0; q < k_nb; ++q) out.present[k][static_cast<size_t>(q) * M + w] = slots[q] >= 0;
    }
    for (int l = 0; l < layers; ++l) {
      Layer& ly = out.layers[static_cast<size_t>(k) * layers + l];
      const Layer& prev = out.layers[static_cast<size_t>(k - 1) * layers + l];
      const Matrix& in = l == 0 ? X : out.layers[static_cast<size_t>(k) * layers + l - 1].h;
      ly.gates.resize(4 * n, M);
      ly.gates.noalias() = wt.W(l) * in;
      ly.gates.colwise() += wt.B(l);
      ly.gates.noalias() += wt.U(l) * prev.h;
      ly.c.resize(n, M);
      ly.tc.resize(n, M);
      ly.h.resize(n, M);
      LstmCellGates(ly.gates, prev.c, ly.c, ly.tc, ly.h);
    }
    out0_.noalias() = wt.Wout() * out.layers[static_cast<size_t>(k) * layers + top].h;
    out0_.colwise() += wt.Bout();
    out.d[k + 1] = out.d[k] + ((sd_y.asDiagonal() * out0_).colwise() + mu_y);
  }
}

template <class T>
double LstmSequenceGraphT<T>::BlockLoss(const AgentSequence& s, const int* times, int count,
                                        int horizon, const RollOut& rollout) {
  double loss = 0.0;
  for (int k = 1; k <= horizon; ++k)
    for (int w = 0; w < count; ++w)
      loss += static_cast<double>((rollout.y[k].col(w) - Target<T>(s, times[w], k)).squaredNorm());
  return loss / horizon;
}

template <class T>
void LstmSequenceGraphT<T>::BackwardRollOut(const LstmModel& m, const T* p,
                                            const AgentSequence& s, const int* times, int count,
                                            int horizon, double scale, const RollOut& rollout,
                                            PrefixGradient& into, T* grad) {
  const int n = m.hidden(), layers = m.num_layers(), top = layers - 1;
  const int k_nb = m.config().neighbours, H = horizon;
  const int R = H - 2;  // roll-out cell steps k = 1..H−2
  const LstmNormalization& nz = m.normalization;
  const Eigen::Matrix<T, 2, 1> sd_y = nz.output_std.cast<T>();
  const Weights<T> wt(m, p);
  const int M = count;

  // ∂/∂Ŷ_k of Σ_w (1/H) Σ_k ‖Ŷ_k − p_{t+k}‖², times scale.
  Gradient<T> g(m, grad);
  const T c_loss = static_cast<T>(scale * 2.0 / H);
  auto loss_grad = [&](int k, Matrix2X& out) {
    out.resize(2, M);
    for (int w = 0; w < M; ++w) out.col(w) = c_loss * (rollout.y[k].col(w) - Target<T>(s, times[w], k));
  };
  BackwardScratch& b = back_;
  Matrix2X &gY = b.gY, &gYk = b.gYk, &gD = b.gD, &gD_next = b.gD_next, &gout = b.gout;
  gD_next.setZero(2, M);
  loss_grad(H, gY);  // ∂/∂Ŷ_H
  b.carry_h.resize(layers);
  b.carry_c.resize(layers);
  for (int l = 0; l < layers; ++l) {
    b.carry_h[l].setZero(n, M);
    b.carry_c[l].setZero(n, M);
  }
  Matrix &dh = b.dh, &dc = b.dc, &din = b.din;
  const Vector inv_sd_x = nz.input_std.cwiseInverse().cast<T>();
  const T one(1);
  for (int k = H - 1; k >= 1; --k) {
    gD = gY + gD_next;  // d̂_k feeds Ŷ_{k+1} and d̂_{k+1}
    loss_grad(k, gYk);
    gYk += gY;          // Ŷ_k feeds Ŷ_{k+1}
    if (k <= R) {
      gout = sd_y.asDiagonal() * gD_next;  // ỹ_k feeds d̂_{k+1}
      const Layer& ltop = rollout.layers[static_cast<size_t>(k) * layers + top];
      g.Wout().noalias() += gout * ltop.h.transpose();
      g.Bout() += gout.rowwise().sum();
      dh.noalias() = wt.Wout().transpose() * gout;
      for (int l = top; l >= 0; --l) {
        const Layer& ly = rollout.layers[static_cast<size_t>(k) * layers + l];
        const Layer& prev = rollout.layers[static_cast<size_t>(k - 1) * layers + l];
        if (l < top) dh = din;
        dh += b.carry_h[l];
        dc = (dh.array() * ly.gates.middleRows(3 * n, n).array() * (one - ly.tc.array().square()))
                 .matrix() +
             b.carry_c[l];
        dz_.resize(4 * n, M);
        GateGradient(ly.gates, dc, dh, prev.c, ly.tc, n, dz_);
        const Matrix& in =
            l == 0 ? rollout.x[k] : rollout.layers[static_cast<size_t>(k) * layers + l - 1].h;
        g.W(l).noalias() += dz_ * in.transpose();
        g.U(l).noalias() += dz_ * prev.h.transpose();
        g.B(l) += dz_.rowwise().sum();
        b.carry_h[l].noalias() = wt.U(l).transpose() * dz_;
        b.carry_c[l].array() = dc.array() * ly.gates.middleRows(n, n).array();
        din.noalias() = wt.W(l).transpose() * dz_;
      }
      // din = ∂/∂x̃_k; back through the normalisation and the features.
      din = inv_sd_x.asDiagonal() * din;
      gD += din.topRows(2);
      gYk += din.middleRows(2, 2);
      for (int q = 0; q < k_nb; ++q) {
        for (int w = 0; w < M; ++w) {
          if (rollout.present[k][static_cast<size_t>(q) * M + w])
            gYk.col(w) -= din.block(kLstmOwnFeatures + kLstmNeighbourFeatures * q, w, 2, 1);
        }
      }
    }
    gY = gYk;
    gD_next = gD;
  }
  // gD_next = ∂/∂d̂_1: into the prefix output at t; the carries into the prefix state at t.
  if (H >= 2) {
    gout = sd_y.asDiagonal() * gD_next;
    for (int w = 0; w < M; ++w) into.dy.col(times[w]) += gout.col(w);
  }
  if (R >= 1) {
    for (int l = 0; l < layers; ++l) {
      for (int w = 0; w < M; ++w) {
        into.dh[l].col(times[w]) += b.carry_h[l].col(w);
        into.dc[l].col(times[w]) += b.carry_c[l].col(w);
      }
    }
  }
}

template <class T>
void LstmSequenceGraphT<T>::BackwardPrefix(const LstmModel& m, const T* p, int steps, int history,
                                           const Prefix& prefix,
                                           const PrefixGradient& from_rollouts, T* grad) {
  const int n = m.hidden(), layers = m.num_layers(), top = layers - 1;
  const Weights<T> wt(m, p);
  Gradient<T> g(m, grad);
  const T one(1);
  g.Wout().noalias() += from_rollouts.dy * prefix.layers[top].h.transpose();
  g.Bout() += from_rollouts.dy.rowwise().sum();
  dh_ext_.noalias() = wt.Wout().transpose() * from_rollouts.dy;
  dh_ext_ += from_rollouts.dh[top];
  Vector carry_h(n), carry_c(n), dh(n), dc(n), zero = Vector::Zero(n);
  for (int l = top; l >= 0; --l) {
    const Layer& ly = prefix.layers[l];
    const auto U = wt.U(l);
    dz_.resize(4 * n, steps);
    carry_h.setZero();
    carry_c.setZero();
    for (int t = steps - 1; t >= 0; --t) {
      dh = dh_ext_.col(t) + carry_h;
      dc = (dh.array() * ly.gates.col(t).segment(3 * n, n).array() *
            (one - ly.tc.col(t).array().square()))
               .matrix() +
           carry_c + from_rollouts.dc[l].col(t);
      auto dz = dz_.col(t);
      if (t > 0) {
        GateGradient(ly.gates.col(t), dc, dh, ly.c.col(t - 1), ly.tc.col(t), n, dz);
      } else {
        GateGradient(ly.gates.col(t), dc, dh, zero, ly.tc.col(t), n, dz);
      }
      if (t == 0 || (history > 0 && t % history == 0)) {
        carry_h.setZero();  // TBPTT: the state entering a segment is treated as a constant
        carry_c.setZero();
      } else {
        carry_h.noalias() = U.transpose() * dz;
        carry_c.array() = dc.array() * ly.gates.col(t).segment(n, n).array();
      }
    }
    const Matrix& in = l == 0 ? prefix.x : prefix.layers[l - 1].h;
    g.W(l).noalias() += dz_ * in.transpose();
    if (steps > 1) g.U(l).noalias() += dz_.rightCols(steps - 1) * ly.h.leftCols(steps - 1).transpose();
    g.B(l) += dz_.rowwise().sum();
    if (l > 0) {
      tmp_.noalias() = wt.W(l).transpose() * dz_;
      dh_ext_ = tmp_ + from_rollouts.dh[l - 1];
    }
  }
}

template <class T>
double LstmSequenceGraphT<T>::Run(const LstmModel& m, const T* p, const AgentSequence& s,
                                  int horizon, int history, int stride, double scale, T* grad) {
  const int windows = NumWindows(s.rows, horizon, stride);
  if (windows == 0) return 0.0;
  const int steps = (windows - 1) * stride + 1;  // prefix t = 0 … t_last
  ForwardPrefix(m, p, s, steps, prefix_);
  if (grad != nullptr) {
    const int n = m.hidden(), layers = m.num_layers();
    root_.dh.resize(layers);
    root_.dc.resize(layers);
    for (int l = 0; l < layers; ++l) {
      root_.dh[l].setZero(n, steps);
      root_.dc[l].setZero(n, steps);
    }
    root_.dy.setZero(kLstmOutputs, steps);
  }
  double loss = 0.0;
  int times[kWindowBlock];
  for (int w0 = 0; w0 < windows; w0 += kWindowBlock) {
    const int count = std::min(kWindowBlock, windows - w0);
    for (int w = 0; w < count; ++w) times[w] = (w0 + w) * stride;
    RollOutBlock(m, p, s, times, count, horizon, prefix_, rollout_);
    loss += BlockLoss(s, times, count, horizon, rollout_);
    if (grad != nullptr)
      BackwardRollOut(m, p, s, times, count, horizon, scale, rollout_, root_, grad);
  }
  if (grad != nullptr) BackwardPrefix(m, p, steps, history, prefix_, root_, grad);
  return loss;
}

template <class T>
double LstmSequenceGraphT<T>::Run(const LstmModel& m, const AgentSequence& s, int horizon,
                                  int history, int stride, double scale, T* grad) {
  if constexpr (std::is_same_v<T, double>) {
    return Run(m, m.params().data(), s, horizon, history, stride, scale, grad);
  } else {
    throw std::logic_error("LstmSequenceGraphT<float>::Run needs float parameters");
  }
}

template class LstmSequenceGraphT<double>;
template class LstmSequenceGraphT<float>;

}  // namespace endocp

// The LSTM cell's gate arithmetic as training runs it (the teacher-forced prefix column
// by column, the roll-outs a block of windows at a time). Inference fuses the same
// equations in lstm_gate_lanes.inc with its own exp; the two agree to float rounding.
// Templates on Eigen expressions; nothing here allocates.
#pragma once

#include <type_traits>

#include <Eigen/Core>

namespace endocp {

// Stands for c_prev at the first step of a sequence, where the cell state is zero:
// c = i ⊙ g, without the f ⊙ c_prev term.
struct LstmZeroCell {};
// Stands for tanh_c when the caller keeps no tanh c (inference): h = o ⊙ tanh c directly.
struct LstmNoTanhC {};

// From the pre-activations z = W x + U h_prev + b (4H, cols), gate rows i, f, g, o:
//   z ← (σ(z_i), σ(z_f), tanh(z_g), σ(z_o))   the activated gates, in place
//   c = f ⊙ c_prev + i ⊙ g,  tanh_c = tanh c,  h = o ⊙ tanh c      (H, cols) each
// tanh(a) is evaluated as 2σ(2a) − 1, so one vectorised exp covers all four gates.
// `c_prev` is an (H, cols) expression or LstmZeroCell{}, and may be `c` itself (c updated
// in place); `tanh_c` is an (H, cols) expression or LstmNoTanhC{}.
template <class Z, class CPrev, class C, class TanhC, class Hidden>
void LstmCellGates(Eigen::MatrixBase<Z>& z, const CPrev& c_prev, Eigen::MatrixBase<C>& c,
                   TanhC&& tanh_c, Eigen::MatrixBase<Hidden>& h) {
  using S = typename Z::Scalar;  // double or float, the same arithmetic in either
  const S one(1), two(2);
  const Eigen::Index n = z.rows() / 4;
  // σ of all four blocks in one pass; the g block is scaled by 2 so 2σ(2z) − 1 = tanh z.
  z.middleRows(2 * n, n) *= two;
  z.array() = (one + (-z.array()).exp()).inverse();
  z.middleRows(2 * n, n).array() = two * z.middleRows(2 * n, n).array() - one;
  if constexpr (std::is_same_v<CPrev, LstmZeroCell>) {
    c.array() = z.middleRows(0, n).array() * z.middleRows(2 * n, n).array();
  } else {
    c.array() = z.middleRows(n, n).array() * c_prev.array() +
                z.middleRows(0, n).array() * z.middleRows(2 * n, n).array();
  }
  const auto tanh_of_c = two / (one + (-two * c.array()).exp()) - one;  // lazy: 2σ(2c) − 1
  if constexpr (std::is_same_v<std::decay_t<TanhC>, LstmNoTanhC>) {
    h.array() = z.middleRows(3 * n, n).array() * tanh_of_c;
  } else {
    tanh_c.array() = tanh_of_c;
    h.array() = z.middleRows(3 * n, n).array() * tanh_c.array();
  }
}

}  // namespace endocp

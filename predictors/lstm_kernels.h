// The LSTM's inference kernels (predictors/lstm_kernels.cpp): the weights in float, laid
// out for the gate product, and one cell step of a layer for up to kMaxPredictedAgents
// columns at once. LstmPredictor runs them; they allocate nothing.
#pragma once

#include <vector>

#include "predictors/lstm_model.h"

namespace endocp {

// The model's weights rounded to float and laid out for the gate product: per layer l,
// A_l = [W_l U_l] (rows × (in_l + H); rows = 4H rounded up to a multiple of 32, the
// padding rows zero) stored as rows / 32 panels of 32 rows, each panel column-major
// (in_l + H) × 32 so the gate product streams it in order; b_l (rows); W_out (2, H) and
// b_out (2).
class LstmInferenceWeights {
 public:
  explicit LstmInferenceWeights(const LstmModel& model);
  int rows() const { return rows_; }
  int depth(int l) const { return depth_[l]; }  // in_l + H
  const float* a(int l) const { return a_[l].data(); }
  const float* b(int l) const { return b_[l].data(); }
  const float* out_w() const { return out_w_.data(); }
  const float* out_b() const { return out_b_; }

 private:
  int rows_ = 0;
  int depth_[kLstmMaxLayers] = {};
  std::vector<float> a_[kLstmMaxLayers], b_[kLstmMaxLayers], out_w_;
  float out_b_[kLstmOutputs] = {};
};

// The gate product z = A_l in + b_l (rows × cols, leading dimension rows) has two
// kernels. kVector8 uses 8-float vectors (AVX2 at the default ISA level) and runs
// everywhere; kAvx512 uses 16-float AVX-512F registers and exists in x86-64 builds whose
// ISA level has FMA (ENDOCP_LSTM_AVX512), where the CPU has AVX-512F. Both compute each
// element as the same chain of fused multiply-adds, so they give the same bits and the
// results do not depend on which machine a build runs on
// (LstmPredictor.GateKernelsGiveTheSameBits). LstmCellStepBatch uses the default kernel:
// kAvx512 where available.
enum class LstmGateKernel { kVector8, kAvx512 };
bool LstmGateKernelAvailable(LstmGateKernel kernel);
LstmGateKernel LstmDefaultGateKernel();
// Runs `kernel` (kVector8 if it is not available); `in` is (depth(layer), cols).
void LstmGateProduct(LstmGateKernel kernel, const LstmInferenceWeights& w, int layer,
                     const float* in, int cols, float* z);

// One cell step of layer l for `cols` columns (≤ kMaxPredictedAgents) at once:
//   z = A_l [x; h_prev] + b_l;  i, f, o = σ(z_i, z_f, z_o), g = tanh(z_g)
//   c ← f ⊙ c + i ⊙ g;  h ← o ⊙ tanh(c)
// `in` (in_l + H, cols) holds [x; h_prev] per column; `z` (rows, cols) is scratch; `c`
// (H, cols) is updated in place and `h` (H, cols) written. The element-wise gates are
// fused in one pass per column, with their own float exp (Cephes' expf, about 1 ulp); they
// agree with training's LstmCellGates (lstm_cell.h, Eigen's exp) to float rounding. With
// `kernel`, that kernel's gate product and gates (the same bits either way); without, the
// default kernel.
void LstmCellStepBatch(LstmGateKernel kernel, const LstmInferenceWeights& w, int hidden,
                       int layer, const float* in, int cols, float* z, float* c, float* h);
void LstmCellStepBatch(const LstmInferenceWeights& w, int hidden, int layer, const float* in,
                       int cols, float* z, float* c, float* h);

}  // namespace endocp

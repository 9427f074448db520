// Inference only: this translation unit is also compiled into
// tests/predictors/test_lstm_nomalloc.cpp under EIGEN_RUNTIME_NO_MALLOC, so it must hold
// nothing but the LstmPredictor and the cell kernels (docs/predictor.md, "No allocation").
#include "predictors/lstm_predictor.h"

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <utility>

// The AVX-512 gate kernel (LstmGateKernel::kAvx512) is built where it gives the same bits
// as the 8-lane one: x86-64 with FMA at the build's ISA level, GCC or Clang.
#if defined(__x86_64__) && defined(__AVX2__) && defined(__FMA__) && defined(__GNUC__)
#define ENDOCP_LSTM_AVX512 1
#include <immintrin.h>
#else
#define ENDOCP_LSTM_AVX512 0
#endif
// The gates' 16-lane copy needs GCC's `#pragma GCC target` (elsewhere both kernels run the
// 8-lane gates, which give the same bits).
#if ENDOCP_LSTM_AVX512 && !defined(__clang__)
#define ENDOCP_LSTM_AVX512_GATES 1
#else
#define ENDOCP_LSTM_AVX512_GATES 0
#endif


namespace endocp {

namespace {

constexpr int kRowPad = 32;    // rows of A are padded to a multiple of this
constexpr int kColBlock = 4;   // columns per register block

// Eight floats; GCC lowers it to two SSE registers where AVX is absent.
typedef float Float8 __attribute__((vector_size(32)));

inline Float8 Load8(const float* p) {
  Float8 v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

inline void Store8(float* p, Float8 v) { std::memcpy(p, &v, sizeof v); }

// s in every lane: one vbroadcastss from memory on AVX2 (`Float8{} + s` would add a
// scalar zero first, an extra instruction on the gate product's critical path).
inline Float8 Broadcast8(const float* s) {
  return Float8{*s, *s, *s, *s, *s, *s, *s, *s};
}

// a · s + acc, fused where the ISA has FMA (the same instruction on every call, so a
// build's results are deterministic).
inline Float8 MulAdd(Float8 a, Float8 s, Float8 acc) {
#if defined(__FMA__)
  return __builtin_ia32_vfmaddps256(a, s, acc);
#else
  return a * s + acc;
#endif
}

// z[:, c] = b + A in[:, c] for C columns (A: rows × depth in row panels, see
// LstmInferenceWeights, rows % kRowPad == 0, 8 V divides kRowPad; in: depth × C with
// leading dimension `depth`; z: rows × C with leading dimension rows). Each block of 8 V
// rows of A is read once for all C columns, as one sequential stream when 8 V = kRowPad;
// V · C independent accumulators (8 for C ≤ 2) hide the FMA latency.
template <int V, int C>
void GateProductBlock(const float* A, const float* b, int rows, int depth, const float* in,
                      float* z) {
  for (int r = 0; r < rows; r += 8 * V) {
    Float8 acc[C][V];
    for (int v = 0; v < V; ++v) {
      const Float8 bias = Load8(b + r + 8 * v);
      for (int c = 0; c < C; ++c) acc[c][v] = bias;
    }
    const float* a = A + static_cast<size_t>(r / kRowPad) * kRowPad * depth + r % kRowPad;
    const float* const a_end = a + static_cast<size_t>(depth) * kRowPad;
    for (const float* x = in; a != a_end; ++x, a += kRowPad) {
      Float8 w[V];
      for (int v = 0; v < V; ++v) w[v] = Load8(a + 8 * v);
      for (int c = 0; c < C; ++c) {
        const Float8 s = Broadcast8(x + static_cast<ptrdiff_t>(c) * depth);
        for (int v = 0; v < V; ++v) acc[c][v] = MulAdd(w[v], s, acc[c][v]);
      }
    }
    for (int c = 0; c < C; ++c)
      for (int v = 0; v < V; ++v) Store8(z + c * rows + r + 8 * v, acc[c][v]);
  }
}

void GateProduct8(const float* A, const float* b, int rows, int depth, const float* in, int cols,
                  float* z) {
  for (int c0 = 0; c0 < cols; c0 += kColBlock) {
    const float* x = in + c0 * depth;
    float* out = z + c0 * rows;
    switch (std::min(kColBlock, cols - c0)) {
      case 1: GateProductBlock<4, 1>(A, b, rows, depth, x, out); break;
      case 2: GateProductBlock<4, 2>(A, b, rows, depth, x, out); break;
      case 3: GateProductBlock<2, 3>(A, b, rows, depth, x, out); break;
      default: GateProductBlock<2, 4>(A, b, rows, depth, x, out); break;
    }
  }
}

#if ENDOCP_LSTM_AVX512
// The same product with 16-lane AVX-512 registers: P panels (32 rows, two registers
// each) at once for C columns, 2 P · C accumulators. Every z element is the same chain
// as in GateProductBlock (bias, then one fused multiply-add per k in order, each rounded
// once), so the two kernels give the same bits.
template <int P, int C>
__attribute__((target("avx512f"))) void PanelBlock16(const float* A, const float* b, int r,
                                                     int rows, int depth, const float* in,
                                                     float* z) {
  constexpr int V = 2 * P;
  __m512 acc[C][V];
  for (int v = 0; v < V; ++v) {
    const __m512 bias = _mm512_loadu_ps(b + r + 16 * v);
    for (int c = 0; c < C; ++c) acc[c][v] = bias;
  }
  const float* a = A + static_cast<size_t>(r / kRowPad) * kRowPad * depth;
  const size_t panel = static_cast<size_t>(kRowPad) * depth;  // floats per panel
  for (int k = 0; k < depth; ++k, a += kRowPad) {
    __m512 w[V];
    for (int p = 0; p < P; ++p) {
      w[2 * p] = _mm512_loadu_ps(a + p * panel);
      w[2 * p + 1] = _mm512_loadu_ps(a + p * panel + 16);
    }
    for (int c = 0; c < C; ++c) {
      const __m512 s = _mm512_set1_ps(in[static_cast<ptrdiff_t>(c) * depth + k]);
      for (int v = 0; v < V; ++v) acc[c][v] = _mm512_fmadd_ps(w[v], s, acc[c][v]);
    }
  }
  for (int c = 0; c < C; ++c)
    for (int v = 0; v < V; ++v) _mm512_storeu_ps(z + c * rows + r + 16 * v, acc[c][v]);
}

template <int C>
__attribute__((target("avx512f"))) void GateProductBlock16(const float* A, const float* b,
                                                           int rows, int depth,
                                                           const float* in, float* z) {
  // 8 accumulators or more hide the FMA latency: 4 panels at once for one column.
  constexpr int P = C == 1 ? 4 : 2;
  int r = 0;
  for (; r + P * kRowPad <= rows; r += P * kRowPad) PanelBlock16<P, C>(A, b, r, rows, depth, in, z);
  for (; r + 2 * kRowPad <= rows; r += 2 * kRowPad) PanelBlock16<2, C>(A, b, r, rows, depth, in, z);
  if (r < rows) PanelBlock16<1, C>(A, b, r, rows, depth, in, z);
}

__attribute__((target("avx512f"))) void GateProduct16(const float* A, const float* b, int rows,
                                                      int depth, const float* in, int cols,
                                                      float* z) {
  for (int c0 = 0; c0 < cols; c0 += kColBlock) {
    const float* x = in + c0 * depth;
    float* out = z + c0 * rows;
    switch (std::min(kColBlock, cols - c0)) {
      case 1: GateProductBlock16<1>(A, b, rows, depth, x, out); break;
      case 2: GateProductBlock16<2>(A, b, rows, depth, x, out); break;
      case 3: GateProductBlock16<3>(A, b, rows, depth, x, out); break;
      default: GateProductBlock16<4>(A, b, rows, depth, x, out); break;
    }
  }
}

bool CpuHasAvx512() {
  static const bool has = [] {
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx512f") != 0;
  }();
  return has;
}
#endif

// ---- The element-wise gates, fused: one pass per column over i, f, g, o, c and h.
// exp is Cephes' expf (range reduction by ln 2 in two parts, a degree-5 polynomial, about
// 1 ulp), written once over a lane type so that 1, 8 and 16 lanes do the same operations
// on every element: the same bits whatever the width, the machine or the column count.

// a · b + c, fused where the build has FMA (every lane type alike).
#if defined(__FMA__)
#define ENDOCP_GATE_FMA 1
#else
#define ENDOCP_GATE_FMA 0
#endif

struct Lane1 {
  using V = float;
  static constexpr int kWidth = 1;
  static V Load(const float* p) { return *p; }
  static void Store(float* p, V v) { *p = v; }
  static V Set(float s) { return s; }
  static V Add(V a, V b) { return a + b; }
  static V Sub(V a, V b) { return a - b; }
  static V Mul(V a, V b) { return a * b; }
  static V Div(V a, V b) { return a / b; }
  static V MulAdd(V a, V b, V c) {
#if ENDOCP_GATE_FMA
    return __builtin_fmaf(a, b, c);
#else
    return a * b + c;
#endif
  }
  static V Min(V a, V b) { return a < b ? a : b; }  // minps: the second operand unless a < b
  static V Max(V a, V b) { return a > b ? a : b; }
  static V Round(V a) { return __builtin_nearbyintf(a); }  // to nearest, ties to even
  static V Pow2(V n) {  // 2^n for an integral n in [−126, 127] (a NaN n gives 1, as cvtps2dq)
    const std::int32_t i = n == n ? static_cast<std::int32_t>(n) : INT32_MIN;
    const std::uint32_t bits = (static_cast<std::uint32_t>(i) + 127u) << 23;
    float f;
    std::memcpy(&f, &bits, sizeof f);
    return f;
  }
};

#if ENDOCP_LSTM_AVX512
struct Lane8 {
  using V = __m256;
  static constexpr int kWidth = 8;
  static V Load(const float* p) { return _mm256_loadu_ps(p); }
  static void Store(float* p, V v) { _mm256_storeu_ps(p, v); }
  static V Set(float s) { return _mm256_set1_ps(s); }
  static V Add(V a, V b) { return _mm256_add_ps(a, b); }
  static V Sub(V a, V b) { return _mm256_sub_ps(a, b); }
  static V Mul(V a, V b) { return _mm256_mul_ps(a, b); }
  static V Div(V a, V b) { return _mm256_div_ps(a, b); }
  static V MulAdd(V a, V b, V c) { return _mm256_fmadd_ps(a, b, c); }
  static V Min(V a, V b) { return _mm256_min_ps(a, b); }
  static V Max(V a, V b) { return _mm256_max_ps(a, b); }
  static V Round(V a) { return _mm256_round_ps(a, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC); }
  static V Pow2(V n) {
    const __m256i e = _mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127));
    return _mm256_castsi256_ps(_mm256_slli_epi32(e, 23));
  }
};

#endif

namespace gates {
#include "predictors/lstm_gate_lanes.inc"
}  // namespace gates

#if ENDOCP_LSTM_AVX512
void GateColumn8(const float* z, int n, float* c, float* h) {
  int j = 0;
  for (; j + 8 <= n; j += 8) gates::GateLanes<Lane8>(z, n, j, c, h);
  for (; j < n; ++j) gates::GateLanes<Lane1>(z, n, j, c, h);
}
#endif

#if ENDOCP_LSTM_AVX512_GATES
#pragma GCC push_options
#pragma GCC target("avx512f")
namespace wide_gates {
// The masked forms with every lane set: the unmasked ones start from
// _mm512_undefined_*, which GCC 12 reports as maybe-uninitialised.
struct Lane16 {
  using V = __m512;
  static constexpr int kWidth = 16;
  static constexpr __mmask16 kAll = 0xffff;
  static V Load(const float* p) { return _mm512_loadu_ps(p); }
  static void Store(float* p, V v) { _mm512_storeu_ps(p, v); }
  static V Set(float s) { return _mm512_set1_ps(s); }
  static V Add(V a, V b) { return _mm512_add_ps(a, b); }
  static V Sub(V a, V b) { return _mm512_sub_ps(a, b); }
  static V Mul(V a, V b) { return _mm512_mul_ps(a, b); }
  static V Div(V a, V b) { return _mm512_div_ps(a, b); }
  static V MulAdd(V a, V b, V c) { return _mm512_fmadd_ps(a, b, c); }
  static V Min(V a, V b) { return _mm512_mask_min_ps(a, kAll, a, b); }
  static V Max(V a, V b) { return _mm512_mask_max_ps(a, kAll, a, b); }
  static V Round(V a) {
    return _mm512_mask_roundscale_ps(a, kAll, a, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  }
  static V Pow2(V n) {
    const __m512i zero = _mm512_setzero_si512();
    const __m512i e = _mm512_add_epi32(_mm512_mask_cvtps_epi32(zero, kAll, n), _mm512_set1_epi32(127));
    return _mm512_castsi512_ps(_mm512_mask_slli_epi32(zero, kAll, e, 23));
  }
};

#include "predictors/lstm_gate_lanes.inc"

void GateColumn16(const float* z, int n, float* c, float* h) {
  int j = 0;
  for (; j + 16 <= n; j += 16) GateLanes<Lane16>(z, n, j, c, h);
  for (; j + 8 <= n; j += 8) GateLanes<Lane8>(z, n, j, c, h);
  for (; j < n; ++j) GateLanes<Lane1>(z, n, j, c, h);
}
}  // namespace wide_gates
#pragma GCC pop_options
#endif

#if !ENDOCP_LSTM_AVX512
void GateColumn1(const float* z, int n, float* c, float* h) {
  for (int j = 0; j < n; ++j) gates::GateLanes<Lane1>(z, n, j, c, h);
}
#endif

// Where A(r, k) lives: kRowPad-row panels one after the other, each depth × kRowPad with
// the panel's kRowPad rows of column k contiguous.
size_t PanelIndex(int r, int k, int depth) {
  return (static_cast<size_t>(r / kRowPad) * depth + k) * kRowPad + r % kRowPad;
}

std::shared_ptr<const LstmModel> NonNull(std::shared_ptr<const LstmModel> model) {
  if (!model) throw std::invalid_argument("LstmPredictor: no model");
  return model;
}

}  // namespace

LstmInferenceWeights::LstmInferenceWeights(const LstmModel& m) {
  const int n = m.hidden();
  rows_ = (4 * n + kRowPad - 1) / kRowPad * kRowPad;
  for (int l = 0; l < m.num_layers(); ++l) {
    const int in = m.layer_input(l);
    depth_[l] = in + n;
    a_[l].assign(static_cast<size_t>(rows_) * depth_[l], 0.0f);
    b_[l].assign(rows_, 0.0f);
    const double* w = m.w(l);
    const double* u = m.u(l);
    for (int k = 0; k < depth_[l]; ++k) {
      const double* col = k < in ? w + static_cast<size_t>(k) * 4 * n : u + static_cast<size_t>(k - in) * 4 * n;
      for (int r = 0; r < 4 * n; ++r) a_[l][PanelIndex(r, k, depth_[l])] = static_cast<float>(col[r]);
    }
    for (int r = 0; r < 4 * n; ++r) b_[l][r] = static_cast<float>(m.b(l)[r]);
  }
  out_w_.resize(static_cast<size_t>(kLstmOutputs) * n);
  for (int i = 0; i < kLstmOutputs * n; ++i) out_w_[i] = static_cast<float>(m.out_w()[i]);
  for (int i = 0; i < kLstmOutputs; ++i) out_b_[i] = static_cast<float>(m.out_b()[i]);
}

bool LstmGateKernelAvailable(LstmGateKernel kernel) {
  if (kernel == LstmGateKernel::kVector8) return true;
#if ENDOCP_LSTM_AVX512
  return CpuHasAvx512();
#else
  return false;
#endif
}

LstmGateKernel LstmDefaultGateKernel() {
  return LstmGateKernelAvailable(LstmGateKernel::kAvx512) ? LstmGateKernel::kAvx512
                                                          : LstmGateKernel::kVector8;
}

void LstmGateProduct(LstmGateKernel kernel, const LstmInferenceWeights& w, int layer,
                     const float* in, int cols, float* z) {
#if ENDOCP_LSTM_AVX512
  if (kernel == LstmGateKernel::kAvx512 && CpuHasAvx512()) {
    GateProduct16(w.a(layer), w.b(layer), w.rows(), w.depth(layer), in, cols, z);
    return;
  }
#endif
  (void)kernel;
  GateProduct8(w.a(layer), w.b(layer), w.rows(), w.depth(layer), in, cols, z);
}

void LstmCellStepBatch(LstmGateKernel kernel, const LstmInferenceWeights& w, int hidden,
                       int layer, const float* in, int cols, float* z, float* c, float* h) {
  const int rows = w.rows();
  LstmGateProduct(kernel, w, layer, in, cols, z);
  for (int col = 0; col < cols; ++col) {
    const float* zc = z + static_cast<size_t>(col) * rows;
    float* cc = c + static_cast<size_t>(col) * hidden;
    float* hc = h + static_cast<size_t>(col) * hidden;
#if ENDOCP_LSTM_AVX512_GATES
    if (kernel == LstmGateKernel::kAvx512 && CpuHasAvx512()) {
      wide_gates::GateColumn16(zc, hidden, cc, hc);
    } else {
      GateColumn8(zc, hidden, cc, hc);
    }
#elif ENDOCP_LSTM_AVX512
    GateColumn8(zc, hidden, cc, hc);
#else
    GateColumn1(zc, hidden, cc, hc);
#endif
  }
}

void LstmCellStepBatch(const LstmInferenceWeights& w, int hidden, int layer, const float* in,
                       int cols, float* z, float* c, float* h) {
  static const LstmGateKernel kernel = LstmDefaultGateKernel();
  LstmCellStepBatch(kernel, w, hidden, layer, in, cols, z, c, h);
}

LstmPredictor::LstmPredictor(std::shared_ptr<const LstmModel> model)
    : model_(NonNull(std::move(model))), weights_(*model_) {
  last_.setZero();
  const int n = model_->hidden();
  for (int l = 0; l < model_->num_layers(); ++l) {
    h_[l].setZero(n, kMaxPredictedAgents);
    c_[l].setZero(n, kMaxPredictedAgents);
    roll_h_[l].setZero(n, kMaxPredictedAgents);
    roll_c_[l].setZero(n, kMaxPredictedAgents);
  }
  // Layer l reads (in_l + H, N) with leading dimension in_l + H; the largest is in_.
  in_.setZero(std::max(model_->num_features(), n) + n, kMaxPredictedAgents);
  z_.setZero(weights_.rows(), kMaxPredictedAgents);
}

void LstmPredictor::Reset(int num_agents, int horizon) {
  if (num_agents < 1 || num_agents > kMaxPredictedAgents)
    throw std::invalid_argument("LstmPredictor: num_agents out of range");
  if (horizon < 1 || horizon > kMaxPredictionHorizon)
    throw std::invalid_argument("LstmPredictor: horizon out of range");
  num_agents_ = num_agents;
  horizon_ = horizon;
  observed_ = 0;
  rolled_out_ = false;
  for (int l = 0; l < model_->num_layers(); ++l) {
    h_[l].setZero();
    c_[l].setZero();
  }
}

int LstmPredictor::OthersInFrame(int agent, FramePoint* others) const {
  const double dt = model_->config().dt;
  int m = 0;
  for (int j = 0; j < num_agents_; ++j) {
    if (j == agent) continue;
    others[m++] = ToAgentFrame(frame_cos_[agent], frame_sin_[agent], last_.col(j).data(), dt);
  }
  return m;
}

void LstmPredictor::NormalisedFeatures(const FramePoint& self, const FramePoint* others,
                                       int num_others, int col) {
  const LstmNormalization& nz = model_->normalization;
  const int f = model_->num_features();
  int slots[kLstmMaxNeighbours];
  double x[kLstmMaxFeatures];
  BuildLstmFeatures(self.px, self.py, self.dx, self.dy, others, num_others,
                    model_->config().neighbours, x, slots);
  const int depth = weights_.depth(0);
  float* dst = in_.data() + static_cast<size_t>(col) * depth;
  for (int i = 0; i < f; ++i) dst[i] = static_cast<float>((x[i] - nz.input_mean[i]) / nz.input_std[i]);
}

void LstmPredictor::StepAllAgents(StateMatrix* h, StateMatrix* c, const double (*d)[2],
                                  double (*d_next)[2]) {
  const int n = model_->hidden(), layers = model_->num_layers(), cols = num_agents_;
  for (int l = 0; l < layers; ++l) {
    const int depth = weights_.depth(l), in = depth - n;
    // [x; h_prev] per column: x is in place for layer 0; above, x is this step's h of the
    // layer below (written by the previous iteration).
    for (int col = 0; col < cols; ++col) {
      float* dst = in_.data() + static_cast<size_t>(col) * depth;
      if (l > 0) std::copy_n(h[l - 1].data() + static_cast<size_t>(col) * n, in, dst);
      std::copy_n(h[l].data() + static_cast<size_t>(col) * n, n, dst + in);
    }
    LstmCellStepBatch(weights_, n, l, in_.data(), cols, z_.data(), c[l].data(), h[l].data());
  }
  const LstmNormalization& nz = model_->normalization;
  const float* wo = weights_.out_w();
  const float* top = h[layers - 1].data();
  for (int col = 0; col < cols; ++col) {
    float y0 = weights_.out_b()[0], y1 = weights_.out_b()[1];
    const float* hc = top + static_cast<size_t>(col) * n;
    for (int k = 0; k < n; ++k) {
      y0 += wo[2 * k] * hc[k];
      y1 += wo[2 * k + 1] * hc[k];
    }
    d_next[col][0] = d[col][0] + (nz.output_mean[0] + nz.output_std[0] * static_cast<double>(y0));
    d_next[col][1] = d[col][1] + (nz.output_mean[1] + nz.output_std[1] * static_cast<double>(y1));
  }
}

void LstmPredictor::Observe(const JointState& joint) {
  const double dt = model_->config().dt;
  for (int j = 0; j < num_agents_; ++j) last_.col(j) = joint.row(j).transpose();
  if (observed_ == 0) {
    // Each agent's frame is fixed by its heading at the first observation.
    for (int i = 0; i < num_agents_; ++i) {
      frame_cos_[i] = std::cos(last_(2, i));
      frame_sin_[i] = std::sin(last_(2, i));
    }
  }
  FramePoint others[kMaxPredictedAgents];
  double d[kMaxPredictedAgents][2];
  for (int i = 0; i < num_agents_; ++i) {
    self_[i] = ToAgentFrame(frame_cos_[i], frame_sin_[i], last_.col(i).data(), dt);
    const int m = OthersInFrame(i, others);
    NormalisedFeatures(self_[i], others, m, i);
    d[i][0] = self_[i].dx;
    d[i][1] = self_[i].dy;
  }
  StepAllAgents(h_, c_, d, next_);
  ++observed_;
  rolled_out_ = false;
}

void LstmPredictor::RollOutAll() {
  const int agents = num_agents_, H = horizon_;
  FramePoint others[kMaxPredictedAgents][kMaxPredictedAgents];
  FramePoint shifted[kMaxPredictedAgents];
  int num_others[kMaxPredictedAgents];
  double y[kMaxPredictedAgents][2], d[kMaxPredictedAgents][2], d_next[kMaxPredictedAgents][2];
  for (int i = 0; i < agents; ++i) {
    num_others[i] = OthersInFrame(i, others[i]);
    // Ŷ_1 = P_t + d_t is kinematic; d̂_1 came from Observe's cell step at t.
    const FramePoint& self = self_[i];
    y[i][0] = self.px + self.dx;
    y[i][1] = self.py + self.dy;
    d[i][0] = next_[i][0];
    d[i][1] = next_[i][1];
    FromAgentFrame(frame_cos_[i], frame_sin_[i], y[i][0], y[i][1], &track_[i](0, 0),
                   &track_[i](1, 0));
  }
  for (int l = 0; l < model_->num_layers(); ++l) {
    roll_h_[l] = h_[l];
    roll_c_[l] = c_[l];
  }
  for (int k = 1; k < H; ++k) {
    const bool step = k + 1 < H;
    for (int i = 0; i < agents; ++i) {
      const double px = y[i][0], py = y[i][1];  // Ŷ_k
      y[i][0] = px + d[i][0];                   // Ŷ_{k+1} = Ŷ_k + d̂_k
      y[i][1] = py + d[i][1];
      FromAgentFrame(frame_cos_[i], frame_sin_[i], y[i][0], y[i][1], &track_[i](0, k),
                     &track_[i](1, k));
      if (step) {
        // Feed the prediction back: x̂_{t+k} from (Ŷ_k, d̂_k) and the others'
        // constant-velocity extrapolation.
        for (int j = 0; j < num_others[i]; ++j)
          shifted[j] = ExtrapolateConstantVelocity(others[i][j], k);
        NormalisedFeatures(FramePoint{px, py, d[i][0], d[i][1]}, shifted, num_others[i], i);
      }
    }
    if (!step) break;
    // One cell step of every agent's roll-out, d̂_{k+1} = d̂_k + (μ_y + σ_y ⊙ ỹ).
    StepAllAgents(roll_h_, roll_c_, d, d_next);
    std::copy_n(&d_next[0][0], 2 * agents, &d[0][0]);
  }
  rolled_out_ = true;
}

bool LstmPredictor::Predict(int agent, PredictedTrack& out) {
  if (observed_ == 0 || agent < 0 || agent >= num_agents_) return false;
  if (!rolled_out_) RollOutAll();
  out.leftCols(horizon_) = track_[agent].leftCols(horizon_);
  return out.leftCols(horizon_).allFinite();
}

}  // namespace endocp

// The LSTM's inference kernels: the float weights laid out for the gate product, the two
// gate-product kernels (8-lane vectors, AVX-512F) and the fused element-wise gates, with
// their CPU dispatch. This translation unit is also compiled into
// tests/predictors/test_lstm_nomalloc.cpp under EIGEN_RUNTIME_NO_MALLOC (with
// lstm_predictor.cpp), so it must hold nothing else (docs/predictor.md, "No allocation").
#include "predictors/lstm_kernels.h"

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstring>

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

}  // namespace endocp

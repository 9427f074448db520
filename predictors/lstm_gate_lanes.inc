// The LSTM cell's element-wise gates over a lane type L (Lane1, Lane8, Lane16 in
// lstm_predictor.cpp): included there once for the build's ISA and once under
// `#pragma GCC target("avx512f")`, so that the 16-lane copy is compiled for AVX-512F while
// every copy does the same operations on every element. No include guard on purpose;
// nothing else includes it.

// e^x, x clamped to [−87.3, 88.3] so that 2^n stays a normal float; NaN for a NaN x.
template <typename L>
inline typename L::V Exp(typename L::V x) {
  using V = typename L::V;
  // min/max return their second operand when either is NaN: a NaN x stays NaN.
  x = L::Min(L::Set(88.3f), L::Max(L::Set(-87.3f), x));
  const V n = L::Round(L::Mul(x, L::Set(1.44269504088896341f)));
  V r = L::MulAdd(n, L::Set(-0.693359375f), x);
  r = L::MulAdd(n, L::Set(2.12194440e-4f), r);
  V p = L::Set(1.9875691500e-4f);
  p = L::MulAdd(p, r, L::Set(1.3981999507e-3f));
  p = L::MulAdd(p, r, L::Set(8.3334519073e-3f));
  p = L::MulAdd(p, r, L::Set(4.1665795894e-2f));
  p = L::MulAdd(p, r, L::Set(1.6666665459e-1f));
  p = L::MulAdd(p, r, L::Set(5.0000001201e-1f));
  const V y = L::Add(L::MulAdd(p, L::Mul(r, r), r), L::Set(1.0f));
  return L::Mul(y, L::Pow2(n));
}

template <typename L>
inline typename L::V Sigmoid(typename L::V a) {  // 1 / (1 + e^−a)
  return L::Div(L::Set(1.0f), L::Add(L::Set(1.0f), Exp<L>(L::Sub(L::Set(0.0f), a))));
}

template <typename L>
inline typename L::V Tanh(typename L::V a) {  // 2σ(2a) − 1
  return L::Sub(L::Mul(L::Set(2.0f), Sigmoid<L>(L::Mul(L::Set(2.0f), a))), L::Set(1.0f));
}

// Hidden units [j, j + W) of one column: z holds the column's 4H pre-activations (gate
// blocks i, f, g, o of H rows each), c is updated in place, h written.
template <typename L>
inline void GateLanes(const float* z, int n, int j, float* c, float* h) {
  using V = typename L::V;
  const V i = Sigmoid<L>(L::Load(z + j));
  const V f = Sigmoid<L>(L::Load(z + n + j));
  const V g = Tanh<L>(L::Load(z + 2 * n + j));
  const V o = Sigmoid<L>(L::Load(z + 3 * n + j));
  const V cn = L::MulAdd(f, L::Load(c + j), L::Mul(i, g));  // f ⊙ c + i ⊙ g
  L::Store(c + j, cn);
  L::Store(h + j, L::Mul(o, Tanh<L>(cn)));                 // o ⊙ tanh c
}


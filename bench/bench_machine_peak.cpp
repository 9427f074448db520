// The machine's limits, the yardstick for every kernel figure in docs/performance.md:
//   - FMA throughput, double and float: 12 independent AVX2 FMA chains per thread (more than
//     FMA latency × FMA units, so the units never wait on a result); flop/s counts an FMA
//     on a lane as 2 flops.
//   - Memory bandwidth: a STREAM triad a = b + s c on arrays far beyond L3 (32 MiB here);
//     bytes/s counts 24 bytes per element (read b and c, write a), STREAM's convention,
//     which leaves out the write-allocate read of a.
// Each runs on 1 thread and on 2 threads (both cores loaded at once). Rates are per CPU
// second (Google Benchmark's default, the 2-thread ones divided by the threads' summed CPU
// time, i.e. per thread), so a machine shared with other work still shows what a core
// delivers while it runs the probe.
// Run: ./build/bench/bench_machine_peak --benchmark_repetitions=5 --benchmark_min_time=0.5
#include <benchmark/benchmark.h>

#include <immintrin.h>

#include <cstddef>
#include <cstdint>
#include <vector>

namespace {

#if defined(__AVX2__) && defined(__FMA__)

constexpr int kChains = 12;            // independent accumulators (ymm registers)
constexpr int64_t kStepsPerRound = 1000;  // FMA rounds per benchmark iteration

// One AVX2 register type with its lane count and its broadcast / FMA / sum operations.
struct Ymm64 {
  using Reg = __m256d;
  using Scalar = double;
  static constexpr int kLanes = 4;
  static Reg Set(double v) { return _mm256_set1_pd(v); }
  static Reg Fma(Reg a, Reg b, Reg c) { return _mm256_fmadd_pd(a, b, c); }
  static Reg Add(Reg a, Reg b) { return _mm256_add_pd(a, b); }
  static double First(Reg a) { return _mm256_cvtsd_f64(a); }
};
struct Ymm32 {
  using Reg = __m256;
  using Scalar = float;
  static constexpr int kLanes = 8;
  static Reg Set(float v) { return _mm256_set1_ps(v); }
  static Reg Fma(Reg a, Reg b, Reg c) { return _mm256_fmadd_ps(a, b, c); }
  static Reg Add(Reg a, Reg b) { return _mm256_add_ps(a, b); }
  static float First(Reg a) { return _mm256_cvtss_f32(a); }
};

// acc_j ← acc_j · m + a for kChains chains, kStepsPerRound times; m < 1 keeps them finite.
template <class V>
void BM_FmaPeak(benchmark::State& state) {
  using Reg = typename V::Reg;
  const Reg m = V::Set(static_cast<typename V::Scalar>(0.9999));
  const Reg a = V::Set(static_cast<typename V::Scalar>(1e-4));
  Reg acc[kChains];
  for (int j = 0; j < kChains; ++j) acc[j] = V::Set(static_cast<typename V::Scalar>(j));
  for (auto _ : state) {
    for (int64_t r = 0; r < kStepsPerRound; ++r) {
      // Written out so that every chain stays in its own register.
      acc[0] = V::Fma(acc[0], m, a);
      acc[1] = V::Fma(acc[1], m, a);
      acc[2] = V::Fma(acc[2], m, a);
      acc[3] = V::Fma(acc[3], m, a);
      acc[4] = V::Fma(acc[4], m, a);
      acc[5] = V::Fma(acc[5], m, a);
      acc[6] = V::Fma(acc[6], m, a);
      acc[7] = V::Fma(acc[7], m, a);
      acc[8] = V::Fma(acc[8], m, a);
      acc[9] = V::Fma(acc[9], m, a);
      acc[10] = V::Fma(acc[10], m, a);
      acc[11] = V::Fma(acc[11], m, a);
    }
    benchmark::DoNotOptimize(acc);
  }
  Reg sum = acc[0];
  for (int j = 1; j < kChains; ++j) sum = V::Add(sum, acc[j]);
  benchmark::DoNotOptimize(V::First(sum));
  const double flops = 2.0 * V::kLanes * kChains * kStepsPerRound;
  state.counters["flop/s"] =
      benchmark::Counter(flops * static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK_TEMPLATE(BM_FmaPeak, Ymm64)->Name("FmaPeak/double")->Threads(1)->Threads(2);
BENCHMARK_TEMPLATE(BM_FmaPeak, Ymm32)->Name("FmaPeak/float")->Threads(1)->Threads(2);

#else

void BM_FmaPeak(benchmark::State& state) {
  for (auto _ : state) {
  }
  state.SkipWithError("built without AVX2 + FMA (ENDOCP_ISA below x86-64-v3): no FMA probe");
}
BENCHMARK(BM_FmaPeak);

#endif

// Elements per array for the whole machine: 3 arrays × 16 Mi doubles = 384 MiB, 12× L3.
constexpr size_t kTriadElements = size_t{1} << 24;

// a = b + s c over this thread's share of the arrays (each thread owns its own three).
void BM_StreamTriad(benchmark::State& state) {
  const size_t n = kTriadElements / static_cast<size_t>(state.threads());
  std::vector<double> a(n, 0.0), b(n, 1.0), c(n, 2.0);  // touched here, before timing
  const double s = 3.0;
  for (auto _ : state) {
    double* __restrict pa = a.data();
    const double* __restrict pb = b.data();
    const double* __restrict pc = c.data();
    for (size_t i = 0; i < n; ++i) pa[i] = pb[i] + s * pc[i];
    benchmark::DoNotOptimize(pa);
    benchmark::ClobberMemory();
  }
  if (a[n / 2] != 7.0) state.SkipWithError("triad computed a wrong value");
  state.counters["bytes/s"] = benchmark::Counter(
      24.0 * static_cast<double>(n) * static_cast<double>(state.iterations()),
      benchmark::Counter::kIsRate);
}
BENCHMARK(BM_StreamTriad)->Unit(benchmark::kMillisecond)->Threads(1)->Threads(2);

}  // namespace

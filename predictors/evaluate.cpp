#include "predictors/evaluate.h"

#include <algorithm>
#include <cmath>

#include <oneapi/tbb/blocked_range.h>
#include <oneapi/tbb/enumerable_thread_specific.h>
#include <oneapi/tbb/parallel_for.h>
#include <oneapi/tbb/task_arena.h>

#include "common/tsan_annotations.h"

namespace endocp {

namespace {

// Episodes loaded per parallel evaluation block.
constexpr int kEvalBlock = 64;

}  // namespace

DisplacementErrors EvaluatePredictor(
    const std::function<std::unique_ptr<TrajectoryPredictor>()>& make, TrajectorySource& source,
    const std::vector<int64_t>& episodes, int horizon, int threads) {
  struct Sums {
    double ade = 0, fde = 0;
    int64_t windows = 0, failed = 0;
  };
  tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
  tbb::enumerable_thread_specific<std::unique_ptr<TrajectoryPredictor>> predictors(
      [&] { return make(); });
  std::vector<Trajectory> block(kEvalBlock);
  std::vector<Sums> sums(kEvalBlock);
  Sums total;
  const int64_t n = static_cast<int64_t>(episodes.size());
  for (int64_t b0 = 0; b0 < n; b0 += kEvalBlock) {
    const int count = static_cast<int>(std::min<int64_t>(kEvalBlock, n - b0));
    for (int i = 0; i < count; ++i) source.Load(episodes[b0 + i], block[i]);
    [[maybe_unused]] int loop_start = 0, loop_done = 0;
    ENDOCP_HAND_OFF(&loop_start);
    arena.execute([&] {
      tbb::parallel_for(tbb::blocked_range<int>(0, count, 1), TbbBody([&](const tbb::blocked_range<int>& r) {
        ENDOCP_RECEIVE(&loop_start);
        TrajectoryPredictor& p = *predictors.local();
        PredictedTrack track;
        for (int i = r.begin(); i < r.end(); ++i) {
          const Trajectory& tr = block[i];
          Sums s;
          const int na = tr.num_agents;
          JointState joint(na, 4);
          p.Reset(na, horizon);
          for (int t = 0; t + horizon <= tr.num_rows - 1; ++t) {
            for (int a = 0; a < na; ++a)
              for (int c = 0; c < 4; ++c)
                joint(a, c) = tr.state[(static_cast<size_t>(t) * na + a) * 4 + c];
            p.Observe(joint);
            for (int a = 0; a < na; ++a) {
              if (!p.Predict(a, track)) {
                ++s.failed;
                continue;
              }
              double sum = 0.0, last = 0.0;
              for (int k = 1; k <= horizon; ++k) {
                const double* q = tr.state.data() + (static_cast<size_t>(t + k) * na + a) * 4;
                last = std::hypot(track(0, k - 1) - q[0], track(1, k - 1) - q[1]);
                sum += last;
              }
              s.ade += sum / horizon;
              s.fde += last;
              ++s.windows;
            }
          }
          sums[i] = s;
        }
        ENDOCP_HAND_OFF(&loop_done);
      }));
    });
    ENDOCP_RECEIVE(&loop_done);
    for (int i = 0; i < count; ++i) {
      total.ade += sums[i].ade;
      total.fde += sums[i].fde;
      total.windows += sums[i].windows;
      total.failed += sums[i].failed;
    }
  }
  DisplacementErrors out;
  out.windows = total.windows;
  out.failed = total.failed;
  if (total.windows > 0) {
    out.ade = total.ade / total.windows;
    out.fde = total.fde / total.windows;
  }
  return out;
}

}  // namespace endocp

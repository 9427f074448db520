// Native core: the per-plan dual cache of the warm start (docs/native_solver.md, "Dual
// cache, keyed to the plan").

#include <algorithm>
#include <limits>

#include "solvers/native_core.h"

namespace endocp {
namespace native_detail {
inline namespace ENDOCP_NATIVE_CORE_NS {

// Looks up duals stored for this plan; on a hit loads z, π (shifted, rescaled to this σ_f)
// into the iterate and returns the slot, else −1.
int NativeCore::WarmStartDuals(const MpcPlan& plan) {
  const Context& c = ctx_;
  if (!settings_.warm_start_duals) return -1;
  int match = -1;
  long best_stamp = -1;
  for (int i = 0; i < kDualSlots; ++i) {
    const DualSlot& sl = ws_->slot[i];
    if (!sl.used || sl.horizon != c.h || sl.obstacles != c.m) continue;
    if (sl.goal != c.goal) continue;
    if ((sl.next_x0 - c.x0).cwiseAbs().maxCoeff() > settings_.warm_state_tolerance) continue;
    double diff = 0.0;
    for (int k = 0; k + 1 < c.h; ++k) {
      diff = std::max(diff, (plan.u.col(k) - sl.key.col(k)).cwiseAbs().maxCoeff());
    }
    if (diff <= settings_.warm_key_tolerance && sl.stamp > best_stamp) {
      best_stamp = sl.stamp;
      match = i;
    }
  }
  if (match < 0) return -1;
  const DualSlot& sl = ws_->slot[match];
  const double rescale = c.scale / sl.scale;
  for (int k = 0; k < c.h; ++k) {
    Iterate& pt = ws_->blk[k].cur;
    pt.z.head(c.nineq) = rescale * sl.z.col(k).head(c.nineq);
    pt.pi = rescale * sl.pi.col(k);
  }
  return match;
}

// Stores the duals of the best iterate for the warm start that will shift `plan`, in
// `slot` (the one this solve's warm start matched) or else the least recently used one.
void NativeCore::StoreDuals(const MpcPlan& plan, int slot) {
  const Context& c = ctx_;
  Workspace& w = *ws_;
  int target = slot;
  if (target < 0) {
    long oldest = std::numeric_limits<long>::max();
    for (int i = 0; i < kDualSlots; ++i) {
      if (!w.slot[i].used) {
        target = i;
        break;
      }
      if (w.slot[i].stamp < oldest) {
        oldest = w.slot[i].stamp;
        target = i;
      }
    }
  }
  DualSlot& sl = w.slot[target];
  sl.used = true;
  sl.horizon = c.h;
  sl.obstacles = c.m;
  sl.stamp = ++w.clock;
  sl.goal = c.goal;
  sl.next_x0 = plan.x.col(0);
  sl.scale = c.scale;
  for (int k = 0; k < c.h; ++k) {
    const int src = std::min(k + 1, c.h - 1);
    const Iterate& best = w.blk[src].best;
    Vec2 u = plan.u.col(src);
    u(0) = std::clamp(u(0), -c.steer_max, c.steer_max);
    u(1) = std::clamp(u(1), c.accel_min, c.accel_max);
    sl.key.col(k) = u;
    sl.z.col(k).head(c.nineq) = best.z.head(c.nineq);
    sl.pi.col(k) = best.pi;
  }
}

}  // namespace ENDOCP_NATIVE_CORE_NS
}  // namespace native_detail
}  // namespace endocp

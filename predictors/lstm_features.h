// Input features of the LSTM predictor (layout version 1), shared by inference and
// training so both compute them with the same arithmetic. Plain doubles, no Eigen and no
// allocation: this is called in the episode hot loop.
//
// Every agent i has its own frame, fixed at its first observation (t = 0 of the episode):
// world coordinates rotated by −θ_i(0) about the world origin, so its initial heading is
// +x. In that frame, per step τ:
//   P = R p_τ                     position [m]
//   d = R Δ v_τ (cos θ_τ, sin θ_τ) the kinematic next increment p_{τ+1} − p_τ [m/step]
//                                  (exact for the forward-Euler bicycle model)
// Features x_τ (F = 4 + 5K):
//   [0:2]  own d           [2:4]  own P
//   per neighbour slot s < K (other agents sorted by distance to the agent, nearest first,
//   ties by index; empty slots are all zero):
//   [4+5s : 4+5s+2] P_j − P   [+2 : +4] d_j   [+4] 1 (slot holds an agent)
#pragma once

#include <cmath>
#include <string>

namespace endocp {

inline constexpr int kLstmFeatureLayoutVersion = 1;
inline constexpr int kLstmOwnFeatures = 4;
inline constexpr int kLstmNeighbourFeatures = 5;

inline int LstmNumFeatures(int neighbours) {
  return kLstmOwnFeatures + kLstmNeighbourFeatures * neighbours;
}

// Comma-separated feature names, stored in model files and checked on load.
inline std::string LstmFeatureLayout(int neighbours) {
  std::string s = "own_dx,own_dy,own_x,own_y";
  for (int k = 0; k < neighbours; ++k) {
    const std::string p = ",nb" + std::to_string(k) + "_";
    s += p + "rel_x" + p + "rel_y" + p + "dx" + p + "dy" + p + "present";
  }
  return s;
}

// One agent's kinematic snapshot in some agent's frame: P (2) then d (2).
struct FramePoint {
  double px, py, dx, dy;
};

// Rotation by −θ0 (c0 = cos θ0, s0 = sin θ0) of world state (x, y, θ, v) into a frame.
inline FramePoint ToAgentFrame(double c0, double s0, const double* state, double dt) {
  const double wx = dt * state[3] * std::cos(state[2]);
  const double wy = dt * state[3] * std::sin(state[2]);
  return FramePoint{c0 * state[0] + s0 * state[1], -s0 * state[0] + c0 * state[1],
                    c0 * wx + s0 * wy, -s0 * wx + c0 * wy};
}

// Frame position back to world coordinates.
inline void FromAgentFrame(double c0, double s0, double px, double py, double* x, double* y) {
  *x = c0 * px - s0 * py;
  *y = s0 * px + c0 * py;
}

// Constant-velocity extrapolation of another agent k steps ahead (used during roll-out).
inline FramePoint ExtrapolateConstantVelocity(const FramePoint& a, int k) {
  return FramePoint{a.px + k * a.dx, a.py + k * a.dy, a.dx, a.dy};
}

// Writes the raw (unnormalised) features x (F) of an agent at (P, d) = (px, py, dx, dy)
// given the other agents' points; `slot_agent` (K) receives the index into `others` per
// slot, −1 if empty. `num_others` ≤ 7.
inline void BuildLstmFeatures(double px, double py, double dx, double dy,
                              const FramePoint* others, int num_others, int neighbours,
                              double* x, int* slot_agent) {
  x[0] = dx;
  x[1] = dy;
  x[2] = px;
  x[3] = py;
  // Insertion sort of the others by squared distance (stable: ties keep index order).
  int order[8];
  double dist[8];
  for (int j = 0; j < num_others; ++j) {
    const double rx = others[j].px - px, ry = others[j].py - py;
    const double d2 = rx * rx + ry * ry;
    int pos = j;
    while (pos > 0 && dist[pos - 1] > d2) {
      dist[pos] = dist[pos - 1];
      order[pos] = order[pos - 1];
      --pos;
    }
    dist[pos] = d2;
    order[pos] = j;
  }
  for (int s = 0; s < neighbours; ++s) {
    double* f = x + kLstmOwnFeatures + kLstmNeighbourFeatures * s;
    if (s < num_others) {
      const FramePoint& o = others[order[s]];
      f[0] = o.px - px;
      f[1] = o.py - py;
      f[2] = o.dx;
      f[3] = o.dy;
      f[4] = 1.0;
      slot_agent[s] = order[s];
    } else {
      f[0] = f[1] = f[2] = f[3] = f[4] = 0.0;
      slot_agent[s] = -1;
    }
  }
}

}  // namespace endocp

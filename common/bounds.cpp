#include "common/bounds.h"

#include <cmath>

#include <fmt/format.h>

namespace endocp {
namespace {

template <class T>
void Require(const T& field, const Bounds& bounds, const char* name) {
  if (!bounds.Contains(static_cast<double>(field)))
    throw InvalidSetting(&field, name, fmt::format("expected {}, got {}", bounds.Expected(), field));
}

}  // namespace

bool Bounds::Contains(double v) const {
  return std::isfinite(v) && (lo_open ? v > lo : v >= lo) && (hi_open ? v < hi : v <= hi);
}

std::string Bounds::Describe() const {
  const bool has_lo = std::isfinite(lo), has_hi = std::isfinite(hi);
  if (has_lo && has_hi)
    return fmt::format("in {}{}, {}{}", lo_open ? "(" : "[", lo, hi, hi_open ? ")" : "]");
  if (has_lo) return fmt::format("{} {}", lo_open ? ">" : ">=", lo);
  if (has_hi) return fmt::format("{} {}", hi_open ? "<" : "<=", hi);
  return "";
}

std::string Bounds::Expected() const {
  if (std::isfinite(lo) && std::isfinite(hi) && !lo_open && !hi_open)
    return fmt::format("a value from {} to {}", lo, hi);
  const std::string range = Describe();
  return range.empty() ? "a finite value" : "a value " + range;
}

void RequireIn(const int& field, const Bounds& bounds, const char* name) {
  Require(field, bounds, name);
}
void RequireIn(const int64_t& field, const Bounds& bounds, const char* name) {
  Require(field, bounds, name);
}
void RequireIn(const double& field, const Bounds& bounds, const char* name) {
  Require(field, bounds, name);
}

}  // namespace endocp

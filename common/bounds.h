// The range of a numeric setting, declared once beside the field it bounds. The settings
// struct's Validate() checks the field against it (RequireIn); the command line shows the
// same Bounds in --help and, when Validate refuses a field that an option fills, reports
// the error against that option (tools/endocp/config_registry.h).
#pragma once

#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string>

namespace endocp {

// An interval of finite values; either end may be open or absent (infinite).
struct Bounds {
  static constexpr double kInf = std::numeric_limits<double>::infinity();

  double lo = -kInf;
  double hi = kInf;
  bool lo_open = false;  // lo itself is outside
  bool hi_open = false;  // hi itself is outside

  static constexpr Bounds Closed(double lo, double hi) { return {lo, hi, false, false}; }
  static constexpr Bounds Open(double lo, double hi) { return {lo, hi, true, true}; }
  static constexpr Bounds OpenClosed(double lo, double hi) { return {lo, hi, true, false}; }
  static constexpr Bounds ClosedOpen(double lo, double hi) { return {lo, hi, false, true}; }
  static constexpr Bounds Above(double lo) { return {lo, kInf, true, false}; }     // > lo
  static constexpr Bounds AtLeast(double lo) { return {lo, kInf, false, false}; }  // >= lo
  static constexpr Bounds Below(double hi) { return {-kInf, hi, false, true}; }    // < hi
  static constexpr Bounds AtMost(double hi) { return {-kInf, hi, false, false}; }  // <= hi

  bool Contains(double v) const;  // false for NaN and ±inf
  std::string Describe() const;   // for --help: "in [1, 30]", "in (0, 1]", "> 0", ">= 0"
  std::string Expected() const;   // for messages: "a value from 1 to 30", "a value > 0"
};

// What Validate() throws for a bad field: std::invalid_argument whose what() is
// "<name>: <problem>", e.g. "MpcSettings.horizon: expected a value from 1 to 30, got 0".
// field() is the field's address, so that code which filled the field from an input (the
// command line, a config file) can report the problem against that input.
class InvalidSetting : public std::invalid_argument {
 public:
  InvalidSetting(const void* field, const std::string& name, const std::string& problem)
      : std::invalid_argument(name + ": " + problem), field_(field), problem_(problem) {}
  const void* field() const { return field_; }
  const std::string& problem() const { return problem_; }

 private:
  const void* field_;
  std::string problem_;
};

// Throws InvalidSetting(&field, name, "expected <bounds>, got <field>") unless the bounds
// contain the field. `name` is "<Struct>.<field>".
void RequireIn(const int& field, const Bounds& bounds, const char* name);
void RequireIn(const int64_t& field, const Bounds& bounds, const char* name);
void RequireIn(const double& field, const Bounds& bounds, const char* name);

// Throws InvalidSetting(&field, name, problem) unless `ok`: a check that involves other
// fields, reported against the one named.
template <class T>
void RequireField(bool ok, const T& field, const char* name, const std::string& problem) {
  if (!ok) throw InvalidSetting(&field, name, problem);
}

}  // namespace endocp

// Checks of option values whose messages say what was expected with readable bounds
// ("expected a value from 2 to 8, got 99"), in place of CLI::Range, PositiveNumber and
// NonNegativeNumber (whose bounds print as 0.000000 and a 310-digit DBL_MAX, and which
// let NaN through). They see each value's text, from the command line or a config file,
// before CLI11 converts it. ConfigRegistry adds FiniteNumber and IntegerOf<T> to every
// option of those types. Ranges of settings fields are checked by the settings' Validate
// (ConfigRegistry::Validate); Within checks the few options that fill no settings field.
#pragma once

#include <cstdint>

#include <CLI/CLI.hpp>

#include "common/bounds.h"

namespace endocp::cli {

// The largest integer TOML holds (integers are 64-bit signed). Unsigned options stop there
// too, from the command line as from a file, so every configuration --print-config writes
// is TOML that any TOML tool reads.
constexpr uint64_t kMaxTomlInteger = INT64_MAX;

// A number that is not NaN or infinite.
CLI::Validator FiniteNumber();

// A decimal integer that fits in T (int, int64_t or uint64_t, so "-1" is refused for
// uint64_t rather than wrapped; uint64_t up to kMaxTomlInteger; "1.5" is refused, never truncated). The text is rewritten without '+' and leading zeros, so
// that CLI11 (which reads "010" as octal) converts what was meant: add it with
// Option::transform, as Option::check would discard the rewrite.
template <class T>
CLI::Validator IntegerOf();

// An input file that exists and can be read (InputFileProblem's message otherwise), in
// place of CLI::ExistingFile: every command's input options say one thing, and exit 2.
CLI::Validator InputFile();

// A value inside `bounds`; --help shows the bounds.
CLI::Validator Within(const Bounds& bounds);

}  // namespace endocp::cli

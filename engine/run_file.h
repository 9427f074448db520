// The run file of `endocp reproduce` (docs/file_format.md, "Run files"): every writer of
// its schema in one place. The episode sets and predictors are copied from the journal's
// units; the methods' rows are written from the protocol's result.
#pragma once

#include <vector>

#include "engine/h5_output.h"
#include "engine/protocol.h"
#include "engine/protocol_units.h"

namespace endocp {

// Writes the whole run file into `out` (which the caller commits): the root attributes of
// `settings` and `result`, every unit of `units` in order (groups /sets/…, /predictors/…),
// then /methods/<name> for every method of `result`.
void WriteRunFile(H5Content& out, const ProtocolSettings& settings, const ProtocolResult& result,
                  const std::vector<protocol::UnitCopy>& units);

}  // namespace endocp

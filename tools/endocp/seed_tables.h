// How `endocp reproduce --seeds LIST` shows a seed study (engine/seed_study.h): every table
// as mean ± half-width beside the paper's value, and the --json document.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/protocol.h"
#include "engine/seed_study.h"

namespace endocp::cli {

// Every table as "mean ± half-width | paper", a '*' after the paper's value where it lies
// outside the interval.
void PrintSeedTables(const SeedSummary& s, int64_t test_episodes);

// --json of a multi-seed run (docs/json.md): "seeds", "aggregate" (every table's intervals)
// and "per_seed" (each seed's ReproduceJson).
nlohmann::ordered_json SeedStudyJson(const SeedSummary& s, const std::vector<ProtocolResult>& runs,
                                     const std::string& run_file);

}  // namespace endocp::cli

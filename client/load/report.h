// mapalign-load's report: count, requests/s, latency (fastest, slowest, average, p50, p90, p99),
// per status code and per method, as JSON (--json) and as text.
#pragma once

#include <nlohmann/json.hpp>
#include <vector>

#include "client/load/flags.h"
#include "client/load/payload.h"
#include "client/load/run.h"

namespace mapalign::load {

/// The report of a finished run.
nlohmann::json Report(const RunOptions& o, const std::vector<Payload>& payloads,
                      const Controller& c);

/// The report as text on stdout.
void Print(const nlohmann::json& j);

}  // namespace mapalign::load

#include "client/load/report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <numeric>
#include <string>

#include "absl/status/status.h"

namespace mapalign::load {
namespace {

// The canonical name of a gRPC code (absl's; the numbers are the same).
std::string CodeName(grpc::StatusCode c) {
  return absl::StatusCodeToString(static_cast<absl::StatusCode>(static_cast<int>(c)));
}

// Nearest-rank percentile of sorted values.
double Rank(const std::vector<double>& sorted, double q) {
  if (sorted.empty()) return 0.0;
  const auto k = static_cast<std::size_t>(std::ceil(q * static_cast<double>(sorted.size())));
  return sorted[std::clamp<std::size_t>(k, 1, sorted.size()) - 1];
}

nlohmann::json Latency(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const double avg = v.empty() ? 0.0 : std::accumulate(v.begin(), v.end(), 0.0) / v.size();
  return {{"fastest", v.empty() ? 0.0 : v.front()},
          {"slowest", v.empty() ? 0.0 : v.back()},
          {"average", avg},
          {"p50", Rank(v, 0.50)},
          {"p90", Rank(v, 0.90)},
          {"p99", Rank(v, 0.99)}};
}

nlohmann::json Group(const std::vector<const Record*>& rs) {
  std::vector<double> lat;
  std::map<std::string, long long> codes;
  for (const Record* r : rs) {
    lat.push_back(r->latency_ms);
    ++codes[CodeName(r->code)];
  }
  return {{"count", rs.size()}, {"latency_ms", Latency(lat)}, {"status_codes", codes}};
}

void PrintLatency(const char* label, const nlohmann::json& l) {
  std::printf("  %-10s fastest %.1f  slowest %.1f  average %.1f  p50 %.1f  p90 %.1f  p99 %.1f ms\n",
              label, l["fastest"].get<double>(), l["slowest"].get<double>(),
              l["average"].get<double>(), l["p50"].get<double>(), l["p90"].get<double>(),
              l["p99"].get<double>());
}

}  // namespace

nlohmann::json Report(const RunOptions& o, const std::vector<Payload>& payloads,
                      const Controller& c) {
  std::vector<const Record*> all, align, localize;
  std::map<std::string, std::vector<const Record*>> by_code;
  std::vector<double> queue, server_ms;
  long long with_hyp = 0, correct = 0, judged = 0;
  nlohmann::json errors = nlohmann::json::object();
  for (const Record& r : c.records()) {
    all.push_back(&r);
    (r.method == Method::kAlign ? align : localize).push_back(&r);
    by_code[CodeName(r.code)].push_back(&r);
    if (r.code == grpc::StatusCode::OK) {
      if (r.hypotheses > 0) ++with_hyp;
      if (r.correct) {
        ++judged;
        if (*r.correct) ++correct;
      }
      if (r.server_queue_ms >= 0) queue.push_back(r.server_queue_ms);
      if (r.server_align_ms >= 0) server_ms.push_back(r.server_align_ms);
    } else if (!errors.contains(CodeName(r.code))) {
      errors[CodeName(r.code)] = r.message;  // the first message of each code
    }
  }
  nlohmann::json j = Group(all);
  std::vector<std::size_t> sizes;
  for (const Payload& p : payloads) sizes.push_back(p.points);
  j["server"] = o.server;
  j["map_id"] = o.map_id;
  j["concurrency"] = o.concurrency;
  j["mix"] = {{"align", 1.0 - o.localize_share}, {"localize", o.localize_share}};
  j["submap_points"] = sizes;
  j["issued"] = c.issued();
  j["stopped_by"] = c.stopped_by();
  j["wall_s"] = c.wall_s();
  j["requests_per_s"] = c.wall_s() > 0 ? static_cast<double>(all.size()) / c.wall_s() : 0.0;
  j["ok"] = by_code.count("OK") ? by_code["OK"].size() : 0;
  j["failed"] = all.size() - j["ok"].get<std::size_t>();
  j["ok_with_hypotheses"] = with_hyp;
  if (o.truth) {
    j["truth"] = {{"judged", judged},
                  {"correct", correct},
                  {"tolerance_m", o.tol_translation},
                  {"tolerance_deg", o.tol_rotation_deg}};
  }
  j["methods"] = {{MethodName(Method::kAlign), Group(align)},
                  {MethodName(Method::kLocalize), Group(localize)}};
  nlohmann::json per_code = nlohmann::json::object();
  for (const auto& [code, rs] : by_code) per_code[code] = Group(rs)["latency_ms"];
  j["latency_ms_by_status"] = per_code;
  j["server_queue_ms"] = Latency(queue);
  j["server_align_ms"] = Latency(server_ms);
  j["first_error"] = errors;
  return j;
}

void Print(const nlohmann::json& j) {
  std::string sizes;
  for (const auto& s : j["submap_points"]) sizes += (sizes.empty() ? "" : ",") + s.dump();
  std::printf("mapalign-load: %s map %s, concurrency %d, align %.2f / localize %.2f, %s points\n",
              j["server"].get<std::string>().c_str(), j["map_id"].get<std::string>().c_str(),
              j["concurrency"].get<int>(), j["mix"]["align"].get<double>(),
              j["mix"]["localize"].get<double>(), sizes.c_str());
  std::printf("  count      %lld (issued %lld, stopped by %s) in %.2f s\n",
              j["count"].get<long long>(), j["issued"].get<long long>(),
              j["stopped_by"].get<std::string>().c_str(), j["wall_s"].get<double>());
  std::printf("  requests/s %.2f\n", j["requests_per_s"].get<double>());
  const auto& l = j["latency_ms"];
  std::printf("  fastest    %.1f ms\n  slowest    %.1f ms\n  average    %.1f ms\n",
              l["fastest"].get<double>(), l["slowest"].get<double>(), l["average"].get<double>());
  std::printf("  p50        %.1f ms\n  p90        %.1f ms\n  p99        %.1f ms\n",
              l["p50"].get<double>(), l["p90"].get<double>(), l["p99"].get<double>());
  std::printf("status codes:\n");
  for (const auto& [code, n] : j["status_codes"].items()) {
    std::printf("  %-20s %lld\n", code.c_str(), n.get<long long>());
  }
  std::printf("by status:\n");
  for (const auto& [code, lat] : j["latency_ms_by_status"].items()) {
    PrintLatency(code.c_str(), lat);
  }
  std::printf("by method:\n");
  for (const auto& [m, g] : j["methods"].items()) {
    if (g["count"].get<long long>() == 0) continue;
    std::printf("  %-10s %lld calls\n", m.c_str(), g["count"].get<long long>());
    PrintLatency("", g["latency_ms"]);
  }
  std::printf("answers: %lld OK with a hypothesis", j["ok_with_hypotheses"].get<long long>());
  if (j.contains("truth")) {
    std::printf(", %lld of %lld within %.2f m / %.1f deg of --truth",
                j["truth"]["correct"].get<long long>(), j["truth"]["judged"].get<long long>(),
                j["truth"]["tolerance_m"].get<double>(), j["truth"]["tolerance_deg"].get<double>());
  }
  std::printf("\n");
  for (const auto& [code, msg] : j["first_error"].items()) {
    std::printf("first %s: %s\n", code.c_str(), msg.get<std::string>().c_str());
  }
  std::fflush(stdout);
}

}  // namespace mapalign::load

// mapalign-load: an asynchronous load generator for mapalign-server (gRPC callback API). Keeps
// `--concurrency` Align / Localize calls in flight on one channel until `--requests` calls have
// completed or `--duration` has passed, then prints (and with --json writes) count, requests/s,
// latency (fastest, slowest, average, p50, p90, p99) and a count per status code. The parts, by
// concern, are in client/load/: flags, payloads, the run (controller and reactors), the report.
//
// Safety: only loopback targets unless --allow-remote; requests, duration, concurrency and the
// whole run's wall time are capped, and calls still running at the cap are cancelled.
#include <pcl/console/print.h>

#include <chrono>
#include <iostream>
#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "client/load/flags.h"
#include "client/load/payload.h"
#include "client/load/report.h"
#include "client/load/run.h"
#include "client/robot_client.h"
#include "core/util/file.h"
#include "core/util/version.h"
#include "tools/common/progress.h"

namespace mapalign::load {
namespace {

constexpr int kExitOk = 0;
constexpr int kExitInternal = 1;
constexpr int kExitBadInput = 2;
constexpr int kExitServer = 3;

int Fail(const absl::Status& s, int code) {
  std::cerr << "mapalign-load: " << s.message() << " [" << absl::StatusCodeToString(s.code())
            << "]\n";
  return code;
}

// Before the run: what the user can fix (unknown map, missing or refused token) is bad input (2);
// an unreachable, unready or failing server is 3.
int FailPreflight(const absl::Status& s) {
  switch (s.code()) {
    case absl::StatusCode::kInvalidArgument:
    case absl::StatusCode::kNotFound:
    case absl::StatusCode::kUnauthenticated:
    case absl::StatusCode::kPermissionDenied:
      return Fail(s, kExitBadInput);
    default:
      return Fail(s, kExitServer);
  }
}

int Main(int argc, char** argv) {
  pcl::console::setVerbosityLevel(pcl::console::L_ALWAYS);
  tools::CliRequest request = tools::CliRequest::kRun;
  auto o = ParseFlags(argc, argv, &request);
  if (!o.ok()) {
    const int code = Fail(o.status(), kExitBadInput);
    std::cerr << "(mapalign-load --help lists the options)\n";
    return code;
  }
  if (request == tools::CliRequest::kHelp) {
    std::cout << HelpText();
    return kExitOk;
  }
  if (request == tools::CliRequest::kVersion) {
    std::cout << mapalign::VersionLine("mapalign-load");
    return kExitOk;
  }
  auto payloads = MakePayloads(*o);
  if (!payloads.ok()) return Fail(payloads.status(), kExitBadInput);

  client::RobotClientOptions copts = o->connection;
  copts.timeout = std::chrono::milliseconds(10000);
  auto created = client::RobotClient::Create(o->server, copts);
  if (!created.ok()) return Fail(created.status(), kExitBadInput);
  client::RobotClient& rc = **created;
  if (o->wait_ready_s > 0) {
    const auto wait = std::chrono::milliseconds(static_cast<long long>(o->wait_ready_s * 1000));
    if (absl::Status s = rc.WaitForServing(wait); !s.ok()) return FailPreflight(s);
    auto info = rc.WaitForMap(o->map_id, wait);
    if (!info.ok()) return FailPreflight(info.status());
  }
  // The map must exist and be READY: a load run against nothing measures nothing.
  auto info = rc.GetMapInfo(o->map_id);
  if (!info.ok()) return FailPreflight(info.status());
  if (info->state() != v1::MAP_STATE_READY) {
    return Fail(absl::FailedPreconditionError(absl::StrCat("map '", o->map_id, "' is not READY")),
                kExitServer);
  }

  // The calls share the RobotClient's channel (plaintext or TLS) through its stub.
  Controller c(*o, &rc.alignment_stub(), *payloads);
  // On a terminal: calls done of those asked for (a --duration run has no total), and the rate.
  tools::Progress progress("mapalign-load", static_cast<double>(o->requests), "calls", !o->quiet);
  c.set_on_record([&progress](std::size_t done) { progress.Update(static_cast<double>(done)); });
  c.Run();
  progress.Finish();
  nlohmann::json j = Report(*o, *payloads, c);
  j["map_points"] = info->input_points();
  if (!o->quiet) Print(j);
  if (!o->json_path.empty()) {
    if (absl::Status s = WriteFileAtomically(o->json_path, j.dump(2) + "\n"); !s.ok()) {
      return Fail(s, kExitInternal);
    }
  }
  return kExitOk;
}

}  // namespace
}  // namespace mapalign::load

int main(int argc, char** argv) {
  try {
    return mapalign::load::Main(argc, argv);
  } catch (const std::exception& e) {
    std::cerr << "mapalign-load: internal error: " << e.what() << "\n";
    return 1;
  }
}

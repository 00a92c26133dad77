// mapalign-server: parses flags into ServerOptions and runs the server until SIGINT/SIGTERM.
#include <pcl/console/print.h>
#include <pthread.h>
#include <signal.h>
#include <spdlog/sinks/stdout_sinks.h>
#include <spdlog/spdlog.h>

#include <iostream>
#include <string>

#include "core/util/version.h"
#include "server/options.h"
#include "server/server.h"

int main(int argc, char** argv) {
  // Before any library starts a thread: SIGINT/SIGTERM stay blocked everywhere and RunServer takes
  // them with sigwait (a thread started with them unblocked would let the default action kill us).
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  bool help = false, version = false;
  auto options = mapalign::server::ParseServerFlags(argc, argv, &help, &version);
  if (help) {
    std::cout << mapalign::server::ServerUsage();
    return 0;
  }
  if (version) {  // the same version and commit as mapalign_build_info
    std::cout << mapalign::VersionLine("mapalign-server");
    return 0;
  }
  if (!options.ok()) {
    std::cerr << "mapalign-server: " << options.status().message() << "\n";
    return 2;
  }
  pcl::console::setVerbosityLevel(pcl::console::L_ALWAYS);
  auto logger = spdlog::stderr_logger_mt("mapalign-server");
  spdlog::set_default_logger(logger);
  spdlog::set_pattern("%Y-%m-%dT%H:%M:%S.%e %l %v");
  spdlog::set_level(spdlog::level::from_str(options->log_level));
  const absl::Status s = mapalign::server::RunServer(*options);
  if (!s.ok()) {
    spdlog::error("{}", std::string(s.message()));
    std::cerr << "mapalign-server: " << s.message() << "\n";
    const bool bad_input =
        s.code() == absl::StatusCode::kInvalidArgument || s.code() == absl::StatusCode::kNotFound;
    return bad_input ? 2 : 1;
  }
  return 0;
}

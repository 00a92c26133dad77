// Transport and identity end to end: the real mapalign-server on a loopback port with TLS, mutual
// TLS and bearer tokens, driven by RobotClient and the real mapalign-client. Certificates are made
// at test time with the openssl CLI (no key is committed).
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "client/robot_client.h"
#include "core/cloud/io.h"
#include "core/sim/scene.h"
#include "tests/test_paths.h"

namespace mapalign {
namespace {

constexpr char kRobotToken[] = "robot-token-0123456789abcdef";
constexpr char kOperatorToken[] = "operator-token-0123456789abcdef";

int Shell(const std::string& cmd) {
  const int status = std::system(cmd.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

std::string ReadAll(const std::string& path) {
  std::ifstream f(path);
  return std::string(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

struct CommandRun {
  int exit_code = -1;
  std::string out;
};

CommandRun RunCommand(const std::string& cmd) {
  CommandRun r;
  FILE* p = popen((cmd + " 2>&1").c_str(), "r");
  if (p == nullptr) return r;
  char buf[4096];
  std::size_t n;
  while ((n = fread(buf, 1, sizeof(buf), p)) > 0) r.out.append(buf, n);
  const int status = pclose(p);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

// A mapalign-server child process, stopped with SIGTERM.
class ServerProcess {
 public:
  ServerProcess(const std::string& dir, const std::vector<std::string>& args) {
    port_file_ = dir + "/port";
    std::filesystem::remove(port_file_);
    log_ = dir + "/server.log";
    std::filesystem::remove(log_);
    std::vector<std::string> argv = {
        MAPALIGN_SERVER_PATH, "--listen", "127.0.0.1:0", "--port-file", port_file_,
        "--workers",          "1"};
    argv.insert(argv.end(), args.begin(), args.end());
    pid_ = fork();
    if (pid_ == 0) {
      FILE* f = std::freopen(log_.c_str(), "a", stderr);
      (void)f;
      std::vector<char*> cargv;
      for (auto& a : argv) cargv.push_back(a.data());
      cargv.push_back(nullptr);
      execv(cargv[0], cargv.data());
      _exit(127);
    }
  }
  ~ServerProcess() { Stop(); }

  // The bound port once written (bounded wait), or 0 when the process exited first.
  int WaitForPort() {
    for (int i = 0; i < 3000; ++i) {
      std::ifstream f(port_file_);
      int port = 0;
      if (f >> port && port > 0) return port;
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        exit_code_ = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
        pid_ = -1;
        return 0;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return 0;
  }
  // Waits (bounded) for the process to exit by itself; its exit code, or -2 when still running.
  int WaitExit() {
    for (int i = 0; i < 1500 && pid_ > 0; ++i) {
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        exit_code_ = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
        pid_ = -1;
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return pid_ > 0 ? -2 : exit_code_;
  }
  int Stop() {
    if (pid_ <= 0) return exit_code_;
    kill(pid_, SIGTERM);
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
    exit_code_ = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    return exit_code_;
  }
  std::string Log() const { return ReadAll(log_); }

 private:
  std::string port_file_, log_;
  pid_t pid_ = -1;
  int exit_code_ = -1;
};

class SecurityE2eTest : public ::testing::Test {
 protected:
  // One set of certificates for the suite: a CA, a server certificate for 127.0.0.1/localhost and
  // a client certificate it signed, and a second ("rogue") CA with a client certificate of its own.
  static void SetUpTestSuite() {
    dir_ = new std::string(::testing::TempDir() + "/mapalign_sec_" + std::to_string(::getpid()));
    std::filesystem::remove_all(*dir_);
    std::filesystem::create_directories(*dir_);
    const std::string d = *dir_;
    ASSERT_EQ(Shell("openssl version > /dev/null"), 0)
        << "the openssl CLI is needed (scripts/install-deps.sh installs it)";
    auto ok = [](const std::string& cmd) {
      const int rc = Shell(cmd + " > /dev/null 2>&1");
      EXPECT_EQ(rc, 0) << cmd;
      return rc == 0;
    };
    std::ofstream(d + "/server.ext") << "subjectAltName=DNS:localhost,IP:127.0.0.1\n"
                                     << "basicConstraints=CA:FALSE\n"
                                     << "extendedKeyUsage=serverAuth\n";
    std::ofstream(d + "/client.ext") << "basicConstraints=CA:FALSE\n"
                                     << "extendedKeyUsage=clientAuth\n";
    const std::string ec = " -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes ";
    for (const std::string ca : {"ca", "rogue"}) {
      ASSERT_TRUE(ok("openssl req -x509" + ec + "-keyout " + d + "/" + ca + ".key -out " + d + "/" +
                     ca + ".pem -days 2 -subj /CN=mapalign-test-" + ca));
    }
    auto leaf = [&](const std::string& name, const std::string& ca, const std::string& ext,
                    const std::string& cn) {
      return ok("openssl req" + ec + "-keyout " + d + "/" + name + ".key -out " + d + "/" + name +
                ".csr -subj /CN=" + cn) &&
             ok("openssl x509 -req -in " + d + "/" + name + ".csr -CA " + d + "/" + ca +
                ".pem -CAkey " + d + "/" + ca + ".key -CAcreateserial -days 2 -out " + d + "/" +
                name + ".pem -extfile " + d + "/" + ext);
    };
    ASSERT_TRUE(leaf("server", "ca", "server.ext", "localhost"));
    ASSERT_TRUE(leaf("client", "ca", "client.ext", "robot1"));
    ASSERT_TRUE(leaf("intruder", "rogue", "client.ext", "robot1"));
    std::ofstream(d + "/tokens.txt") << "# test tokens\n"
                                     << kRobotToken << " robot1 robot\n"
                                     << kOperatorToken << "\tops  operator\n";
    std::ofstream(d + "/robot.token") << kRobotToken << "\n";

    SceneParams p;
    p.extent = 30.0;
    p.objects = 40;
    p.layout_seed = 11;
    auto map = MakeStructuredScene(p);
    ASSERT_TRUE(map.ok());
    map_ = new CloudPtr(*map);
    p.noise_seed = 9;
    p.crop_centre = Eigen::Vector2d(2, -1);
    p.crop_radius = 10.0;
    auto sub = MakeStructuredScene(p);
    ASSERT_TRUE(sub.ok());
    sub_ = new CloudPtr(*sub);
    ASSERT_TRUE(SavePcd(d + "/sub.pcd", **sub_).ok());
  }
  static void TearDownTestSuite() {
    std::filesystem::remove_all(*dir_);
    delete dir_;
    delete map_;
    delete sub_;
  }

  static std::string F(const std::string& name) { return *dir_ + "/" + name; }

  static std::vector<std::string> TlsArgs(bool mtls) {
    std::vector<std::string> a = {"--tls-cert",    F("server.pem"), "--tls-key",
                                  F("server.key"), "--tokens",      F("tokens.txt")};
    if (mtls) a.insert(a.end(), {"--tls-client-ca", F("ca.pem")});
    return a;
  }

  static client::RobotClientOptions Opts(const std::string& token, bool client_cert = false,
                                         const std::string& cert = "client") {
    client::RobotClientOptions o;
    o.timeout = std::chrono::seconds(60);
    o.ca = F("ca.pem");
    o.token = token;
    if (client_cert) {
      o.cert = F(cert + ".pem");
      o.key = F(cert + ".key");
    }
    return o;
  }

  static std::unique_ptr<client::RobotClient> Make(int port, client::RobotClientOptions o) {
    auto c = client::RobotClient::Create("127.0.0.1:" + std::to_string(port), std::move(o));
    EXPECT_TRUE(c.ok()) << c.status();
    return c.ok() ? std::move(*c) : nullptr;
  }

  CommandRun Cli(int port, const std::string& args) {
    return RunCommand(std::string(MAPALIGN_CLIENT_PATH) +
                      " --server 127.0.0.1:" + std::to_string(port) + " " + args);
  }

  static std::string* dir_;
  static CloudPtr* map_;
  static CloudPtr* sub_;
};

std::string* SecurityE2eTest::dir_ = nullptr;
CloudPtr* SecurityE2eTest::map_ = nullptr;
CloudPtr* SecurityE2eTest::sub_ = nullptr;

TEST_F(SecurityE2eTest, StartRefusesMissingSecurityAndBadFiles) {
  struct Case {
    std::vector<std::string> args;
    std::string expect;  // in the log
  };
  std::ofstream(F("bad_role.txt")) << "abcdefghijklmnopqrstu robot9 admin\n";
  std::ofstream(F("dup.txt")) << kRobotToken << " a robot\n" << kRobotToken << " b operator\n";
  std::ofstream(F("fields.txt")) << "# ok\n\n" << kRobotToken << " robot1\n";
  const std::vector<Case> cases = {
      {{}, "--insecure"},
      {{"--tls-cert", F("server.pem"), "--tls-key", F("server.key")}, "--insecure"},
      {{"--tokens", F("tokens.txt")}, "--insecure"},
      {{"--insecure", "--tokens", F("bad_role.txt")}, "line 1: the role is"},
      {{"--insecure", "--tokens", F("dup.txt")}, "line 2: this token appears twice"},
      {{"--insecure", "--tokens", F("fields.txt")}, "line 3: expected 'TOKEN ROBOT_ID ROLE'"},
      {{"--insecure", "--tokens", F("missing.txt")}, "cannot read the token file"},
      {{"--tls-cert", F("server.pem"), "--tls-key", F("client.key"), "--tokens", F("tokens.txt")},
       "does not match the certificate"},
      {{"--tls-cert", F("tokens.txt"), "--tls-key", F("server.key"), "--tokens", F("tokens.txt")},
       "not a PEM certificate"},
  };
  for (const Case& c : cases) {
    ServerProcess server(*dir_, c.args);
    EXPECT_EQ(server.WaitExit(), 2) << c.expect << "\n" << server.Log();
    EXPECT_NE(server.Log().find(c.expect), std::string::npos) << server.Log();
  }
  // --insecure starts, with a warning.
  ServerProcess insecure(*dir_, {"--insecure"});
  ASSERT_GT(insecure.WaitForPort(), 0) << insecure.Log();
  EXPECT_EQ(insecure.Stop(), 0);
  EXPECT_NE(insecure.Log().find("INSECURE: plaintext"), std::string::npos) << insecure.Log();
  EXPECT_NE(insecure.Log().find("INSECURE: no --tokens"), std::string::npos) << insecure.Log();
}

TEST_F(SecurityE2eTest, TlsWithTokens) {
  ServerProcess server(*dir_, TlsArgs(false));
  const int port = server.WaitForPort();
  ASSERT_GT(port, 0) << server.Log();

  // Health is open: no token needed (but TLS is).
  auto anonymous = Make(port, Opts(""));
  ASSERT_NE(anonymous, nullptr);
  ASSERT_TRUE(anonymous->WaitForServing(std::chrono::seconds(30)).ok()) << server.Log();
  EXPECT_EQ(anonymous->ListMaps().status().code(), absl::StatusCode::kUnauthenticated);

  auto wrong = Make(port, Opts("robot-token-0123456789abcdeX"));  // last character differs
  EXPECT_EQ(wrong->ListMaps().status().code(), absl::StatusCode::kUnauthenticated);
  EXPECT_EQ(wrong->UploadMap("m", **map_).status().code(), absl::StatusCode::kUnauthenticated);
  EXPECT_EQ(wrong->Align("m", **sub_).status().code(), absl::StatusCode::kUnauthenticated);

  auto robot = Make(port, Opts(kRobotToken));
  auto op = Make(port, Opts(kOperatorToken));
  // A robot may not load or upload maps.
  EXPECT_EQ(robot->UploadMap("m", **map_).status().code(), absl::StatusCode::kPermissionDenied);
  EXPECT_EQ(robot->LoadMap("m", F("sub.pcd")).status().code(), absl::StatusCode::kPermissionDenied);
  auto none = robot->GetMapInfo("m");
  EXPECT_EQ(none.status().code(), absl::StatusCode::kNotFound);  // nothing was created

  // The operator may; the robot then lists and aligns.
  auto up = op->UploadMap("m", **map_);
  ASSERT_TRUE(up.ok()) << up.status();
  auto ready = robot->WaitForMap("m", std::chrono::minutes(3));
  ASSERT_TRUE(ready.ok()) << ready.status();
  ASSERT_EQ(ready->state(), v1::MAP_STATE_READY) << ready->error();
  auto maps = robot->ListMaps();
  ASSERT_TRUE(maps.ok()) << maps.status();
  EXPECT_EQ(maps->size(), 1u);
  auto aligned = robot->Align("m", **sub_);
  ASSERT_TRUE(aligned.ok()) << aligned.status();
  EXPECT_FALSE(aligned->hypotheses.empty());

  // A plaintext client cannot talk to a TLS server, nor a client trusting another CA.
  auto plain = client::RobotClient::Connect("127.0.0.1:" + std::to_string(port), Opts(kRobotToken));
  EXPECT_EQ(plain->ListMaps().status().code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(plain->IsServing().status().code(), absl::StatusCode::kUnavailable);
  auto other_ca_opts = Opts(kRobotToken);
  other_ca_opts.ca = F("rogue.pem");
  auto other_ca = Make(port, other_ca_opts);
  EXPECT_EQ(other_ca->ListMaps().status().code(), absl::StatusCode::kUnavailable);

  // The command-line client: token file and CA; without a token it exits 2 (fix your input).
  const CommandRun ok =
      Cli(port, "--ca " + F("ca.pem") + " --token-file " + F("robot.token") + " maps --json");
  EXPECT_EQ(ok.exit_code, 0) << ok.out;
  EXPECT_NE(ok.out.find("\"READY\""), std::string::npos) << ok.out;
  const CommandRun no_token = Cli(port, "--ca " + F("ca.pem") + " maps");
  EXPECT_EQ(no_token.exit_code, 2) << no_token.out;
  EXPECT_NE(no_token.out.find("UNAUTHENTICATED"), std::string::npos) << no_token.out;
  // The environment's server and token file stand in for the flags; the flags override them.
  const std::string client = std::string(" ") + MAPALIGN_CLIENT_PATH + " --ca " + F("ca.pem");
  const std::string address = "127.0.0.1:" + std::to_string(port);
  const CommandRun by_env =
      RunCommand("MAPALIGN_SERVER=" + address + " MAPALIGN_TOKEN_FILE=" + F("robot.token") +
                 client + " maps --json");
  EXPECT_EQ(by_env.exit_code, 0) << by_env.out;
  EXPECT_NE(by_env.out.find("\"READY\""), std::string::npos) << by_env.out;
  const CommandRun flags_win =
      RunCommand("MAPALIGN_SERVER=127.0.0.1:1 MAPALIGN_TOKEN_FILE=" + F("missing.token") + client +
                 " --server " + address + " --token-file " + F("robot.token") + " maps");
  EXPECT_EQ(flags_win.exit_code, 0) << flags_win.out;
  const CommandRun bad_env_file =
      RunCommand("MAPALIGN_SERVER=" + address + " MAPALIGN_TOKEN_FILE=" + F("missing.token") +
                 client + " maps");
  EXPECT_EQ(bad_env_file.exit_code, 2) << bad_env_file.out;
  EXPECT_NE(bad_env_file.out.find("missing.token"), std::string::npos) << bad_env_file.out;
  const CommandRun forbidden = Cli(port, "load --map-id x --path " + F("sub.pcd") + " --ca " +
                                             F("ca.pem") + " --token " + kRobotToken);
  EXPECT_EQ(forbidden.exit_code, 2) << forbidden.out;
  EXPECT_NE(forbidden.out.find("PERMISSION_DENIED"), std::string::npos) << forbidden.out;
  const CommandRun plain_cli = Cli(port, std::string("--token ") + kRobotToken + " maps");
  EXPECT_EQ(plain_cli.exit_code, 3) << plain_cli.out;  // UNAVAILABLE: no TLS handshake

  EXPECT_EQ(server.Stop(), 0) << server.Log();
  // The log names the robot and never a token.
  const std::string log = server.Log();
  EXPECT_NE(log.find("robot_id=robot1"), std::string::npos) << log;
  EXPECT_EQ(log.find(kRobotToken), std::string::npos);
  EXPECT_EQ(log.find(kOperatorToken), std::string::npos);
}

TEST_F(SecurityE2eTest, MutualTlsRefusesUnknownClientCertificates) {
  ServerProcess server(*dir_, TlsArgs(true));
  const int port = server.WaitForPort();
  ASSERT_GT(port, 0) << server.Log();
  auto good = Make(port, Opts(kRobotToken, true, "client"));
  ASSERT_NE(good, nullptr);
  ASSERT_TRUE(good->WaitForServing(std::chrono::seconds(30)).ok()) << server.Log();
  auto maps = good->ListMaps();
  EXPECT_TRUE(maps.ok()) << maps.status();
  // A certificate from another CA, or none, fails the handshake: not even health answers.
  auto intruder = Make(port, Opts(kRobotToken, true, "intruder"));
  EXPECT_EQ(intruder->ListMaps().status().code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(intruder->IsServing().status().code(), absl::StatusCode::kUnavailable);
  auto no_cert = Make(port, Opts(kRobotToken, false));
  EXPECT_EQ(no_cert->ListMaps().status().code(), absl::StatusCode::kUnavailable);
  // A valid certificate still needs a valid token.
  auto cert_only = Make(port, Opts("", true, "client"));
  EXPECT_EQ(cert_only->ListMaps().status().code(), absl::StatusCode::kUnauthenticated);
  const CommandRun cli =
      Cli(port, "--ca " + F("ca.pem") + " --cert " + F("client.pem") + " --key " + F("client.key") +
                    " --token " + kRobotToken + " maps");
  EXPECT_EQ(cli.exit_code, 0) << cli.out;
  EXPECT_EQ(server.Stop(), 0) << server.Log();
}

}  // namespace
}  // namespace mapalign

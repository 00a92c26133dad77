// Test helper: scrapes a Prometheus /metrics endpoint on 127.0.0.1 over plain HTTP and reads the
// samples of the text exposition format.
#pragma once

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstdlib>
#include <map>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"

namespace mapalign::scrape {

/// One sample line: `name{labels} value`.
struct Sample {
  std::string name;
  std::map<std::string, std::string> labels;
  double value = 0.0;
};

/// The samples of one scrape.
class Scrape {
 public:
  /// GET http://127.0.0.1:port/metrics. Errors: UNAVAILABLE when it cannot connect or the answer
  /// is not HTTP 200, INVALID_ARGUMENT for a line that is not a sample.
  static absl::StatusOr<Scrape> Get(int port) {
    const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
    if (fd < 0) return absl::UnavailableError("socket");
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_port = htons(static_cast<std::uint16_t>(port));
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) {
      ::close(fd);
      return absl::UnavailableError(absl::StrCat("cannot connect to 127.0.0.1:", port));
    }
    const std::string request = "GET /metrics HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n";
    if (::send(fd, request.data(), request.size(), 0) != static_cast<ssize_t>(request.size())) {
      ::close(fd);
      return absl::UnavailableError("send");
    }
    std::string response;
    char buf[8192];
    for (ssize_t n; (n = ::recv(fd, buf, sizeof(buf), 0)) > 0;) response.append(buf, n);
    ::close(fd);
    const std::size_t body = response.find("\r\n\r\n");
    if (response.rfind("HTTP/1.", 0) != 0 || response.find(" 200 ") > response.find("\r\n") ||
        body == std::string::npos) {
      return absl::UnavailableError(
          absl::StrCat("not an HTTP 200 answer: ", response.substr(0, 80)));
    }
    return Parse(response.substr(body + 4));
  }

  /// The samples of a text exposition. Errors: INVALID_ARGUMENT for a malformed line.
  static absl::StatusOr<Scrape> Parse(const std::string& text) {
    Scrape s;
    std::size_t at = 0;
    while (at < text.size()) {
      std::size_t end = text.find('\n', at);
      if (end == std::string::npos) end = text.size();
      const std::string line = text.substr(at, end - at);
      at = end + 1;
      if (line.rfind("# TYPE ", 0) == 0) {
        const std::size_t space = line.find(' ', 7);
        if (space == std::string::npos) return absl::InvalidArgumentError("bad TYPE: " + line);
        s.types[line.substr(7, space - 7)] = line.substr(space + 1);
        continue;
      }
      if (line.empty() || line[0] == '#') continue;
      Sample sample;
      std::size_t i = line.find_first_of("{ ");
      if (i == std::string::npos) return absl::InvalidArgumentError("no value: " + line);
      sample.name = line.substr(0, i);
      if (line[i] == '{') {
        ++i;
        while (i < line.size() && line[i] != '}') {
          const std::size_t eq = line.find("=\"", i);
          if (eq == std::string::npos) return absl::InvalidArgumentError("bad label: " + line);
          const std::string key = line.substr(i, eq - i);
          std::string value;
          std::size_t j = eq + 2;
          for (; j < line.size() && line[j] != '"'; ++j) {
            if (line[j] == '\\' && j + 1 < line.size()) {
              ++j;
              value += line[j] == 'n' ? '\n' : line[j];
            } else {
              value += line[j];
            }
          }
          if (j >= line.size()) return absl::InvalidArgumentError("open label: " + line);
          sample.labels[key] = value;
          i = j + 1;
          if (i < line.size() && line[i] == ',') ++i;
        }
        if (i >= line.size()) return absl::InvalidArgumentError("open labels: " + line);
        ++i;  // '}'
      }
      const std::string number = line.substr(i);
      char* stop = nullptr;
      sample.value = std::strtod(number.c_str(), &stop);
      if (stop == number.c_str()) return absl::InvalidArgumentError("bad value: " + line);
      s.samples.push_back(std::move(sample));
    }
    return s;
  }

  /// The sum of the samples named `name` whose labels include `labels` (0 when there are none).
  double Sum(const std::string& name, const std::map<std::string, std::string>& labels = {}) const {
    double sum = 0.0;
    for (const Sample& s : Matching(name, labels)) sum += s.value;
    return sum;
  }

  /// The samples named `name` whose labels include `labels`.
  std::vector<Sample> Matching(const std::string& name,
                               const std::map<std::string, std::string>& labels = {}) const {
    std::vector<Sample> out;
    for (const Sample& s : samples) {
      if (s.name != name) continue;
      bool all = true;
      for (const auto& [k, v] : labels) {
        auto it = s.labels.find(k);
        all = all && it != s.labels.end() && it->second == v;
      }
      if (all) out.push_back(s);
    }
    return out;
  }

  std::vector<Sample> samples;
  std::map<std::string, std::string> types;  ///< family name -> counter, gauge, histogram, ...
};

}  // namespace mapalign::scrape

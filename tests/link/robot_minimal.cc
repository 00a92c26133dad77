// The smallest robot-side program: links mapalign::client alone (tests/link/CMakeLists.txt), lists
// the server's maps and aligns a few points given as packed xyz. It shows what a robot's own build
// needs: the client headers compile without PCL or OctoMap, and check_no_pcl.sh checks the binary.
#include <cstdio>
#include <vector>

#include "client/robot_client.h"

#if defined(PCL_VERSION) || defined(OCTOMAP_TYPES_H)
#error "the robot-side client headers must not pull in PCL or OctoMap"
#endif

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s HOST:PORT\n", argv[0]);
    return 2;
  }
  mapalign::client::RobotClientOptions options;
  options.timeout = std::chrono::milliseconds(2000);
  options.retry.max_attempts = 1;
  auto client = mapalign::client::RobotClient::Create(argv[1], options);
  if (!client.ok()) {
    std::printf("connect: %s\n", client.status().ToString().c_str());
    return 1;
  }
  auto maps = (*client)->ListMaps();
  if (!maps.ok()) {
    std::printf("ListMaps: %s\n", maps.status().ToString().c_str());
    return 1;
  }
  std::printf("%zu maps\n", maps->size());
  if (maps->empty()) return 0;
  // A 1 m grid of points on a plane: enough to exercise the call, not to register.
  std::vector<Eigen::Vector3f> points;
  for (int i = 0; i < 20; ++i) {
    for (int j = 0; j < 20; ++j) points.emplace_back(0.1f * i, 0.1f * j, 0.0f);
  }
  auto reply = (*client)->Align(maps->front().map_id(), points);
  if (!reply.ok()) {
    std::printf("Align: %s\n", reply.status().ToString().c_str());
    return 1;
  }
  std::printf("%zu hypotheses\n", reply->hypotheses.size());
  return 0;
}

#include "client/fusion_cmd.h"

#include <octomap/OcTree.h>

#include <cmath>
#include <cstdio>
#include <iostream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_split.h"
#include "core/util/file.h"

namespace mapalign::client {
namespace {

absl::StatusOr<std::optional<Eigen::AlignedBox3d>> ParseBox(const tools::Args& a) {
  auto text = a.Get("bbox");
  if (!text) return std::optional<Eigen::AlignedBox3d>();
  std::vector<std::string> parts = absl::StrSplit(*text, ',');
  double v[6];
  if (parts.size() != 6) {
    return absl::InvalidArgumentError("--bbox: expected minx,miny,minz,maxx,maxy,maxz");
  }
  for (int i = 0; i < 6; ++i) {
    if (!absl::SimpleAtod(parts[i], &v[i]) || !std::isfinite(v[i])) {
      return absl::InvalidArgumentError("--bbox: '" + parts[i] + "' is not a number");
    }
  }
  const Eigen::Vector3d lo(v[0], v[1], v[2]), hi(v[3], v[4], v[5]);
  if ((lo.array() > hi.array()).any()) {
    return absl::InvalidArgumentError("--bbox: min must not exceed max on any axis");
  }
  return std::optional<Eigen::AlignedBox3d>(Eigen::AlignedBox3d(lo, hi));
}

nlohmann::json BoxJson(const v1::BoundingBox& b) {
  return {b.min_x(), b.min_y(), b.min_z(), b.max_x(), b.max_y(), b.max_z()};
}

// `bytes` into `path`, whole or not at all (a planner reading the picture never sees half of it).
// Errors: INVALID_ARGUMENT (the user's path to fix) when it cannot be written.
absl::Status WriteFile(const std::string& path, const std::string& bytes) {
  absl::Status s = WriteFileAtomically(path, bytes);
  if (!s.ok()) return absl::InvalidArgumentError(s.message());
  return absl::OkStatus();
}

int OctoMap(RobotClient& client, const std::string& id, const tools::Args& a,
            const std::function<int(const absl::Status&, bool)>& fail) {
  if (!a.Has("out")) return fail(absl::InvalidArgumentError("--out FILE.bt is required"), false);
  auto box = ParseBox(a);
  if (!box.ok()) return fail(box.status(), false);
  OctoMapCall call;
  call.bbox = *box;
  if (a.Has("known-version")) {
    auto v = a.GetInt("known-version", 0);
    if (!v.ok() || *v < 0) {
      return fail(absl::InvalidArgumentError("--known-version must be an integer >= 0"), false);
    }
    call.known_version = static_cast<std::uint64_t>(*v);
  }
  auto reply = client.GetOctoMapToFile(id, *a.Get("out"), call);
  if (!reply.ok()) {
    // A local file that cannot be written is the user's to fix.
    return fail(reply.status(), reply.status().code() != absl::StatusCode::kInternal);
  }
  const v1::OctoMapHeader& h = reply->header;
  // Check what arrived with OctoMap's own reader.
  std::size_t leaves_read = 0;
  if (!h.up_to_date()) {
    std::istringstream in(reply->bt);
    octomap::OcTree tree(h.resolution());
    if (!tree.readBinary(in)) {
      return fail(absl::DataLossError("octomap cannot read the received .bt"), true);
    }
    leaves_read = tree.getNumLeafNodes();
    if (leaves_read != h.leaf_nodes()) {
      return fail(absl::DataLossError("the received .bt has another leaf count than announced"),
                  true);
    }
  }
  if (a.Has("json")) {
    nlohmann::json j = {{"map_id", h.map_id()},
                        {"version", h.version()},
                        {"uid", h.uid()},
                        {"up_to_date", h.up_to_date()},
                        {"resolution", h.resolution()},
                        {"bytes", reply->bt.size()},
                        {"leaf_nodes", h.leaf_nodes()},
                        {"robot_voxels", h.robot_voxels()},
                        {"chunks", reply->chunks},
                        {"round_trip_ms", reply->round_trip_ms},
                        {"offset", {h.offset_x(), h.offset_y(), h.offset_z()}},
                        {"path", h.up_to_date() ? "" : *a.Get("out")}};
    if (h.has_bbox()) j["bbox"] = BoxJson(h.bbox());
    std::cout << j.dump() << "\n";
  } else if (h.up_to_date()) {
    std::printf("map %s: version %llu is current; nothing written\n", h.map_id().c_str(),
                static_cast<unsigned long long>(h.version()));
  } else {
    std::printf(
        "wrote %s: %zu bytes, version %llu, %llu leaves (read back: %zu), %.2f m voxels, "
        "%llu robot voxels, %.1f ms\n",
        a.Get("out")->c_str(), reply->bt.size(), static_cast<unsigned long long>(h.version()),
        static_cast<unsigned long long>(h.leaf_nodes()), leaves_read, h.resolution(),
        static_cast<unsigned long long>(h.robot_voxels()), reply->round_trip_ms);
  }
  return 0;
}

int Traversability(RobotClient& client, const std::string& id, const tools::Args& a,
                   const std::function<int(const absl::Status&, bool)>& fail) {
  auto box = ParseBox(a);
  if (!box.ok()) return fail(box.status(), false);
  TraversabilityCall call;
  call.bbox = *box;
  struct Opt {
    const char* flag;
    double* out;
  };
  for (const Opt& o :
       {Opt{"cell-size", &call.params.cell_size}, Opt{"max-slope", &call.params.max_slope_deg},
        Opt{"max-step", &call.params.max_step}, Opt{"max-roughness", &call.params.max_roughness},
        Opt{"robot-height", &call.params.robot_height}}) {
    auto v = a.GetDouble(o.flag, *o.out);
    if (!v.ok()) return fail(v.status(), false);
    if (!(*v > 0))
      return fail(absl::InvalidArgumentError(std::string("--") + o.flag + " must be > 0"), false);
    *o.out = *v;
  }
  auto ppc = a.GetInt("pixels-per-cell", 4);
  if (!ppc.ok() || *ppc < 1 || *ppc > 64) {
    return fail(absl::InvalidArgumentError("--pixels-per-cell must be 1..64"), false);
  }
  call.png_pixels_per_cell = static_cast<int>(*ppc);
  call.want_png = a.Has("png");
  call.want_source_png = a.Has("source-png");
  auto reply = client.GetTraversability(id, call);
  if (!reply.ok()) return fail(reply.status(), true);
  if (call.want_png) {
    if (absl::Status s = WriteFile(*a.Get("png"), reply->png); !s.ok()) return fail(s, false);
  }
  if (call.want_source_png) {
    if (absl::Status s = WriteFile(*a.Get("source-png"), reply->source_png); !s.ok()) {
      return fail(s, false);
    }
  }
  const TraversabilityGrid& g = reply->grid;
  const std::size_t t = g.Count(CellClass::kTraversable), n = g.Count(CellClass::kNotTraversable),
                    u = g.Count(CellClass::kUnknown);
  if (a.Has("json")) {
    // Rows from the top (+y) down: T traversable, N not traversable, ? unknown.
    nlohmann::json rows = nlohmann::json::array();
    for (int iy = g.height - 1; iy >= 0; --iy) {
      std::string row(static_cast<std::size_t>(g.width), '?');
      for (int ix = 0; ix < g.width; ++ix) {
        const CellClass c = g.at(ix, iy).cls;
        row[static_cast<std::size_t>(ix)] = c == CellClass::kTraversable      ? 'T'
                                            : c == CellClass::kNotTraversable ? 'N'
                                                                              : '?';
      }
      rows.push_back(row);
    }
    nlohmann::json j = {{"map_id", id},
                        {"version", g.version},
                        {"uid", reply->uid},
                        {"origin", {g.origin.x(), g.origin.y()}},
                        {"cell_size", g.cell_size},
                        {"width", g.width},
                        {"height", g.height},
                        {"traversable", t},
                        {"not_traversable", n},
                        {"unknown", u},
                        {"params",
                         {{"max_slope_deg", g.params.max_slope_deg},
                          {"max_step", g.params.max_step},
                          {"max_roughness", g.params.max_roughness},
                          {"robot_height", g.params.robot_height}}},
                        {"rows", rows}};
    if (call.want_png) j["png"] = *a.Get("png");
    if (call.want_source_png) j["source_png"] = *a.Get("source-png");
    std::cout << j.dump() << "\n";
  } else {
    std::printf(
        "map %s version %llu: %d x %d cells of %.2f m from (%.2f, %.2f): %zu traversable, "
        "%zu not traversable, %zu unknown\n",
        id.c_str(), static_cast<unsigned long long>(g.version), g.width, g.height, g.cell_size,
        g.origin.x(), g.origin.y(), t, n, u);
  }
  return 0;
}

int Watch(RobotClient& client, const std::string& id, const tools::Args& a,
          const std::function<int(const absl::Status&, bool)>& fail) {
  auto max = a.GetInt("max-updates", 0);
  if (!max.ok() || *max < 0) {
    return fail(absl::InvalidArgumentError("--max-updates must be an integer >= 0"), false);
  }
  const bool json = a.Has("json");
  const absl::Status s = client.WatchOctoMap(
      id,
      [&](const v1::OctoMapUpdate& u) {
        if (json) {
          nlohmann::json j = {{"version", u.version()},
                              {"uid", u.uid()},
                              {"initial", u.initial()},
                              {"points", u.points()}};
          if (u.has_changed()) j["changed"] = BoxJson(u.changed());
          std::cout << j.dump() << std::endl;
        } else if (u.initial()) {
          std::printf("version %llu (current)\n", static_cast<unsigned long long>(u.version()));
        } else {
          const auto& b = u.changed();
          std::printf("version %llu: %llu points, changed [%.1f %.1f %.1f] - [%.1f %.1f %.1f]\n",
                      static_cast<unsigned long long>(u.version()),
                      static_cast<unsigned long long>(u.points()), b.min_x(), b.min_y(), b.min_z(),
                      b.max_x(), b.max_y(), b.max_z());
        }
        std::fflush(stdout);
        return true;
      },
      static_cast<std::uint64_t>(*max));
  if (!s.ok()) return fail(s, true);
  return 0;
}

}  // namespace

bool IsFusionCommand(const std::string& cmd) {
  return cmd == "octomap" || cmd == "traversability" || cmd == "watch";
}

std::vector<tools::CommandSpec> FusionCommandSpecs() {
  const tools::OptionSpec id{"map-id", "ID", "the map (required)"};
  const tools::OptionSpec json{"json", "", "one JSON object on stdout"};
  const tools::OptionSpec bbox{"bbox", "BOX",
                               "minx,miny,minz,maxx,maxy,maxz: only this box (fused-map frame)"};
  return {
      {"octomap",
       "the fused OctoMap (UAV map + registered scans) as a .bt file",
       "Writes the fused OctoMap, or a box of it, checked with OctoMap's reader; with the\n"
       "current --known-version nothing is sent or written.",
       "mapalign-client octomap --map-id site --out fused.bt",
       {id,
        {"out", "FILE", "the .bt file to write (required)"},
        bbox,
        {"known-version", "V", "the version the caller has: unchanged, nothing is sent"},
        json}},
      {"traversability",
       "the 2.5D traversability grid of the fused map",
       "The grid as a PNG (green traversable, red not, grey unknown) and, with --source-png,\n"
       "which source saw each cell (UAV blue, robot orange); --json adds the classes as rows\n"
       "(T/N/?).",
       "mapalign-client traversability --map-id site --png trav.png",
       {id,
        {"png", "FILE", "write the grid as a PNG"},
        {"source-png", "FILE", "write the cells' sources as a PNG"},
        bbox,
        {"cell-size", "M", "grid cell edge [m] (default 0.4)"},
        {"max-slope", "DEG", "steepest slope the robot climbs [deg] (default 25)"},
        {"max-step", "M", "highest step between neighbouring cells [m] (default 0.3)"},
        {"max-roughness", "M", "RMS deviation from the local plane tolerated [m] (default 0.15)"},
        {"robot-height", "M", "clearance needed under an overhang [m] (default 1)"},
        {"pixels-per-cell", "N", "PNG pixels per cell, 1..64 (default 4)"},
        json}},
      {"watch",
       "prints the fused map's version and changed box at each update",
       "Prints the fused map's version and the box changed by each update as they happen.",
       "mapalign-client watch --map-id site --max-updates 3",
       {id, {"max-updates", "N", "stop after N updates (default 0: never)"}, json}}};
}

int RunFusionCommand(RobotClient& client, const std::string& cmd, const std::string& id,
                     const tools::Args& a,
                     const std::function<int(const absl::Status&, bool)>& fail) {
  if (cmd == "octomap") return OctoMap(client, id, a, fail);
  if (cmd == "traversability") return Traversability(client, id, a, fail);
  return Watch(client, id, a, fail);
}

}  // namespace mapalign::client

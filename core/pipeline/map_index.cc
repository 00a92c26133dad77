#include "core/pipeline/map_index.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <mutex>

#include "absl/strings/str_cat.h"
#include "core/crossview/gravity.h"
#include "core/pipeline/presets.h"
#include "core/pipeline/stage_util.h"
#include "core/util/file.h"
#include "core/util/hash.h"

namespace mapalign {

struct MapIndex::State {
  MapIndexInfo info;
  SideFeatures features;
  std::shared_ptr<const MapSurface> surface;
  std::optional<BevMap> bev;
  // FLANN's k-means tree over the descriptors: not saved, so a loaded index builds it on first
  // use (seconds on a large map, and a request without the descriptor stages, `--grid only`,
  // does not need it); Build builds it at once.
  mutable std::once_flag descriptor_once;
  mutable absl::StatusOr<DescriptorIndex> descriptor_index{absl::UnknownError("not built")};
};

namespace {

constexpr char kMagic[8] = {'M', 'A', 'P', 'I', 'D', 'X', '0', '1'};
// 2: the cross-view grid (after the descriptors). 3: checksum and content hash are FNV-1a 64
// (version 2 used a truncated offset basis). 4: the grid's top surface (BevGrid::top).
constexpr std::uint32_t kFormatVersion = 4;

// Little binary writer/reader; the reader never reads past the end (corrupt files fail cleanly).
class Writer {
 public:
  template <typename T>
  void Pod(const T& v) {
    Bytes(&v, sizeof(T));
  }
  void Bytes(const void* p, std::size_t n) {
    const auto* c = static_cast<const char*>(p);
    buf_.insert(buf_.end(), c, c + n);
  }
  void Str(const std::string& s) {
    Pod<std::uint64_t>(s.size());
    Bytes(s.data(), s.size());
  }
  std::string& buffer() { return buf_; }

 private:
  std::string buf_;
};

class Reader {
 public:
  Reader(const char* p, std::size_t n) : p_(p), n_(n) {}
  template <typename T>
  bool Pod(T* v) {
    return Bytes(v, sizeof(T));
  }
  bool Bytes(void* out, std::size_t n) {
    if (n > n_ - pos_) return false;
    std::memcpy(out, p_ + pos_, n);
    pos_ += n;
    return true;
  }
  bool Str(std::string* s) {
    std::uint64_t len = 0;
    if (!Pod(&len) || len > n_ - pos_) return false;
    s->assign(p_ + pos_, len);
    pos_ += len;
    return true;
  }
  // A count of records of `record` bytes each that must fit in what is left.
  bool Count(std::uint64_t* c, std::size_t record) {
    return Pod(c) && record > 0 && *c <= (n_ - pos_) / record;
  }

 private:
  const char* p_;
  std::size_t n_;
  std::size_t pos_ = 0;
};

// The DATA_LOSS error of the index file at `path`, saying `what` is wrong with it.
absl::Status Corrupt(const std::string& path, const char* what) {
  return absl::DataLossError(absl::StrCat("map index ", path, " is corrupt: ", what));
}

// The whole index file at `path`. Errors: NOT_FOUND, PERMISSION_DENIED when it cannot be read.
absl::StatusOr<std::string> ReadIndexFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    if (!std::filesystem::exists(path)) {
      return absl::NotFoundError(absl::StrCat("map index not found: ", path));
    }
    return absl::PermissionDeniedError(absl::StrCat("cannot read map index: ", path));
  }
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

// Checks the file's magic, format version and trailing checksum. Errors: DATA_LOSS.
absl::Status CheckEnvelope(const std::string& buf, const std::string& path) {
  if (buf.size() < sizeof(kMagic) + sizeof(std::uint64_t) ||
      std::memcmp(buf.data(), kMagic, sizeof(kMagic)) != 0) {
    return Corrupt(path, "not a mapalign index");
  }
  // The version first: a file of another version is refused as such, not as a bad checksum.
  std::uint32_t file_version = 0;
  if (buf.size() >= sizeof(kMagic) + sizeof(file_version) + sizeof(std::uint64_t)) {
    std::memcpy(&file_version, buf.data() + sizeof(kMagic), sizeof(file_version));
    if (file_version != kFormatVersion) {
      return Corrupt(
          path, absl::StrCat("format version ", file_version, ", this build reads ", kFormatVersion)
                    .c_str());
    }
  }
  const std::size_t body = buf.size() - sizeof(std::uint64_t);
  std::uint64_t stored = 0;
  std::memcpy(&stored, buf.data() + body, sizeof(stored));
  if (Fnv1a64(buf.data(), body) != stored) return Corrupt(path, "checksum mismatch");
  return absl::OkStatus();
}

// Reads the version and header into *info and *f's counts; *n: the number of points that follow.
absl::Status ReadHeader(Reader* r, const std::string& path, MapIndexInfo* info, SideFeatures* f,
                        std::uint64_t* n) {
  std::uint32_t version = 0;
  if (!r->Pod(&version)) return Corrupt(path, "truncated header");
  if (version != kFormatVersion) return Corrupt(path, "unsupported format version");
  std::uint64_t input_points = 0, keypoints = 0, f_input = 0, f_ground = 0;
  if (!r->Str(&info->preset) || !r->Str(&info->params_key) || !r->Pod(&info->content_hash) ||
      !r->Pod(&info->voxel_size) || !r->Pod(&info->descriptor_radius) || !r->Pod(&input_points) ||
      !r->Pod(&keypoints) || !r->Pod(&info->build_timings) || !r->Pod(&f_input) ||
      !r->Pod(&f_ground) || !r->Count(n, 7 * sizeof(float))) {
    return Corrupt(path, "truncated header");
  }
  info->input_points = input_points;
  info->keypoints = keypoints;
  f->input_points = f_input;
  f->ground_removed = f_ground;
  f->keypoints = keypoints;
  return absl::OkStatus();
}

// Reads `n` points and their normals into f->cloud and f->normals.
absl::Status ReadPoints(Reader* r, const std::string& path, std::uint64_t n, SideFeatures* f) {
  f->cloud = std::make_shared<Cloud>();
  f->normals = std::make_shared<NormalCloud>();
  f->cloud->resize(n);
  f->normals->resize(n);
  for (std::uint64_t i = 0; i < n; ++i) {
    float v[7];
    if (!r->Bytes(v, sizeof(v))) return Corrupt(path, "truncated points");
    (*f->cloud)[i] = PointT(v[0], v[1], v[2]);
    auto& nn = (*f->normals)[i];
    nn.normal_x = v[3];
    nn.normal_y = v[4];
    nn.normal_z = v[5];
    nn.curvature = v[6];
  }
  return absl::OkStatus();
}

// Reads the descriptor set (kind, rows, positions, anchors) into *d.
absl::Status ReadDescriptors(Reader* r, const std::string& path, DescriptorSet* d) {
  std::int32_t kind = 0, dim = 0;
  std::uint64_t rows = 0;
  if (!r->Pod(&kind) || !r->Pod(&dim)) return Corrupt(path, "truncated descriptors");
  if (kind < 0 || kind > 2 || dim != DescriptorDim(static_cast<DescriptorKind>(kind))) {
    return Corrupt(path, "bad descriptor kind");
  }
  const std::size_t row_bytes = dim * sizeof(float) + sizeof(Eigen::Vector3f) + sizeof(int);
  if (!r->Count(&rows, row_bytes)) return Corrupt(path, "truncated descriptors");
  d->kind = static_cast<DescriptorKind>(kind);
  d->dim = dim;
  d->data.resize(rows * dim);
  d->positions.resize(rows);
  d->anchors.resize(rows);
  if (!r->Bytes(d->data.data(), d->data.size() * sizeof(float)) ||
      !r->Bytes(d->positions.data(), rows * sizeof(Eigen::Vector3f)) ||
      !r->Bytes(d->anchors.data(), rows * sizeof(int))) {
    return Corrupt(path, "truncated descriptors");
  }
  return absl::OkStatus();
}

// Reads the optional cross-view grid: nullopt when the index was built without one.
absl::StatusOr<std::optional<BevMap>> ReadBev(Reader* r, const std::string& path) {
  std::uint8_t has_bev = 0;
  if (!r->Pod(&has_bev) || has_bev > 1) return Corrupt(path, "truncated grid");
  if (!has_bev) return std::optional<BevMap>();
  BevGrid g;
  BevGridParams gp;
  double ox = 0, oy = 0, radius = 0;
  std::int32_t nx = 0, ny = 0;
  if (!r->Pod(&g.cell) || !r->Pod(&ox) || !r->Pod(&oy) || !r->Pod(&nx) || !r->Pod(&ny) ||
      !r->Pod(&gp.terrain_window) || !r->Pod(&gp.height_clamp) || !r->Pod(&gp.support_distance) ||
      !r->Pod(&radius)) {
    return Corrupt(path, "truncated grid");
  }
  if (nx <= 0 || ny <= 0 ||
      static_cast<std::uint64_t>(nx) * static_cast<std::uint64_t>(ny) > (1u << 26)) {
    return Corrupt(path, "bad grid size");
  }
  g.origin = Eigen::Vector2d(ox, oy);
  g.nx = nx;
  g.ny = ny;
  g.height.resize(static_cast<std::size_t>(nx) * ny);
  g.terrain.resize(g.height.size());
  g.top.resize(g.height.size());
  if (!r->Bytes(g.height.data(), g.height.size() * sizeof(float)) ||
      !r->Bytes(g.terrain.data(), g.terrain.size() * sizeof(float)) ||
      !r->Bytes(g.top.data(), g.top.size() * sizeof(float))) {
    return Corrupt(path, "truncated grid");
  }
  auto b = BevMap::Build(std::move(g), gp, radius);
  if (!b.ok()) return Corrupt(path, std::string(b.status().message()).c_str());
  return std::optional<BevMap>(std::move(*b));
}

}  // namespace

std::uint64_t MapIndex::HashCloud(const Cloud& cloud) {
  std::uint64_t h = kFnv1a64Offset;
  for (const auto& p : cloud) {
    const float xyz[3] = {p.x, p.y, p.z};
    h = Fnv1a64(xyz, sizeof(xyz), h);
  }
  return h;
}

absl::StatusOr<MapIndex> MapIndex::FromFeatures(SideFeatures features, MapIndexInfo info,
                                                std::optional<BevMap> bev) {
  if (features.descriptors.size() == 0) {
    return absl::InvalidArgumentError("the map yields no descriptor (too small or featureless?)");
  }
  auto state = std::make_shared<State>();
  auto surface = MapSurface::Build(features.cloud, features.normals);
  if (!surface.ok()) return surface.status();
  info.voxel_points = features.cloud->size();
  info.descriptors = features.descriptors.size();
  info.bev_cell = bev ? bev->grid().cell : 0.0;
  const Eigen::Vector3d up = Eigen::Vector3d::UnitZ();  // the map is gravity-aligned
  info.vertical_share = features.normals ? HorizontalNormalShare(*features.normals, &up) : 0.0;
  state->bev = std::move(bev);
  state->surface = *surface;
  state->features = std::move(features);
  state->info = std::move(info);
  MapIndex out;
  out.state_ = std::move(state);
  return out;
}

absl::StatusOr<MapIndex> MapIndex::Build(const Cloud& map, const AlignParams& params,
                                         const std::function<absl::Status()>& check_continue) {
  const AlignParams options = WithCommonSettings(params);
  MapIndexInfo info;
  info.preset = options.preset;
  info.params_key = FeatureParamsKey(options.features);
  info.voxel_size = options.features.voxel_size;
  info.descriptor_radius = options.features.descriptor_params.radius;
  info.content_hash = HashCloud(map);
  info.input_points = map.size();
  const auto t0 = std::chrono::steady_clock::now();
  FeatureParams map_params = options.features;
  map_params.normals.orientation = options.features.map_normals;
  map_params.normals.viewpoints.clear();
  auto features = ExtractFeatures(map, map_params, &info.build_timings, check_continue);
  if (!features.ok()) return features.status();
  info.keypoints = features->keypoints;
  std::optional<BevMap> bev;
  if (options.crossview.mode != CrossViewMode::kOff) {
    const auto t_bev = std::chrono::steady_clock::now();
    // From the cleaned cloud: an isolated outlier above or below the surface would otherwise set
    // a cell's top or a whole window's terrain (photogrammetry has ~1 % of them).
    const Cloud& clean = *features->cloud;
    double cell = options.crossview.cell;
    if (cell <= 0) {
      auto c = ChooseBevCell(map);
      if (!c.ok()) return c.status();
      cell = *c;
    }
    auto grid = BuildBevGrid(clean, cell, options.crossview.grid);
    if (!grid.ok()) return grid.status();
    auto b = BevMap::Build(std::move(*grid), options.crossview.grid,
                           options.crossview.max_submap_radius);
    if (!b.ok()) return b.status();
    bev = std::move(*b);
    info.build_timings.preprocessing += internal::MsSince(t_bev);
  }
  info.build_timings.total = internal::MsSince(t0);
  auto out = FromFeatures(std::move(*features), std::move(info), std::move(bev));
  if (!out.ok()) return out.status();
  // A built index is whole: whoever builds one times the map side, and its requests are their own.
  if (absl::Status s = out->WarmUp(); !s.ok()) return s;
  return out;
}

const MapIndexInfo& MapIndex::info() const { return state_->info; }
const SideFeatures& MapIndex::features() const { return state_->features; }
absl::StatusOr<const DescriptorIndex*> MapIndex::descriptor_index() const {
  if (!state_) return absl::FailedPreconditionError("empty map index");
  const State& s = *state_;
  // The tree does not depend on the thread that builds it (DescriptorIndex::Build seeds its own
  // generator), so a lazy build is the eager one.
  std::call_once(s.descriptor_once,
                 [&s] { s.descriptor_index = DescriptorIndex::Build(s.features.descriptors); });
  if (!s.descriptor_index.ok()) return s.descriptor_index.status();
  return &*s.descriptor_index;
}

absl::Status MapIndex::WarmUp() const { return descriptor_index().status(); }
const MapSurface& MapIndex::surface() const { return *state_->surface; }
const BevMap* MapIndex::bev() const { return state_->bev ? &*state_->bev : nullptr; }

absl::Status MapIndex::Save(const std::string& path) const {
  if (!state_) return absl::FailedPreconditionError("empty map index");
  const State& s = *state_;
  Writer w;
  w.Bytes(kMagic, sizeof(kMagic));
  w.Pod(kFormatVersion);
  w.Str(s.info.preset);
  w.Str(s.info.params_key);
  w.Pod<std::uint64_t>(s.info.content_hash);
  w.Pod(s.info.voxel_size);
  w.Pod(s.info.descriptor_radius);
  w.Pod<std::uint64_t>(s.info.input_points);
  w.Pod<std::uint64_t>(s.info.keypoints);
  w.Pod(s.info.build_timings);
  w.Pod<std::uint64_t>(s.features.input_points);
  w.Pod<std::uint64_t>(s.features.ground_removed);
  const Cloud& c = *s.features.cloud;
  w.Pod<std::uint64_t>(c.size());
  for (std::size_t i = 0; i < c.size(); ++i) {
    const float v[7] = {c[i].x,
                        c[i].y,
                        c[i].z,
                        (*s.features.normals)[i].normal_x,
                        (*s.features.normals)[i].normal_y,
                        (*s.features.normals)[i].normal_z,
                        (*s.features.normals)[i].curvature};
    w.Bytes(v, sizeof(v));
  }
  const DescriptorSet& d = s.features.descriptors;
  w.Pod<std::int32_t>(static_cast<std::int32_t>(d.kind));
  w.Pod<std::int32_t>(d.dim);
  w.Pod<std::uint64_t>(d.size());
  w.Bytes(d.data.data(), d.data.size() * sizeof(float));
  w.Bytes(d.positions.data(), d.positions.size() * sizeof(Eigen::Vector3f));
  w.Bytes(d.anchors.data(), d.anchors.size() * sizeof(int));
  w.Pod<std::uint8_t>(s.bev ? 1 : 0);
  if (s.bev) {
    const BevGrid& g = s.bev->grid();
    w.Pod(g.cell);
    w.Pod(g.origin.x());
    w.Pod(g.origin.y());
    w.Pod<std::int32_t>(g.nx);
    w.Pod<std::int32_t>(g.ny);
    w.Pod(s.bev->params().terrain_window);
    w.Pod(s.bev->params().height_clamp);
    w.Pod(s.bev->params().support_distance);
    w.Pod(s.bev->max_submap_radius());
    w.Bytes(g.height.data(), g.height.size() * sizeof(float));
    w.Bytes(g.terrain.data(), g.terrain.size() * sizeof(float));
    w.Bytes(g.top.data(), g.top.size() * sizeof(float));
  }
  const std::uint64_t checksum = Fnv1a64(w.buffer().data(), w.buffer().size());
  w.Pod(checksum);

  // Atomic replace: a reader (or a crash) sees the old file or the new one, never half of one.
  return WriteFileAtomically(path, w.buffer());
}

absl::StatusOr<MapIndex> MapIndex::Load(const std::string& path) {
  auto buf = ReadIndexFile(path);
  if (!buf.ok()) return buf.status();
  if (absl::Status s = CheckEnvelope(*buf, path); !s.ok()) return s;
  // The records: after the magic, before the checksum.
  const std::size_t body = buf->size() - sizeof(std::uint64_t);
  Reader r(buf->data() + sizeof(kMagic), body - sizeof(kMagic));
  MapIndexInfo info;
  SideFeatures f;
  std::uint64_t n = 0;
  if (absl::Status s = ReadHeader(&r, path, &info, &f, &n); !s.ok()) return s;
  if (absl::Status s = ReadPoints(&r, path, n, &f); !s.ok()) return s;
  if (absl::Status s = ReadDescriptors(&r, path, &f.descriptors); !s.ok()) return s;
  auto bev = ReadBev(&r, path);
  if (!bev.ok()) return bev.status();
  auto out = FromFeatures(std::move(f), std::move(info), std::move(*bev));
  if (!out.ok()) return Corrupt(path, std::string(out.status().message()).c_str());
  return out;
}

}  // namespace mapalign

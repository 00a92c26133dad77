#include "core/fusion/fused_map.h"

#include <octomap/OcTree.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "core/util/file.h"
#include "core/util/hash.h"

namespace mapalign {
namespace {

using Clock = std::chrono::steady_clock;

constexpr char kMagic[8] = {'M', 'A', 'F', 'U', 'S', 'E', 'D', '1'};
constexpr std::uint32_t kFormat = 1;
// OctoMap keys are 16 bits per axis, centred on the origin.
constexpr int kTreeDepth = 16;
constexpr std::uint32_t kKeyCentre = 32768;

float LogOdds(double p) { return static_cast<float>(std::log(p / (1.0 - p))); }

// A tree whose nodes can be set at any depth (OctoMap's public API only sets finest voxels):
// bounding-box extraction copies coarse leaves whole.
class BuildTree : public octomap::OcTree {
 public:
  using octomap::OcTree::OcTree;
  void SetNode(const octomap::OcTreeKey& key, unsigned depth, float log_odds) {
    if (root == nullptr) {
      root = new octomap::OcTreeNode();
      ++tree_size;
    }
    octomap::OcTreeNode* node = root;
    for (unsigned d = 0; d < depth; ++d) {
      const unsigned pos = octomap::computeChildIdx(key, static_cast<int>(tree_depth - 1 - d));
      if (!nodeChildExists(node, pos)) createNodeChild(node, pos);
      node = getNodeChild(node, pos);
    }
    node->setLogOdds(log_odds);
    size_changed = true;
  }
};

void CopySensorModel(const octomap::OcTree& from, octomap::OcTree* to) {
  to->setProbHit(from.getProbHit());
  to->setProbMiss(from.getProbMiss());
  to->setClampingThresMin(from.getClampingThresMin());
  to->setClampingThresMax(from.getClampingThresMax());
  to->setOccupancyThres(from.getOccupancyThres());
}

std::uint64_t RandomUid() {
  std::random_device rd;
  const std::uint64_t t = static_cast<std::uint64_t>(Clock::now().time_since_epoch().count());
  return ((static_cast<std::uint64_t>(rd()) << 32) ^ rd() ^ (t * 0x9e3779b97f4a7c15ULL)) | 1;
}

absl::Status CheckParams(const FusedMapParams& p) {
  auto prob = [](double x) { return std::isfinite(x) && x > 0.0 && x < 1.0; };
  if (!(std::isfinite(p.resolution) && p.resolution >= 0.01 && p.resolution <= 10.0)) {
    return absl::InvalidArgumentError("fusion resolution must be in [0.01, 10] m");
  }
  if (!prob(p.prob_hit) || p.prob_hit <= 0.5 || !prob(p.prob_miss) || p.prob_miss >= 0.5) {
    return absl::InvalidArgumentError("prob_hit must be in (0.5,1) and prob_miss in (0,0.5)");
  }
  if (!prob(p.clamp_min) || !prob(p.clamp_max) || p.clamp_min >= 0.5 || p.clamp_max <= 0.5) {
    return absl::InvalidArgumentError("clamp_min must be in (0,0.5) and clamp_max in (0.5,1)");
  }
  if (!prob(p.uav_prior) || p.uav_prior <= 0.5) {
    return absl::InvalidArgumentError("uav_prior must be in (0.5,1): UAV voxels start occupied");
  }
  if (!std::isfinite(p.max_range)) return absl::InvalidArgumentError("max_range must be finite");
  if (!std::isfinite(p.free_margin) || p.free_margin < 0) {
    return absl::InvalidArgumentError("free_margin must be >= 0 m");
  }
  return absl::OkStatus();
}

std::unique_ptr<octomap::OcTree> NewTree(const FusedMapParams& p) {
  auto tree = std::make_unique<octomap::OcTree>(p.resolution);
  tree->setProbHit(p.prob_hit);
  tree->setProbMiss(p.prob_miss);
  tree->setClampingThresMin(p.clamp_min);
  tree->setClampingThresMax(p.clamp_max);
  return tree;
}

// Key-space box of the voxels whose centre lies in `box`; false when there is none.
bool CentreKeyRange(const octomap::OcTree& tree, const Eigen::AlignedBox3d& box,
                    octomap::OcTreeKey* lo, octomap::OcTreeKey* hi) {
  const double res = tree.getResolution();
  for (int a = 0; a < 3; ++a) {
    const double kmin = std::ceil(box.min()[a] / res - 0.5) + kKeyCentre;
    const double kmax = std::floor(box.max()[a] / res - 0.5) + kKeyCentre;
    const double cmin = std::max(kmin, 0.0), cmax = std::min(kmax, 65535.0);
    if (cmin > cmax) return false;
    (*lo)[a] = static_cast<octomap::key_type>(cmin);
    (*hi)[a] = static_cast<octomap::key_type>(cmax);
  }
  return true;
}

// Copies the node at `key` (its centre key at `depth`) into `dst` where it lies in [lo, hi].
void EmitNode(BuildTree* dst, const octomap::OcTreeKey& key, unsigned depth, float log_odds,
              const octomap::OcTreeKey& lo, const octomap::OcTreeKey& hi) {
  const std::uint32_t n = 1u << (kTreeDepth - depth);  // voxels per side
  std::uint32_t first[3];
  bool inside = true;
  for (int a = 0; a < 3; ++a) {
    first[a] = n > 1 ? key[a] - n / 2 : key[a];
    const std::uint32_t last = first[a] + n - 1;
    if (last < lo[a] || first[a] > hi[a]) return;  // disjoint
    if (first[a] < lo[a] || last > hi[a]) inside = false;
  }
  if (inside) {
    dst->SetNode(key, depth, log_odds);
    return;
  }
  const std::uint32_t half = n / 2;  // n > 1 here: a finest voxel is inside or disjoint
  for (unsigned i = 0; i < 8; ++i) {
    octomap::OcTreeKey child;
    for (int a = 0; a < 3; ++a) {
      const std::uint32_t start = first[a] + (((i >> a) & 1u) ? half : 0u);
      child[a] = static_cast<octomap::key_type>(half > 1 ? start + half / 2 : start);
    }
    EmitNode(dst, child, depth + 1, log_odds, lo, hi);
  }
}

// OctoMap's computeUpdate / computeDiscreteUpdate, with rays stopped `free_margin` before their
// endpoints. Every point and the origin are within the tree's range (checked by the caller).
void ComputeUpdate(const octomap::OcTree& tree, const octomap::Pointcloud& scan,
                   const octomap::point3d& origin, const FusedMapParams& p, octomap::KeyRay* ray,
                   octomap::KeySet* free_cells, octomap::KeySet* occupied_cells) {
  const double max_range = p.max_range > 0 ? p.max_range : std::numeric_limits<double>::infinity();
  octomap::KeySet endpoints;  // one ray per endpoint voxel when discretising
  for (std::size_t i = 0; i < scan.size(); ++i) {
    const octomap::point3d& pt = scan[i];
    const octomap::OcTreeKey end_key = tree.coordToKey(pt);
    if (p.discretize && !endpoints.insert(end_key).second) continue;
    const octomap::point3d d = pt - origin;
    const double len = d.norm();
    if (!(len > 0.0)) {
      occupied_cells->insert(end_key);
      continue;
    }
    octomap::point3d stop;
    if (len > max_range) {
      stop = origin + d * static_cast<float>(max_range / len);  // free up to the range, no hit
    } else {
      occupied_cells->insert(end_key);
      const double keep = len - p.free_margin;
      if (keep <= 0.0) continue;
      stop = origin + d * static_cast<float>(keep / len);
    }
    if (tree.computeRayKeys(origin, stop, *ray)) {
      free_cells->insert(ray->begin(), ray->end());
    }
  }
  // An endpoint of this scan wins over a ray of it through the same voxel.
  for (const octomap::OcTreeKey& k : *occupied_cells) free_cells->erase(k);
}

absl::Status CheckBox(const Eigen::AlignedBox3d& box) {
  if (!box.min().allFinite() || !box.max().allFinite()) {
    return absl::InvalidArgumentError("the bounding box has a non-finite coordinate");
  }
  if ((box.min().array() > box.max().array()).any()) {
    return absl::InvalidArgumentError("the bounding box has min > max on some axis");
  }
  return absl::OkStatus();
}

std::unique_ptr<octomap::OcTree> ExtractLocked(const octomap::OcTree& src,
                                               const Eigen::AlignedBox3d& box) {
  auto out = std::make_unique<BuildTree>(src.getResolution());
  CopySensorModel(src, out.get());
  octomap::OcTreeKey lo, hi;
  if (src.getRoot() != nullptr && CentreKeyRange(src, box, &lo, &hi)) {
    for (auto it = src.begin_leafs_bbx(lo, hi), end = src.end_leafs_bbx(); it != end; ++it) {
      EmitNode(out.get(), it.getKey(), it.getDepth(), it->getLogOdds(), lo, hi);
    }
    out->updateInnerOccupancy();
    out->prune();
  }
  return out;
}

// The .bt format of AbstractOccupancyOcTree::writeBinaryConst, written here so that no debug
// output of the library reaches stderr: the same header lines, then the binary node data.
bool WriteBt(const octomap::OcTree& tree, std::ostream& s) {
  s << "# Octomap OcTree binary file\n# (feel free to add / change comments, but leave the first "
       "line as it is!)\n#\n";
  s << "id " << tree.getTreeType() << "\n";
  s << "size " << tree.size() << "\n";
  s << "res " << tree.getResolution() << "\n";
  s << "data\n";
  tree.octomap::OccupancyOcTreeBase<octomap::OcTreeNode>::writeBinaryData(s);
  return static_cast<bool>(s);
}

Eigen::AlignedBox3d TreeBounds(const octomap::OcTree& tree) {
  Eigen::AlignedBox3d b;  // empty
  if (tree.getRoot() == nullptr) return b;
  double x0, y0, z0, x1, y1, z1;
  tree.getMetricMin(x0, y0, z0);
  tree.getMetricMax(x1, y1, z1);
  if (x0 > x1) return b;
  return Eigen::AlignedBox3d(Eigen::Vector3d(x0, y0, z0), Eigen::Vector3d(x1, y1, z1));
}

// Little byte writer/reader of the snapshot payload (host order: little-endian on our targets).
class Writer {
 public:
  template <typename T>
  void Put(const T& v) {
    out_.append(reinterpret_cast<const char*>(&v), sizeof(T));
  }
  void PutBytes(const std::string& s) {
    Put<std::uint64_t>(s.size());
    out_ += s;
  }
  std::string& str() { return out_; }

 private:
  std::string out_;
};

class Reader {
 public:
  explicit Reader(std::string_view in) : in_(in) {}
  template <typename T>
  bool Get(T* v) {
    if (in_.size() - pos_ < sizeof(T)) return false;
    std::memcpy(v, in_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return true;
  }
  bool GetBytes(std::string* s) {
    std::uint64_t n = 0;
    if (!Get(&n) || in_.size() - pos_ < n) return false;
    s->assign(in_.data() + pos_, n);
    pos_ += n;
    return true;
  }
  bool done() const { return pos_ == in_.size(); }

 private:
  std::string_view in_;
  std::size_t pos_ = 0;
};

}  // namespace

std::uint64_t PackVoxelKey(std::uint16_t x, std::uint16_t y, std::uint16_t z) {
  return static_cast<std::uint64_t>(x) | (static_cast<std::uint64_t>(y) << 16) |
         (static_cast<std::uint64_t>(z) << 32);
}

FusedMap::FusedMap(const FusedMapParams& params, std::uint64_t base_hash)
    : params_(params), base_hash_(base_hash), keyray_(std::make_unique<octomap::KeyRay>()) {}

FusedMap::~FusedMap() = default;

absl::StatusOr<std::unique_ptr<FusedMap>> FusedMap::Create(const Cloud& uav_map,
                                                           const FusedMapParams& params,
                                                           std::uint64_t base_hash) {
  if (absl::Status s = CheckParams(params); !s.ok()) return s;
  std::unique_ptr<FusedMap> m(new FusedMap(params, base_hash));
  m->tree_ = NewTree(params);
  m->uid_ = RandomUid();
  const float prior = LogOdds(params.uav_prior);
  std::size_t finite = 0;
  for (const PointT& p : uav_map) {
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) continue;
    octomap::OcTreeKey key;
    if (!m->tree_->coordToKeyChecked(p.x, p.y, p.z, key)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "the UAV map reaches beyond the fused octree's range (+-", 32768.0 * params.resolution,
          " m from the origin at ", params.resolution, " m voxels)"));
    }
    m->tree_->setNodeValue(key, prior, /*lazy_eval=*/true);
    ++finite;
  }
  if (finite == 0) return absl::InvalidArgumentError("the UAV map has no finite point");
  m->tree_->updateInnerOccupancy();
  m->tree_->prune();
  m->uav_points_ = finite;
  return m;
}

absl::StatusOr<FusionUpdate> FusedMap::InsertScan(const Cloud& points_sensor,
                                                  const Eigen::Isometry3d& T_map_sensor) {
  const auto t0 = Clock::now();
  const Eigen::Vector3d o = T_map_sensor.translation();
  if (!T_map_sensor.matrix().allFinite()) {
    return absl::InvalidArgumentError("the sensor pose is not finite");
  }
  octomap::Pointcloud cloud;
  cloud.reserve(points_sensor.size());
  // The octree's range depends only on the (immutable) resolution: checked without the lock.
  const double lim = (kKeyCentre - 1) * params_.resolution;
  for (const PointT& p : points_sensor) {
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) continue;
    const Eigen::Vector3d q = T_map_sensor * p.getVector3fMap().cast<double>();
    if ((q.array().abs() >= lim).any()) continue;  // beyond the octree: OctoMap would warn
    cloud.push_back(static_cast<float>(q.x()), static_cast<float>(q.y()),
                    static_cast<float>(q.z()));
  }
  if (cloud.size() == 0) {
    return absl::InvalidArgumentError("the scan has no finite point within the octree's range");
  }
  if ((o.array().abs() >= lim).any()) {
    return absl::InvalidArgumentError("the sensor origin lies beyond the fused octree's range");
  }
  const octomap::point3d origin(static_cast<float>(o.x()), static_cast<float>(o.y()),
                                static_cast<float>(o.z()));
  FusionUpdate u;
  u.points = cloud.size();
  {
    std::unique_lock<std::shared_mutex> lock(mu_);
    octomap::KeySet free_cells, occupied_cells;
    ComputeUpdate(*tree_, cloud, origin, params_, keyray_.get(), &free_cells, &occupied_cells);
    std::uint32_t lo[3] = {65535, 65535, 65535}, hi[3] = {0, 0, 0};
    auto grow = [&](const octomap::OcTreeKey& k) {
      for (int a = 0; a < 3; ++a) {
        lo[a] = std::min<std::uint32_t>(lo[a], k[a]);
        hi[a] = std::max<std::uint32_t>(hi[a], k[a]);
      }
    };
    for (const octomap::OcTreeKey& k : free_cells) {
      const octomap::OcTreeNode* n = tree_->updateNode(k, false, /*lazy_eval=*/false);
      grow(k);
      if (n == nullptr || !tree_->isNodeOccupied(n)) robot_.erase(PackVoxelKey(k[0], k[1], k[2]));
    }
    for (const octomap::OcTreeKey& k : occupied_cells) {
      tree_->updateNode(k, true, /*lazy_eval=*/false);
      grow(k);
      robot_.insert(PackVoxelKey(k[0], k[1], k[2]));
    }
    u.free_cells = free_cells.size();
    u.occupied_cells = occupied_cells.size();
    if (!free_cells.empty() || !occupied_cells.empty()) {
      const double r = params_.resolution;
      Eigen::Vector3d mn, mx;
      for (int a = 0; a < 3; ++a) {
        mn[a] = (static_cast<double>(lo[a]) - kKeyCentre) * r;
        mx[a] = (static_cast<double>(hi[a]) - kKeyCentre + 1.0) * r;
      }
      u.changed = Eigen::AlignedBox3d(mn, mx);
    }
    u.version = ++version_;
    u.insert_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    history_.push_back(u);
    const std::size_t cap = std::max<std::size_t>(params_.history, 1);
    if (history_.size() > cap) {
      history_.erase(history_.begin(),
                     history_.begin() + static_cast<std::ptrdiff_t>(history_.size() - cap));
    }
  }
  std::lock_guard<std::mutex> lock(listeners_mu_);
  for (const auto& [id, fn] : listeners_) fn(u);
  return u;
}

std::uint64_t FusedMap::version() const {
  std::shared_lock<std::shared_mutex> lock(mu_);
  return version_;
}

std::vector<FusionUpdate> FusedMap::UpdatesSince(std::uint64_t version) const {
  std::shared_lock<std::shared_mutex> lock(mu_);
  std::vector<FusionUpdate> out;
  for (const FusionUpdate& u : history_) {
    if (u.version > version) out.push_back(u);
  }
  return out;
}

int FusedMap::AddListener(std::function<void(const FusionUpdate&)> fn) {
  std::lock_guard<std::mutex> lock(listeners_mu_);
  const int id = next_listener_++;
  listeners_[id] = std::move(fn);
  return id;
}

void FusedMap::RemoveListener(int id) {
  std::lock_guard<std::mutex> lock(listeners_mu_);
  listeners_.erase(id);
}

void FusedMap::Read(const std::function<void(const FusedMapView& view)>& fn) const {
  std::shared_lock<std::shared_mutex> lock(mu_);
  fn(FusedMapView{*tree_, robot_, version_});
}

FusedMapStats FusedMap::Stats() const {
  std::shared_lock<std::shared_mutex> lock(mu_);
  FusedMapStats s;
  s.version = version_;
  s.uid = uid_;
  s.base_hash = base_hash_;
  s.resolution = params_.resolution;
  s.robot_voxels = robot_.size();
  s.uav_points = uav_points_;
  s.leaf_nodes = tree_->getNumLeafNodes();
  for (auto it = tree_->begin_leafs(), end = tree_->end_leafs(); it != end; ++it) {
    if (tree_->isNodeOccupied(*it)) ++s.occupied_leaves;
  }
  s.bounds = TreeBounds(*tree_);
  return s;
}

absl::StatusOr<std::unique_ptr<octomap::OcTree>> FusedMap::ExtractBox(
    const Eigen::AlignedBox3d& box) const {
  if (absl::Status s = CheckBox(box); !s.ok()) return s;
  std::shared_lock<std::shared_mutex> lock(mu_);
  return ExtractLocked(*tree_, box);
}

absl::StatusOr<BtBlob> FusedMap::SerializeBt(const std::optional<Eigen::AlignedBox3d>& box) const {
  if (box) {
    if (absl::Status s = CheckBox(*box); !s.ok()) return s;
  }
  BtBlob blob;
  std::ostringstream ss;
  std::unique_ptr<octomap::OcTree> cut;
  {
    std::shared_lock<std::shared_mutex> lock(mu_);
    blob.version = version_;
    blob.uid = uid_;
    blob.robot_voxels = robot_.size();
    if (box) {
      cut = ExtractLocked(*tree_, *box);
      blob.box = *box;
    } else {
      // One pass for the leaf count and the extent (OctoMap's getters walk the tree each).
      Eigen::AlignedBox3d bounds;
      std::size_t leaves = 0;
      for (auto it = tree_->begin_leafs(), end = tree_->end_leafs(); it != end; ++it) {
        const Eigen::Vector3d c(it.getX(), it.getY(), it.getZ());
        const Eigen::Vector3d h = Eigen::Vector3d::Constant(0.5 * it.getSize());
        bounds.extend(c - h);
        bounds.extend(c + h);
        ++leaves;
      }
      blob.box = bounds;
      blob.leaf_nodes = leaves;
      if (!WriteBt(*tree_, ss)) return absl::InternalError("OctoMap could not write .bt");
    }
  }
  if (cut) {
    if (!WriteBt(*cut, ss)) return absl::InternalError("OctoMap could not write .bt");
    blob.leaf_nodes = cut->getNumLeafNodes();
  }
  blob.bytes = std::move(ss).str();
  return blob;
}

absl::Status FusedMap::SaveSnapshot(const std::string& path) const {
  Writer w;
  {
    std::shared_lock<std::shared_mutex> lock(mu_);
    w.Put(version_);
    w.Put(uid_);
    w.Put(base_hash_);
    w.Put<std::uint64_t>(uav_points_);
    for (double v :
         {params_.resolution, params_.prob_hit, params_.prob_miss, params_.clamp_min,
          params_.clamp_max, params_.uav_prior, params_.max_range, params_.free_margin}) {
      w.Put(v);
    }
    w.Put<std::uint8_t>(params_.discretize ? 1 : 0);
    w.Put<std::uint64_t>(params_.history);
    w.Put<std::uint64_t>(robot_.size());
    for (std::uint64_t k : robot_) w.Put(k);
    std::ostringstream ot;
    // Full precision (log-odds kept, as in .ot files): carving goes on where it stopped.
    if (tree_->getRoot() != nullptr) tree_->writeData(ot);
    if (!ot) return absl::InternalError("OctoMap could not write the tree");
    w.PutBytes(std::move(ot).str());
  }
  const std::string& payload = w.str();
  std::string file(kMagic, sizeof(kMagic));
  const std::uint32_t format = kFormat;
  const std::uint64_t size = payload.size();
  const std::uint64_t sum = Fnv1a64(payload.data(), payload.size());
  file.append(reinterpret_cast<const char*>(&format), sizeof(format));
  file.append(reinterpret_cast<const char*>(&size), sizeof(size));
  file += payload;
  file.append(reinterpret_cast<const char*>(&sum), sizeof(sum));
  return WriteFileAtomically(path, file);
}

absl::StatusOr<std::unique_ptr<FusedMap>> FusedMap::LoadSnapshot(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    return absl::NotFoundError(absl::StrCat("no fused-map snapshot at ", path));
  }
  std::ifstream f(path, std::ios::binary);
  std::string file((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  if (!f.good() && !f.eof()) return absl::DataLossError(absl::StrCat("cannot read ", path));
  constexpr std::size_t kHead = sizeof(kMagic) + sizeof(std::uint32_t) + sizeof(std::uint64_t);
  if (file.size() < kHead + sizeof(std::uint64_t) ||
      std::memcmp(file.data(), kMagic, sizeof(kMagic)) != 0) {
    return absl::DataLossError(absl::StrCat(path, " is not a fused-map snapshot (or is corrupt)"));
  }
  std::uint32_t format = 0;
  std::uint64_t size = 0, sum = 0;
  std::memcpy(&format, file.data() + sizeof(kMagic), sizeof(format));
  std::memcpy(&size, file.data() + sizeof(kMagic) + sizeof(format), sizeof(size));
  if (format != kFormat) {
    return absl::DataLossError(absl::StrCat(path, ": unknown snapshot format ", format));
  }
  if (size != file.size() - kHead - sizeof(sum)) {
    return absl::DataLossError(absl::StrCat(path, ": truncated or padded snapshot"));
  }
  const std::string_view payload(file.data() + kHead, size);
  std::memcpy(&sum, file.data() + kHead + size, sizeof(sum));
  if (Fnv1a64(payload.data(), payload.size()) != sum) {
    return absl::DataLossError(absl::StrCat(path, ": checksum mismatch (corrupt snapshot)"));
  }
  Reader r(payload);
  std::uint64_t version = 0, uid = 0, base = 0, uav_points = 0, history = 0, nkeys = 0;
  FusedMapParams p;
  std::uint8_t discretize = 0;
  bool ok = r.Get(&version) && r.Get(&uid) && r.Get(&base) && r.Get(&uav_points);
  for (double* v : {&p.resolution, &p.prob_hit, &p.prob_miss, &p.clamp_min, &p.clamp_max,
                    &p.uav_prior, &p.max_range, &p.free_margin}) {
    ok = ok && r.Get(v);
  }
  ok = ok && r.Get(&discretize) && r.Get(&history) && r.Get(&nkeys);
  if (!ok || nkeys > payload.size() / sizeof(std::uint64_t)) {
    return absl::DataLossError(absl::StrCat(path, ": malformed snapshot header"));
  }
  p.discretize = discretize != 0;
  p.history = history;
  if (absl::Status s = CheckParams(p); !s.ok()) {
    return absl::DataLossError(absl::StrCat(path, ": ", s.message()));
  }
  std::unique_ptr<FusedMap> m(new FusedMap(p, base));
  m->version_ = version;
  m->uid_ = uid;
  m->uav_points_ = uav_points;
  m->robot_.reserve(nkeys);
  for (std::uint64_t i = 0; i < nkeys; ++i) {
    std::uint64_t k = 0;
    if (!r.Get(&k)) return absl::DataLossError(absl::StrCat(path, ": truncated voxel keys"));
    m->robot_.insert(k);
  }
  std::string ot;
  if (!r.GetBytes(&ot) || !r.done()) {
    return absl::DataLossError(absl::StrCat(path, ": malformed snapshot body"));
  }
  m->tree_ = NewTree(p);
  if (!ot.empty()) {
    std::istringstream in(ot);
    m->tree_->readData(in);
    if (!in || in.peek() != std::char_traits<char>::eof()) {
      return absl::DataLossError(absl::StrCat(path, ": the snapshot's octree is malformed"));
    }
  }
  return m;
}

}  // namespace mapalign

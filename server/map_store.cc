#include "server/map_store.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <filesystem>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/pipeline/presets.h"
#include "proto/convert.h"
#include "server/metrics.h"

namespace mapalign::server {
namespace {

using Clock = std::chrono::steady_clock;

double MsSince(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

// Feature extraction calls its check between stages; about this many times for one map.
constexpr double kBuildChecks = 4.0;

absl::Status UnknownMap(const std::string& id) {
  return wire::WithReason(absl::NotFoundError(absl::StrCat("unknown map '", id, "'")),
                          wire::reason::kUnknownMap, {{"map_id", id}});
}

// The feature parameters map `id` is indexed with: options.align, or the preset with the working
// voxel chosen from the map's points (logged) when options.voxel_from_map is set.
absl::StatusOr<AlignParams> IndexParams(const MapStoreOptions& options, const std::string& id,
                                        const Cloud& cloud) {
  if (!options.voxel_from_map) return options.align;
  auto chosen = MakePresetForMap(options.align.preset, cloud, *options.voxel_from_map);
  if (!chosen.ok()) return chosen.status();
  spdlog::info("map_id={} working voxel {:.3f} m, chosen from the map's point spacing", id,
               chosen->features.voxel_size);
  return chosen;
}

}  // namespace

std::string CachePath(const std::string& cache_dir, std::uint64_t hash,
                      const std::string& params_key) {
  // The parameters' text is long; its hash keeps the name short and still changes with any of them.
  const std::uint64_t key_hash = wire::Fnv1a64(params_key);
  return (std::filesystem::path(cache_dir) /
          absl::StrFormat("map-%016x-%016x.mapidx", hash, key_hash))
      .string();
}

MapStore::MapStore(MapStoreOptions options, Metrics* metrics)
    : options_(std::move(options)), metrics_(metrics) {
  fused_ = std::make_unique<FusedMaps>(options_.cache_dir, options_.fusion);
  loader_ = std::thread([this] { Loop(); });
}

MapStore::~MapStore() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  jobs_cv_.notify_all();
  settled_cv_.notify_all();
  loader_.join();
}

absl::Status MapStore::ValidateId(const std::string& id) {
  if (id.empty() || id.size() > 64) {
    return wire::WithReason(absl::InvalidArgumentError("a map id has 1 to 64 characters"),
                            wire::reason::kBadMapId);
  }
  for (char c : id) {
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '.' && c != '_' && c != '-') {
      return wire::WithReason(
          absl::InvalidArgumentError(absl::StrCat(
              "map id '", id, "': only letters, digits, '.', '_' and '-' are allowed")),
          wire::reason::kBadMapId);
    }
  }
  return absl::OkStatus();
}

absl::Status MapStore::LoadFile(const std::string& id, const std::string& path) {
  if (path.empty()) return absl::InvalidArgumentError("no map path given");
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    return wire::WithReason(
        absl::NotFoundError(absl::StrCat("map file not found on the server: ", path)),
        wire::reason::kMapFileNotFound, {{"path", path}});
  }
  const std::uintmax_t bytes = std::filesystem::file_size(path, ec);
  if (!ec && options_.max_file_bytes > 0 && bytes > options_.max_file_bytes) {
    // Permanent (no RetryInfo): the same file is refused again.
    return wire::WithReason(absl::ResourceExhaustedError(absl::StrCat(
                                "the map file has ", bytes, " bytes; this server reads at most ",
                                options_.max_file_bytes)),
                            wire::reason::kFileTooLarge,
                            {{"limit", absl::StrCat(options_.max_file_bytes)}});
  }
  return Enqueue(Job{id, path, nullptr}, path);
}

absl::Status MapStore::AddCloud(const std::string& id, CloudPtr cloud, const std::string& source) {
  if (cloud == nullptr || cloud->empty())
    return absl::InvalidArgumentError("the map has no points");
  return Enqueue(Job{id, "", std::move(cloud)}, source);
}

absl::Status MapStore::Enqueue(Job job, const std::string& source) {
  if (absl::Status s = ValidateId(job.id); !s.ok()) return s;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (stop_) {
      return wire::WithReason(absl::UnavailableError("the server is shutting down"),
                              wire::reason::kShuttingDown);
    }
    if (maps_.count(job.id) != 0) {
      return wire::WithReason(
          absl::AlreadyExistsError(absl::StrCat("map '", job.id, "' exists already")),
          wire::reason::kMapExists, {{"map_id", job.id}});
    }
    MapSnapshot& m = maps_[job.id];
    m.id = job.id;
    m.source = source;
    m.state = MapState::kLoading;
    jobs_.push_back(std::move(job));
  }
  jobs_cv_.notify_one();
  return absl::OkStatus();
}

absl::StatusOr<MapSnapshot> MapStore::Get(const std::string& id) const {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = maps_.find(id);
  if (it == maps_.end()) return UnknownMap(id);
  return it->second;
}

std::vector<MapSnapshot> MapStore::List() const {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<MapSnapshot> out;
  out.reserve(maps_.size());
  for (const auto& [id, m] : maps_) out.push_back(m);
  return out;
}

absl::StatusOr<MapSnapshot> MapStore::WaitSettled(const std::string& id) const {
  std::unique_lock<std::mutex> lock(mu_);
  auto it = maps_.find(id);
  if (it == maps_.end()) return UnknownMap(id);
  settled_cv_.wait(lock, [&] { return it->second.state != MapState::kLoading || stop_; });
  return it->second;
}

void MapStore::SetListener(std::function<void()> on_change) {
  std::lock_guard<std::mutex> lock(mu_);
  on_change_ = std::move(on_change);
}

void MapStore::Loop() {
  for (;;) {
    Job job;
    {
      std::unique_lock<std::mutex> lock(mu_);
      jobs_cv_.wait(lock, [this] { return stop_ || !jobs_.empty(); });
      if (stop_) return;
      job = std::move(jobs_.front());
      jobs_.pop_front();
    }
    Process(job);
  }
}

void MapStore::SetProgress(const std::string& id, double progress) {
  std::lock_guard<std::mutex> lock(mu_);
  auto& m = maps_[id];
  m.progress = std::max(m.progress, std::min(progress, 0.99));
}

void MapStore::Settle(const std::string& id, MapSnapshot done) {
  std::function<void()> listener;
  {
    std::lock_guard<std::mutex> lock(mu_);
    MapSnapshot& m = maps_[id];
    done.id = m.id;
    done.source = m.source;
    done.progress = done.state == MapState::kReady ? 1.0 : m.progress;
    m = std::move(done);
    listener = on_change_;
  }
  settled_cv_.notify_all();
  if (listener) listener();
}

void MapStore::Process(const Job& job) {
  const auto t0 = Clock::now();
  MapSnapshot out;
  auto fail = [&](const absl::Status& s) {
    spdlog::error("map_id={} state=FAILED error=\"{}\"", job.id, std::string(s.message()));
    out.state = MapState::kFailed;
    out.error = std::string(s.message());
    Settle(job.id, std::move(out));
  };
  if (options_.before_build) options_.before_build(job.id);

  auto cloud = ReadCloud(job, t0, &out);
  if (!cloud.ok()) return fail(cloud.status());
  SetProgress(job.id, 0.1);

  auto align = IndexParams(options_, job.id, **cloud);
  if (!align.ok()) return fail(align.status());
  const std::uint64_t hash = MapIndex::HashCloud(**cloud);
  const std::string key = FeatureParamsKey(align->features);
  SetProgress(job.id, 0.2);

  if (!options_.cache_dir.empty()) LookUpCache(job.id, hash, key, &out);
  if (out.index == nullptr) {
    if (absl::Status s = BuildIndex(job.id, **cloud, *align, &out); !s.ok()) return fail(s);
  }
  const std::shared_ptr<const MapIndex> index = out.index;
  const bool from_cache = out.from_cache;
  SettleReady(job.id, hash, **cloud, t0, std::move(out));
  // A cached index builds its descriptor tree on first use (a built one has it); build it now,
  // after READY, so that requests without the descriptor stages are answered meanwhile and a
  // first one with them waits for this build only, not for its own after a queue.
  if (!from_cache) return;
  const auto t_warm = Clock::now();
  if (absl::Status s = index->WarmUp(); !s.ok()) {
    spdlog::warn("map_id={} descriptor index: {}", job.id, std::string(s.message()));
  } else {
    spdlog::info("map_id={} descriptor index built ms={:.0f}", job.id, MsSince(t_warm));
  }
}

absl::StatusOr<CloudPtr> MapStore::ReadCloud(const Job& job, Clock::time_point t0,
                                             MapSnapshot* out) const {
  if (job.path.empty()) return job.cloud;
  auto loaded = LoadCloud(job.path, options_.load);
  if (!loaded.ok()) return loaded.status();
  const Cloud& cloud = *loaded->cloud;
  out->offset = loaded->offset;
  if (options_.max_points > 0 && cloud.size() > options_.max_points) {
    return absl::ResourceExhaustedError(absl::StrCat("the map has ", cloud.size(),
                                                     " points; this server indexes at most ",
                                                     options_.max_points));
  }
  if (absl::Status s = wire::CheckCloudGeometry(cloud, options_.max_abs_coordinate, true);
      !s.ok()) {
    return s;
  }
  spdlog::info("map_id={} read path={} points={} dropped_nonfinite={} ms={:.0f}", job.id, job.path,
               loaded->points_read, loaded->dropped_nonfinite, MsSince(t0));
  return loaded->cloud;
}

void MapStore::LookUpCache(const std::string& id, std::uint64_t hash, const std::string& key,
                           MapSnapshot* out) {
  out->cache_path = CachePath(options_.cache_dir, hash, key);
  std::error_code ec;
  CacheMiss miss = CacheMiss::kAbsent;
  if (std::filesystem::exists(out->cache_path, ec)) {
    auto cached = MapIndex::Load(out->cache_path);
    if (!cached.ok()) {
      miss = CacheMiss::kUnusable;
      spdlog::warn("map_id={} cache={} unusable, rebuilding: {}", id, out->cache_path,
                   std::string(cached.status().message()));
    } else if (cached->info().content_hash != hash || cached->info().params_key != key) {
      miss = CacheMiss::kStale;
      spdlog::warn("map_id={} cache={} is stale (other content or parameters), rebuilding", id,
                   out->cache_path);
    } else {
      out->from_cache = true;
      out->index = std::make_shared<const MapIndex>(std::move(*cached));
    }
  }
  if (metrics_ != nullptr) {
    if (out->from_cache) {
      metrics_->CacheHit();
    } else {
      metrics_->CacheMissed(miss);
    }
  }
}

absl::Status MapStore::BuildIndex(const std::string& id, const Cloud& cloud,
                                  const AlignParams& align, MapSnapshot* out) {
  auto checks = std::make_shared<std::atomic<int>>(0);
  const auto check_continue = [this, checks, id]() -> absl::Status {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (stop_) return absl::CancelledError("the server is shutting down");
    }
    SetProgress(id, 0.2 + 0.75 * (++*checks) / kBuildChecks);
    return absl::OkStatus();
  };
  auto built = MapIndex::Build(cloud, align, check_continue);
  if (!built.ok()) return built.status();
  out->index = std::make_shared<const MapIndex>(std::move(*built));
  if (!out->cache_path.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(options_.cache_dir, ec);
    if (absl::Status s = out->index->Save(out->cache_path); !s.ok()) {
      spdlog::warn("map_id={} cannot write cache: {}", id, std::string(s.message()));
    }
  }
  return absl::OkStatus();
}

void MapStore::SettleReady(const std::string& id, std::uint64_t hash, const Cloud& cloud,
                           Clock::time_point t0, MapSnapshot out) {
  out.info = out.index->info();
  if (options_.fusion.enabled) {
    auto fused = fused_->Open(id, hash, cloud, &out.fused_from_snapshot);
    if (fused.ok()) {
      out.fused = *fused;
    } else {
      out.fusion_error = std::string(fused.status().message());
      spdlog::warn("map_id={} no fused map: {}", id, out.fusion_error);
    }
  }
  out.state = MapState::kReady;
  out.load_ms = MsSince(t0);
  if (metrics_ != nullptr) {
    metrics_->SetMapSize(id, static_cast<double>(out.info.input_points),
                         static_cast<double>(out.info.voxel_points),
                         static_cast<double>(out.info.descriptors));
  }
  spdlog::info(
      "map_id={} state=READY from_cache={} points={} voxel_points={} descriptors={} "
      "vertical_share={:.3f} build_ms={:.0f} load_ms={:.0f}",
      id, out.from_cache, out.info.input_points, out.info.voxel_points, out.info.descriptors,
      out.info.vertical_share, out.info.build_timings.total, out.load_ms);
  Settle(id, std::move(out));
}

}  // namespace mapalign::server

// FusionService.WatchOctoMap: the current version, then one message per update of the fused map
// (updates that arrive while a message is being written are merged into the next one). Ends OK
// after max_updates updates, or when the client cancels (or the server shuts down).
#include <mutex>

#include "absl/strings/str_cat.h"
#include "proto/convert.h"
#include "proto/fusion_convert.h"
#include "server/fusion_service.h"

namespace mapalign::server {
namespace {

class WatchReactor final : public grpc::ServerWriteReactor<v1::OctoMapUpdate> {
 public:
  WatchReactor(ServiceContext* svc, std::atomic<int>* watches, int max_watches,
               grpc::CallbackServerContext* ctx, const v1::WatchOctoMapRequest& request)
      : watches_(watches), rec_(svc, "WatchOctoMap", svc->RequestId(ctx)) {
    absl::Status s = svc->Authorize(ctx, Role::kRobot);
    if (s.ok()) {
      auto map = FusedMapOf(*svc->maps, *svc->options, request.map_id());
      if (map.ok()) map_ = std::move(*map);
      s = map.status();
    }
    if (s.ok() && watches_->fetch_add(1) >= max_watches) {
      watches_->fetch_sub(1);
      s = wire::BusyError(
          absl::StrCat("more than ", max_watches, " WatchOctoMap streams: retry later"),
          wire::reason::kWatchesFull, BusyRetryDelay(*svc->options));
    } else if (s.ok()) {
      counted_ = true;
    }
    if (!s.ok()) {
      finishing_ = true;
      Finish(wire::ToGrpcStatus(rec_.Done(s)));
      return;
    }
    max_updates_ = request.max_updates();
    std::lock_guard<std::mutex> lock(mu_);
    // Listen first, then read the version: an update in between is either in the version read or
    // delivered to the listener (and dropped there when it is not newer).
    listener_ = map_.fused->AddListener([this](const FusionUpdate& u) { OnUpdate(u); });
    sent_version_ = map_.fused->version();
    current_.set_version(sent_version_);
    current_.set_uid(map_.fused->uid());
    current_.set_initial(true);
    writing_ = true;
    StartWrite(&current_);
  }

  void OnWriteDone(bool ok) override {
    std::unique_lock<std::mutex> lock(mu_);
    writing_ = false;
    if (!ok) return End(lock, absl::CancelledError("the client went away"));
    if (!current_.initial()) ++updates_sent_;
    if (max_updates_ > 0 && updates_sent_ >= max_updates_) return End(lock, absl::OkStatus());
    if (cancelled_) return End(lock, absl::CancelledError("cancelled"));
    WritePending();
  }

  void OnCancel() override {
    std::unique_lock<std::mutex> lock(mu_);
    cancelled_ = true;
    if (!writing_) End(lock, absl::CancelledError("cancelled"));
  }

  void OnDone() override {
    if (counted_) watches_->fetch_sub(1);
    delete this;
  }

 private:
  // From the thread that updated the map (listeners_mu_ of the map held).
  void OnUpdate(const FusionUpdate& u) {
    std::lock_guard<std::mutex> lock(mu_);
    if (finishing_ || u.version <= sent_version_) return;
    pending_version_ = std::max(pending_version_, u.version);
    pending_box_.extend(u.changed);
    pending_points_ += u.points;
    if (!writing_) WritePending();
  }

  // Under mu_.
  void WritePending() {
    if (pending_version_ <= sent_version_) return;
    current_.Clear();
    current_.set_version(pending_version_);
    current_.set_uid(map_.fused->uid());
    if (!pending_box_.isEmpty()) wire::BoxToProto(pending_box_, current_.mutable_changed());
    current_.set_points(pending_points_);
    sent_version_ = pending_version_;
    pending_box_.setEmpty();
    pending_points_ = 0;
    writing_ = true;
    StartWrite(&current_);
  }

  // Called with mu_ held; releases it. The listener is removed without mu_ (a running listener
  // call waits for mu_, and RemoveListener waits for that call).
  void End(std::unique_lock<std::mutex>& lock, const absl::Status& s) {
    if (finishing_) return;
    finishing_ = true;
    const int id = listener_;
    lock.unlock();
    if (id != 0) map_.fused->RemoveListener(id);
    Finish(wire::ToGrpcStatus(rec_.Done(s)));
  }

  std::atomic<int>* watches_;
  bool counted_ = false;
  RpcRecord rec_;
  MapSnapshot map_;
  std::mutex mu_;
  int listener_ = 0;
  std::uint64_t max_updates_ = 0, updates_sent_ = 0;
  std::uint64_t sent_version_ = 0, pending_version_ = 0, pending_points_ = 0;
  Eigen::AlignedBox3d pending_box_;
  v1::OctoMapUpdate current_;
  bool writing_ = false, finishing_ = false, cancelled_ = false;
};

}  // namespace

grpc::ServerWriteReactor<v1::OctoMapUpdate>* FusionServiceImpl::WatchOctoMap(
    grpc::CallbackServerContext* ctx, const v1::WatchOctoMapRequest* request) {
  return new WatchReactor(svc_, &watches_, kMaxWatches, ctx, *request);
}

}  // namespace mapalign::server

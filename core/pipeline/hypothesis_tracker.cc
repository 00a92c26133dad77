#include "core/pipeline/hypothesis_tracker.h"

#include <algorithm>
#include <limits>

namespace mapalign {
namespace {

// Probabilities are floored so that one alignment that misses a placement cannot rule it out
// for good (log 0).
constexpr double kFloor = 1e-6;

// For each hypothesis, the index in `tracks` of the track it continues (-1: none). Each
// hypothesis (most probable first) continues the nearest unmatched track in its gate.
std::vector<int> MatchTracks(const std::vector<Hypothesis>& hypotheses,
                             const std::vector<TrackedHypothesis>& tracks,
                             const HypothesisTrackerParams& params) {
  std::vector<int> match(hypotheses.size(), -1);
  std::vector<char> taken(tracks.size(), 0);
  std::vector<std::size_t> order(hypotheses.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return hypotheses[a].confidence > hypotheses[b].confidence;
  });
  for (const std::size_t i : order) {
    double best = std::numeric_limits<double>::infinity();
    for (std::size_t j = 0; j < tracks.size(); ++j) {
      if (taken[j] || !IsNearDuplicate(hypotheses[i].T_map_submap, tracks[j].T_map_odom,
                                       params.match_translation, params.match_rotation)) {
        continue;
      }
      const double d =
          (hypotheses[i].T_map_submap.translation() - tracks[j].T_map_odom.translation()).norm();
      if (d < best) {
        best = d;
        match[i] = static_cast<int>(j);
      }
    }
    if (match[i] >= 0) taken[match[i]] = 1;
  }
  return match;
}

// Sorts *tracks most probable first, moves the belief of those beyond max_tracks to *none and
// drops them, then scales the tracks and *none to sum to 1 (all cleared, *none = 1, when they
// cannot be).
void NormaliseBelief(int max_tracks, std::vector<TrackedHypothesis>* tracks, double* none) {
  std::stable_sort(tracks->begin(), tracks->end(),
                   [](const TrackedHypothesis& a, const TrackedHypothesis& b) {
                     return a.probability > b.probability;
                   });
  if (tracks->size() > static_cast<std::size_t>(max_tracks)) {
    for (std::size_t j = max_tracks; j < tracks->size(); ++j) {
      *none += (*tracks)[j].probability;
    }
    tracks->resize(max_tracks);
  }
  double total = *none;
  for (const auto& t : *tracks) total += t.probability;
  if (!(total > 0) || !std::isfinite(total)) {  // cannot happen with floored likelihoods
    tracks->clear();
    *none = 1.0;
    return;
  }
  for (auto& t : *tracks) t.probability /= total;
  *none /= total;
}

}  // namespace

HypothesisTracker::HypothesisTracker(const HypothesisTrackerParams& params) : params_(params) {}

absl::Status HypothesisTracker::Validate(const HypothesisTrackerParams& p) {
  if (!(p.match_translation > 0) || !std::isfinite(p.match_translation) ||
      !(p.match_rotation > 0) || !std::isfinite(p.match_rotation)) {
    return absl::InvalidArgumentError("tracker: match_translation and match_rotation must be > 0");
  }
  if (!(p.new_data_exponent >= 0 && p.new_data_exponent <= 1)) {
    return absl::InvalidArgumentError("tracker: new_data_exponent must be in [0, 1]");
  }
  if (p.max_tracks < 1) return absl::InvalidArgumentError("tracker: max_tracks must be >= 1");
  if (p.stable_alignments < 0) {
    return absl::InvalidArgumentError("tracker: stable_alignments must be >= 0");
  }
  if (p.stable_alignments > 0 &&
      (!(p.stable_translation > 0) || !std::isfinite(p.stable_translation) ||
       !(p.stable_rotation > 0) || !std::isfinite(p.stable_rotation) || !(p.stable_margin >= 1) ||
       !std::isfinite(p.stable_margin) ||
       !(p.stable_probability > 0 && p.stable_probability < 1))) {
    return absl::InvalidArgumentError(
        "tracker: stable_translation and stable_rotation must be > 0, stable_margin >= 1 and "
        "stable_probability in (0, 1)");
  }
  return absl::OkStatus();
}

void HypothesisTracker::Update(const std::vector<Hypothesis>& hypotheses, double new_share) {
  // The alignment's weight: the share of its sub-map that is new, to the configured power; the
  // first alignment is all the session knows.
  const double fresh = updates_ == 0 ? 1.0 : std::clamp(new_share, kFloor, 1.0);
  const double weight = std::isfinite(fresh) ? std::pow(fresh, params_.new_data_exponent) : kFloor;
  ++updates_;

  double listed = 0.0;
  for (const Hypothesis& h : hypotheses) listed += std::clamp(h.confidence, 0.0, 1.0);
  const double p_none = std::max(kFloor, 1.0 - listed);
  const double l_none = std::pow(p_none, weight);

  const std::vector<int> match = MatchTracks(hypotheses, tracks_, params_);

  // Bayes, tempered: every belief times its likelihood to the weight, then normalised.
  std::vector<double> l_track(tracks_.size(), l_none);
  for (std::size_t i = 0; i < hypotheses.size(); ++i) {
    if (match[i] < 0) continue;
    TrackedHypothesis& t = tracks_[match[i]];
    l_track[match[i]] = std::pow(std::max(kFloor, hypotheses[i].confidence), weight);
    t.T_map_odom = hypotheses[i].T_map_submap;
    t.latest = hypotheses[i];
    ++t.updates;
  }
  for (std::size_t j = 0; j < tracks_.size(); ++j) tracks_[j].probability *= l_track[j];
  const double none_before = none_;
  for (std::size_t i = 0; i < hypotheses.size(); ++i) {
    if (match[i] >= 0) continue;
    TrackedHypothesis t;
    t.T_map_odom = hypotheses[i].T_map_submap;
    t.latest = hypotheses[i];
    t.updates = 1;
    // A new placement was part of "none" until now.
    t.probability = none_before * std::pow(std::max(kFloor, hypotheses[i].confidence), weight);
    tracks_.push_back(t);
  }
  none_ = none_before * l_none;

  NormaliseBelief(params_.max_tracks, &tracks_, &none_);
  UpdateStability(hypotheses);
}

void HypothesisTracker::UpdateStability(const std::vector<Hypothesis>& hypotheses) {
  stable_track_ = -1;
  const int n = params_.stable_alignments;
  if (n <= 0) return;
  // This alignment's best and whether it leads its second by the margin.
  const Hypothesis* best = nullptr;
  double second = 0.0;
  for (const Hypothesis& h : hypotheses) {
    if (best == nullptr || h.confidence > best->confidence) {
      if (best != nullptr) second = std::max(second, best->confidence);
      best = &h;
    } else {
      second = std::max(second, h.confidence);
    }
  }
  const bool leads =
      best != nullptr && best->confidence > 0 && best->confidence >= params_.stable_margin * second;
  recent_best_.emplace_back(leads, leads ? best->T_map_submap : Eigen::Isometry3d::Identity());
  if (recent_best_.size() > static_cast<std::size_t>(n)) recent_best_.erase(recent_best_.begin());
  if (recent_best_.size() < static_cast<std::size_t>(n)) return;
  const Eigen::Isometry3d& latest = recent_best_.back().second;
  for (const auto& [ok, T] : recent_best_) {
    if (!ok || !IsNearDuplicate(T, latest, params_.stable_translation, params_.stable_rotation)) {
      return;
    }
  }
  // The track the latest best continued or started follows its pose exactly.
  for (std::size_t j = 0; j < tracks_.size(); ++j) {
    if (tracks_[j].T_map_odom.matrix() == latest.matrix()) {
      stable_track_ = static_cast<int>(j);
      return;
    }
  }
}

double HypothesisTracker::ShownScale() const {
  if (stable_track_ < 0) return 1.0;
  const double p = tracks_[stable_track_].probability;
  if (p >= params_.stable_probability) return 1.0;
  return (1.0 - params_.stable_probability) / (1.0 - p);
}

std::vector<TrackedHypothesis> HypothesisTracker::Belief() const {
  std::vector<TrackedHypothesis> shown = tracks_;
  if (stable_track_ < 0) return shown;
  const double scale = ShownScale();
  for (std::size_t j = 0; j < shown.size(); ++j) {
    if (static_cast<int>(j) == stable_track_) {
      shown[j].stable = true;
      shown[j].probability = std::max(shown[j].probability, params_.stable_probability);
    } else {
      shown[j].probability *= scale;
    }
  }
  std::stable_sort(shown.begin(), shown.end(),
                   [](const TrackedHypothesis& a, const TrackedHypothesis& b) {
                     return a.probability > b.probability;
                   });
  return shown;
}

double HypothesisTracker::none() const { return none_ * ShownScale(); }

}  // namespace mapalign

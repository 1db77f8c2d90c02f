#include "core/relocalization/confirmation.hpp"

#include <algorithm>
#include <cmath>

namespace splam::core {

const char* confirm_status_name(ConfirmStatus s) {
  switch (s) {
    case ConfirmStatus::kPending: return "pending";
    case ConfirmStatus::kConfirmed: return "confirmed";
    case ConfirmStatus::kAmbiguous: return "ambiguous";
  }
  return "?";
}

RelocConfirmer::RelocConfirmer(const RelocConfirmParams& params) : params_(params) {
  tracks_.resize(static_cast<std::size_t>(std::max(params_.max_tracks, 1)));
}

void RelocConfirmer::reset() {
  for (Track& t : tracks_) t = Track{};
  have_odom_ = false;
}

ConfirmResult RelocConfirmer::add(const GlobalMatcher& gm, const Pose2& T_odom_base) {
  // 1. Every place carried by the odometry since the last scan, refined and scored on this one.
  const Pose2 d = have_odom_ ? between(T_odom_last_, T_odom_base) : Pose2{};
  T_odom_last_ = T_odom_base;
  have_odom_ = true;
  for (Track& t : tracks_) {
    t.hit = false;
    if (!t.alive) continue;
    const RelocHypothesis h = gm.score(gm.refine(t.T_map_base * d));
    t.alive = h.fit >= params_.keep_fit;
    if (!t.alive) continue;
    t.T_map_base = h.T_map_base;
    t.fit = h.fit;
    t.streak++;
    t.hit = true;
  }
  // 2. The scan's own hypotheses at places no track holds start new tracks.
  for (const RelocHypothesis& h : gm.hypotheses()) {
    if (h.fit < params_.min_fit) continue;
    bool held = false;
    for (const Track& t : tracks_)
      held = held || (t.alive && std::hypot(t.T_map_base.x_m - h.T_map_base.x_m, t.T_map_base.y_m - h.T_map_base.y_m) <=
                                     params_.agree_m &&
                      std::abs(wrap_angle(t.T_map_base.th_rad - h.T_map_base.th_rad)) <= params_.agree_rad);
    if (held) continue;
    Track* slot = nullptr;  // a free track, else the youngest (ties: the worst fitting)
    for (Track& t : tracks_)
      if (!t.alive) {
        slot = &t;
        break;
      }
    if (!slot)
      for (Track& t : tracks_)
        if (t.streak <= 1 && (!slot || t.fit < slot->fit)) slot = &t;
    if (!slot) continue;
    *slot = Track{h.T_map_base, 1, h.fit, true, true};
  }

  // 3. The verdict.
  ConfirmResult r;
  const Track* top = nullptr;
  for (const Track& t : tracks_) {
    if (!t.alive) continue;
    ++r.tracks;
    if (t.streak >= params_.scans_needed) ++r.agreeing_tracks;
    if (!top || t.streak > top->streak || (t.streak == top->streak && t.fit > top->fit)) top = &t;
  }
  if (!top) return r;
  r.T_map_base = top->T_map_base;
  r.streak = top->streak;
  if (top->streak < params_.scans_needed) return r;
  // Every other place alive must fit clearly worse (the matcher's own margin).
  const GlobalMatcherParams& mp = gm.params();
  bool clear = true;
  for (const Track& t : tracks_)
    if (t.alive && &t != top && 1.0 - t.fit < mp.miss_ratio * std::max(1.0 - top->fit, mp.miss_floor)) clear = false;
  r.status = clear ? ConfirmStatus::kConfirmed : ConfirmStatus::kAmbiguous;
  return r;
}

}  // namespace splam::core

#include "firmware_host/eval/relations.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <numbers>
#include <sstream>

#include "firmware_host/io/carmen_log.hpp"

namespace splam::host::eval {

bool load_relations(const std::filesystem::path& path, std::vector<Relation>& out, std::string& error) {
  out.clear();
  std::ifstream f(path);
  if (!f) {
    error = "cannot open relations file " + path.string();
    return false;
  }
  std::string line;
  std::size_t line_number = 0;
  while (std::getline(f, line)) {
    ++line_number;
    const auto first = line.find_first_not_of(" \t\r");
    if (first == std::string::npos || line[first] == '#') continue;
    std::istringstream in(line);
    double v[8];
    for (double& x : v) in >> x;
    if (!in) {
      error = path.string() + ":" + std::to_string(line_number) +
              ": expected 8 numbers 't1 t2 x y z roll pitch yaw'";
      return false;
    }
    out.push_back({v[0], v[1], {v[2], v[3], core::wrap_angle(v[7])}});
  }
  return true;
}

bool load_clf_poses(const std::filesystem::path& path, std::vector<TimedPose>& out, std::string& error,
                    PoseSlot slot) {
  out.clear();
  io::CarmenReader reader;
  if (!reader.open(path)) {
    error = reader.error();
    return false;
  }
  io::CarmenRecord r;
  while (reader.next(r)) {
    if (r.kind != io::CarmenKind::kFlaser) continue;
    out.push_back({r.ipc_timestamp.s, slot == PoseSlot::kOdometry ? r.odom : r.pose});
  }
  if (reader.issue_count() > 0) {
    error = reader.issues().front().to_string() + " (" + std::to_string(reader.issue_count()) + " malformed lines)";
    return false;
  }
  if (out.empty()) {
    error = path.string() + ": no FLASER lines";
    return false;
  }
  std::stable_sort(out.begin(), out.end(), [](const TimedPose& a, const TimedPose& b) { return a.t_s < b.t_s; });
  return true;
}

namespace {

const TimedPose* nearest(const std::vector<TimedPose>& poses, double t, double max_gap_s) {
  auto it = std::lower_bound(poses.begin(), poses.end(), t, [](const TimedPose& p, double v) { return p.t_s < v; });
  const TimedPose* best = nullptr;
  if (it != poses.end()) best = &*it;
  if (it != poses.begin()) {
    const TimedPose* prev = &*(it - 1);
    if (best == nullptr || std::abs(prev->t_s - t) < std::abs(best->t_s - t)) best = prev;
  }
  if (best == nullptr || std::abs(best->t_s - t) > max_gap_s) return nullptr;
  return best;
}

ErrorStats stats(const std::vector<double>& trans, const std::vector<double>& rot) {
  ErrorStats s;
  s.count = trans.size();
  if (s.count == 0) return s;
  auto mean_std = [](const std::vector<double>& v, double& mean, double& sd) {
    double sum = 0.0;
    for (double x : v) sum += x;
    mean = sum / static_cast<double>(v.size());
    double ss = 0.0;
    for (double x : v) ss += (x - mean) * (x - mean);
    sd = v.size() > 1 ? std::sqrt(ss / static_cast<double>(v.size() - 1)) : 0.0;
  };
  mean_std(trans, s.trans_mean_m, s.trans_std_m);
  mean_std(rot, s.rot_mean_deg, s.rot_std_deg);
  return s;
}

}  // namespace

RelationsResult evaluate_relations(const std::vector<TimedPose>& poses, const std::vector<Relation>& relations,
                                   const RelationsOptions& options) {
  RelationsResult result;
  result.relations = relations.size();
  std::vector<double> all_t, all_r, loc_t, loc_r;
  for (const Relation& rel : relations) {
    const TimedPose* a = nearest(poses, rel.t1_s, options.max_gap_s);
    const TimedPose* b = nearest(poses, rel.t2_s, options.max_gap_s);
    if (a == nullptr || b == nullptr) {
      ++result.skipped;
      continue;
    }
    const core::Pose2 est = core::between(a->pose, b->pose);
    const double dx = est.x_m - rel.T_1_2.x_m, dy = est.y_m - rel.T_1_2.y_m;
    const double dth = core::wrap_angle(est.th_rad - rel.T_1_2.th_rad);
    const double e_t = std::hypot(dx, dy), e_r = std::abs(dth) * 180.0 / std::numbers::pi;
    all_t.push_back(e_t);
    all_r.push_back(e_r);
    if (std::abs(rel.t2_s - rel.t1_s) <= options.local_max_dt_s) {
      loc_t.push_back(e_t);
      loc_r.push_back(e_r);
    }
  }
  result.used = all_t.size();
  result.all = stats(all_t, all_r);
  result.local = stats(loc_t, loc_r);
  return result;
}

std::string format_relations(const RelationsResult& r) {
  char buf[512];
  std::snprintf(buf, sizeof buf,
                "relations %zu used %zu\n"
                "all trans_m %.5f %.5f rot_deg %.4f %.4f\n"
                "local trans_m %.5f %.5f rot_deg %.4f %.4f\n",
                r.relations, r.used, r.all.trans_mean_m, r.all.trans_std_m, r.all.rot_mean_deg, r.all.rot_std_deg,
                r.local.trans_mean_m, r.local.trans_std_m, r.local.rot_mean_deg, r.local.rot_std_deg);
  std::string s = buf;
  if (r.skipped > 0) s += "skipped " + std::to_string(r.skipped) + " (no pose within 0.1 s)\n";
  return s;
}

}  // namespace splam::host::eval

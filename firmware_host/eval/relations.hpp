#pragma once
// The relation metric of Kuemmerle et al. 2009 (see ../shared/data/README.md): for each relation
// (t1, t2, true pose of t2 in t1) compare inv(P(t1)) * P(t2) of a trajectory, component by
// component (angle wrapped), and report mean and sample std of the translational error
// hypot(dx, dy) in metres and of |dtheta| in degrees, over all relations and the local ones
// (|t2 - t1| <= 10 s). A relation time with no trajectory pose within max_gap_s is skipped.
#include <cstddef>
#include <filesystem>
#include <string>
#include <vector>

#include "core/geometry/pose2.hpp"

namespace splam::host::eval {

struct Relation {
  double t1_s = 0.0;
  double t2_s = 0.0;
  core::Pose2 T_1_2;  // true pose at t2 in the frame of the pose at t1
};

struct TimedPose {
  double t_s = 0.0;
  core::Pose2 pose;
};

/// Reads `t1 t2 x y z roll pitch yaw` lines (blank lines and '#' comments skipped). False and a
/// message naming file and line on a malformed line.
bool load_relations(const std::filesystem::path& path, std::vector<Relation>& out, std::string& error);

enum class PoseSlot { kLaserPose, kOdometry };  // first or second FLASER pose triple

/// The FLASER poses of a CARMEN log (the odometry slot by default, which the Freiburg evaluator
/// reads), sorted by ipc_timestamp.
bool load_clf_poses(const std::filesystem::path& path, std::vector<TimedPose>& out, std::string& error,
                    PoseSlot slot = PoseSlot::kOdometry);

struct ErrorStats {
  std::size_t count = 0;
  double trans_mean_m = 0.0, trans_std_m = 0.0;
  double rot_mean_deg = 0.0, rot_std_deg = 0.0;
};

struct RelationsResult {
  std::size_t relations = 0;
  std::size_t used = 0;
  std::size_t skipped = 0;  // a time with no pose within max_gap_s
  ErrorStats all, local;
};

struct RelationsOptions {
  double local_max_dt_s = 10.0;
  double max_gap_s = 0.1;
};

/// Scores poses (sorted by time) against relations.
RelationsResult evaluate_relations(const std::vector<TimedPose>& poses, const std::vector<Relation>& relations,
                                   const RelationsOptions& options = {});

/// The three lines splam-eval prints: "relations N used M", "all trans_m ...", "local trans_m ...".
std::string format_relations(const RelationsResult& r);

}  // namespace splam::host::eval

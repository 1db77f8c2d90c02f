#pragma once
// The global matcher (issue 18; the paper's kidnapping, section 4): pose hypotheses of the robot
// from one scan's features against the whole map, independent of the current estimate.
//   1. Observed lines (and curves straight enough to be lines) are paired; each non-parallel
//      pair fixes a frame (the intersection, the two directions), looked up in the index's bucket
//      of map pairs with the same angle (RelocIndex). A map pair whose line extents contain the
//      observed ones (and whose ends are where the observation sees true wall ends) gives a pose.
//   2. The poses vote in a coarse (x, y, theta) table: the true pose collects the votes of every
//      observed pair, a wrong one rarely more than one or two.
//   3. The best voted poses are scored by how well the scan's points fit the map there: point to
//      curve with the localizer's robust kernel (Huber at LocalizerParams::huber_m, points beyond
//      the gate count as misses), thinned; the best few distinct ones are refined by robust
//      Gauss-Newton point to curve (as the localizer's pose correction, without its prior) and
//      scored again with all points.
//   4. The verdict: accepted only when the best fits well and clearly better than the best
//      hypothesis that is elsewhere (the runner-up); two good fits far apart are ambiguous, and
//      reported as such with both poses.
// Pure: no I/O, threads, clocks or logging. Buffers come from the params' capacities at
// construction; match() does not allocate. The index grows with the map (sync()).
#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "core/features/feature.hpp"
#include "core/geometry/pose2.hpp"
#include "core/map/feature_map.hpp"
#include "core/relocalization/reloc_index.hpp"

namespace splam::core {

struct GlobalMatcherParams {
  Pose2 T_base_laser{};  // the laser on the base (the FeatureSet is in the laser frame)
  RelocIndexParams index{};

  // Observed lines.
  int max_observed_lines = 24;          // the longest ones are paired
  double min_observed_length_m = 0.4;
  double observed_straight_m = 0.03;    // an observed curve this close to its chord is a line
  // Pair matching.
  double pair_angle_tolerance_rad = 0.05;  // observed and map pair angles agree within this
  double extent_tolerance_m = 0.3;       // observed extents may stick out of the map's by this
  double end_tolerance_m = 0.25;         // a located observed wall end lies this close to the map's end
  // Single wall ends: a located end of an observed feature (its point and the wall's direction
  // out of it) against each end mark of the map gives a pose too (a corridor of parallel walls
  // has no pairs, but its door jambs).
  int max_observed_ends = 32;
  double end_vote_weight = 0.5;    // one end is weaker evidence than a pair of lines
  // Votes.
  double vote_cell_m = 0.3;
  double vote_cell_rad = 0.1;
  int vote_capacity = 1 << 17;          // distinct vote cells per scan (power of two)
  // Scoring and refinement.
  int max_candidates = 1000;   // vote cells scored (coarsely: the true place often has few votes on real data)
  int score_points = 80;       // points for the coarse score
  int max_points = 360;        // points for refinement and the final score
  int refine_count = 12;       // distinct candidates refined
  int refine_iterations = 10;
  double huber_m = 0.03;       // the localizer's kernel (LocalizerParams::huber_m)
  double gate_min_m = 0.08;    // the refinement's gate shrinks to max(this, 4 rms + 2 cm) from index.gate_m
  double support_m = 0.05;     // a point this close to the map supports the pose (reported)
  // The final score counts a beam that passes through a map wall before its point (shortened by
  // this) as a miss: a wrong pose in a repetitive building sees through walls.
  bool see_through = true;
  double see_through_margin_m = 0.15;
  // Verdict.
  double min_fit = 0.55;            // hypotheses below this fit (in [0, 1]) are no candidate place
  double accept_fit = 0.85;         // accepted only at this fit or better (below: not found)
  double miss_ratio = 1.5;          // accepted: the runner-up misses this many times more than the best ...
  double miss_floor = 0.03;         // ... whose misses count as at least this (map and range noise: below
                                    // it, two places fit equally well whatever the decimals say)
  double distinct_m = 0.5;          // hypotheses farther apart than this (or distinct_rad) are different places
  double distinct_rad = 0.26;
};

enum class RelocStatus : std::uint8_t {
  kAccepted,   // one hypothesis, clearly better than any other place
  kAmbiguous,  // two (or more) places fit about equally well: best and runner_up
  kNotFound,   // nothing fits well enough (or no hypothesis at all)
};
const char* reloc_status_name(RelocStatus s);

struct RelocHypothesis {
  Pose2 T_map_base{};
  double fit = 0.0;      // 1 - mean robust cost of the points, normalised to [0, 1]
  double support = 0.0;  // share of the points within support_m of the map
  double rms_m = 0.0;    // of the points within the gate
  double votes = 0.0;
};

struct GlobalMatchResult {
  RelocStatus status = RelocStatus::kNotFound;
  RelocHypothesis best{}, runner_up{};
  bool has_runner_up = false;
  int observed_lines = 0;
  int observed_pairs = 0;
  int observed_ends = 0;
  int end_matches = 0;     // map ends that gave a pose
  int pair_matches = 0;    // map pairs that gave a pose
  int vote_cells = 0;
  int votes_dropped = 0;   // vote table full
  int candidates = 0;      // vote cells scored
  int hypotheses = 0;      // distinct refined hypotheses (GlobalMatcher::hypotheses())
};

class GlobalMatcher {
 public:
  explicit GlobalMatcher(const GlobalMatcherParams& params = {});

  const GlobalMatcherParams& params() const { return params_; }
  const RelocIndex& index() const { return index_; }
  /// The index in step with the map: call after the map changed (allocates as the index grows).
  int sync(const FeatureMap& map) { return index_.sync(map); }
  void clear() { index_.clear(); }

  /// [rt] Hypotheses for one scan's features (laser frame, FeatureExtractor's output) against the
  /// whole indexed map (sync() first). No estimate is used.
  GlobalMatchResult match(const FeatureSet& fs);
  /// The distinct refined hypotheses of the last match, best first.
  std::span<const RelocHypothesis> hypotheses() const { return {refined_.data(), static_cast<std::size_t>(refined_count_)}; }

  /// [rt] The fit of the last match's points at a pose (the score of step 3, all points).
  RelocHypothesis score(const Pose2& T_map_base, bool all_points = true) const;
  /// [rt] Robust Gauss-Newton point to curve of the last match's points from `seed`.
  Pose2 refine(const Pose2& seed) const;

 private:
  struct ObsLine {
    Vec2 a, b;          // base frame
    bool end_a = false;  // a / b is a located true wall end
    bool end_b = false;
    Vec2 end_pa{0.0, 0.0}, end_pb{0.0, 0.0};
    double length = 0.0;
  };
  struct Vote {
    std::int32_t ix, iy, ith;
    float weight;
    float sx, sy, sc, ss;  // relative to the cell's corner (float keeps the table small)
    bool used;
  };
  struct Candidate {
    Pose2 T;
    double votes;
    RelocHypothesis h;
    bool kept;  // refined (suppresses the candidates near it)
  };

  struct ObsEnd {
    Vec2 p;          // base frame
    double out_th;   // heading of the wall's direction out of the end
    double length;   // of its feature
  };
  void collect_lines(const FeatureSet& fs, GlobalMatchResult& r);
  void match_ends(GlobalMatchResult& r);
  void collect_points(const FeatureSet& fs);
  void match_pair(const ObsLine& l1, const ObsLine& l2, GlobalMatchResult& r);
  void vote(const Pose2& T, double weight, GlobalMatchResult& r);
  bool distinct(const Pose2& a, const Pose2& b) const;

  GlobalMatcherParams params_;
  RelocIndex index_;
  std::vector<ObsLine> lines_;
  int line_count_ = 0;
  std::vector<ObsEnd> ends_;
  int end_count_ = 0;
  std::vector<Vec2> points_;  // base frame, thinned to max_points
  Vec2 laser_origin_{0.0, 0.0};  // base frame
  int point_count_ = 0;
  std::vector<Vote> votes_;
  std::vector<int> used_;
  int used_count_ = 0;
  std::vector<Candidate> candidates_;
  std::vector<RelocHypothesis> refined_;
  int refined_count_ = 0;
};

}  // namespace splam::core

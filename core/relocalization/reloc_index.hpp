#pragma once
// The global matcher's view of the map, kept in step with it by sync(): a snapshot of the map's
// curves as segments in a uniform grid (point-to-curve distances for scoring, independent of the
// map's own grid so that the map stays const), and an index of line pairs keyed by the angle
// between the two lines (hypothesis lookup).
//
// A pair of non-parallel lines fixes a full pose: the intersection of the two (infinite) lines
// and their directions. Each line's extent is kept as an interval along its direction from the
// intersection, so that an observed pair (a part of each wall) can be checked to lie inside the
// map pair's extents; where the observation sees a true wall end, the map's end must be there too.
// Only pairs one scan can see together are kept (intersection within pair_reach_m of both lines),
// so the index grows linearly with the map and a lookup touches only one angle bucket.
//
// sync() re-indexes only the features that appeared, disappeared or moved by more than
// reindex_move_m since the last sync (entries of the old shape are dropped lazily: each entry
// carries its feature's version), so its cost follows the map's changes, not its size (beyond one
// cheap pass over the slots). sync() may allocate (the index grows with the map); the queries do not.
#include <array>
#include <cstdint>
#include <span>
#include <unordered_map>
#include <vector>

#include "core/geometry/pose2.hpp"
#include "core/map/feature_map.hpp"

namespace splam::core {

struct RelocIndexParams {
  double cell_m = 0.5;              // segment grid cell
  double gate_m = 0.3;              // a cell lists the segments within this of any of its points
  double min_line_length_m = 0.4;   // shorter map lines give no pairs
  double straight_tolerance_m = 0.03;  // a map curve this close to its chord counts as a line
  double min_pair_angle_rad = 0.44;    // 25 deg: flatter pairs locate their intersection badly
  double pair_reach_m = 6.0;           // the intersection within this of both lines (one scan sees both)
  double angle_bin_rad = 0.035;        // 2 deg buckets of the pair index
  double line_cell_m = 2.0;            // coarse grid of lines (finding a line's partners)
  double reindex_move_m = 0.03;        // a feature moved less keeps its entries
  double simplify_tolerance_m = 0.01;  // curve polylines simplified to this for the segment grid
};

/// A pair of lines in the canonical frame: directions u1, u2 (unit, pointing from the
/// intersection X toward each line's middle) with the signed angle from u1 to u2 in (0, pi);
/// each line's extent [lo, hi] along its direction from X.
struct LinePair {
  Vec2 x{0.0, 0.0};
  double th1_rad = 0.0;   // heading of u1
  double alpha_rad = 0.0; // signed angle from u1 to u2, (0, pi)
  double lo1 = 0.0, hi1 = 0.0, lo2 = 0.0, hi2 = 0.0;
};

/// [rt] The canonical pair of segments (a1, b1), (a2, b2), or false when they are too close to
/// parallel or their intersection is beyond reach of either (no allocation).
bool make_line_pair(const Vec2& a1, const Vec2& b1, const Vec2& a2, const Vec2& b2, double min_angle_rad,
                    double reach_m, LinePair& out);

struct NearestSegment {
  Vec2 point{0.0, 0.0};   // closest point
  Vec2 normal{0.0, 0.0};  // unit normal of the segment
  double distance_m = 0.0;
  bool at_end = false;    // clamped to an end of the segment (no information across it)
  bool found = false;
};

/// A located wall end of the map (an end mark: a corner, a door jamb).
struct EndEntry {
  Vec2 p{0.0, 0.0};
  double out_th_rad = 0.0;  // heading of the wall's direction out of it
  double length_m = 0.0;    // of its feature
  std::int32_t slot = 0;
  std::uint32_t version = 0;
};

class RelocIndex {
 public:
  struct PairEntry {
    LinePair pair;
    std::int32_t slot1 = 0, slot2 = 0;
    std::uint32_t version1 = 0, version2 = 0;
  };

  explicit RelocIndex(const RelocIndexParams& params = {});

  const RelocIndexParams& params() const { return params_; }
  void clear();
  /// Brings the index in step with the map (may allocate: the index grows with the map).
  /// Returns how many features were (re)indexed.
  int sync(const FeatureMap& map);

  /// [rt] The closest indexed segment to p within the gate (found false when none).
  NearestSegment nearest(const Vec2& p) const;
  /// [rt] True when the segment from `from` to `to` crosses an indexed segment (a beam seeing
  /// through a wall of the map).
  bool blocked(const Vec2& from, const Vec2& to) const;
  /// [rt] The map's located wall ends (stale ones included: check valid()).
  std::span<const EndEntry> ends() const { return ends_; }
  bool valid(const EndEntry& e) const { return version_of(e.slot) == e.version; }
  /// [rt] The pair entries of one angle bucket (stale ones included: check valid()).
  std::span<const PairEntry> bucket(int b) const;
  int bucket_of(double alpha_rad) const;
  int bucket_count() const { return static_cast<int>(buckets_.size()); }
  /// [rt] The entry still describes the current shapes of both its lines.
  bool valid(const PairEntry& e) const {
    return version_of(e.slot1) == e.version1 && version_of(e.slot2) == e.version2;
  }

  int line_count() const { return live_lines_; }
  std::size_t pair_entries() const { return pair_total_; }
  std::size_t segment_entries() const { return seg_total_; }

 private:
  struct SegEntry {
    float ax, ay, bx, by;
    std::int32_t slot;
    std::uint32_t version;
    std::uint8_t ends;  // bit 0: a is the curve's end, bit 1: b is
  };
  struct LineEntry {
    std::int32_t slot;
    std::uint32_t version;
  };
  struct SlotState {
    std::uint32_t id = 0;
    std::uint32_t version = 0;
    bool present = false;
    bool is_line = false;  // indexed as a line (pairs)
    int vertex_count = 0;
    Vec2 first{0.0, 0.0}, mid{0.0, 0.0}, last{0.0, 0.0};  // shape signature
    Vec2 la{0.0, 0.0}, lb{0.0, 0.0};                       // the line's ends (is_line)
    std::array<Vec2, 2> mark_p{Vec2::Zero(), Vec2::Zero()};  // end marks when indexed
    std::uint8_t marks = 0;                                  // bit k: mark k indexed
  };

  std::uint32_t version_of(std::int32_t slot) const { return slots_[static_cast<std::size_t>(slot)].version; }
  static std::uint64_t cell_key(std::int32_t cx, std::int32_t cy) {
    return (static_cast<std::uint64_t>(static_cast<std::uint32_t>(cx)) << 32) | static_cast<std::uint32_t>(cy);
  }
  bool changed(const SlotState& s, const MapFeature& f, std::span<const Vec2> poly) const;
  void index_segments(int slot, std::span<const Vec2> poly);
  void add_segment(int slot, std::uint32_t version, const Vec2& a, const Vec2& b, std::uint8_t ends);
  void index_line_cells(int slot);
  void pair_line(int slot, std::span<const std::uint8_t> changed_now);
  void compact();

  RelocIndexParams params_;
  std::vector<SlotState> slots_;
  std::unordered_map<std::uint64_t, std::vector<SegEntry>> seg_cells_;
  std::unordered_map<std::uint64_t, std::vector<LineEntry>> line_cells_;
  std::vector<std::vector<PairEntry>> buckets_;
  std::vector<EndEntry> ends_;
  std::size_t ends_at_compact_ = 0;
  std::vector<std::uint32_t> stamp_;  // per slot: partner query dedup
  std::uint32_t query_stamp_ = 0;
  std::vector<Vec2> simplified_;      // scratch
  std::vector<int> dp_stack_;
  std::vector<std::uint8_t> keep_;
  std::vector<int> changed_list_;
  std::vector<std::uint8_t> changed_flag_;
  std::size_t seg_total_ = 0, pair_total_ = 0, line_cell_total_ = 0;
  std::size_t seg_at_compact_ = 0, pair_at_compact_ = 0, line_at_compact_ = 0;  // live entries at the last compaction
  int live_lines_ = 0;
};

}  // namespace splam::core

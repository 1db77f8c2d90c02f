#pragma once
// The simulated floor plan (format `splam-world/1`, /work/shared/specs/world-format.md): walls as
// segments and circular arcs (B-splines flattened to segments within 0.5 mm at load), bucketed in
// a uniform grid so that a ray walks only the cells it crosses. Immutable after loading, so one
// World may be shared by any number of threads.
#include <cstdint>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "core/geometry/pose2.hpp"

namespace splam::hil {

/// A world file that breaks the format. The message names the file, the element (index and id)
/// and what is wrong, e.g. `corridors.json: walls[3] (id "door-2"): arc radius must be > 0 (got -1)`.
struct WorldError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

/// The robot footprint of the spec: a disk of this radius centred on the pose.
inline constexpr double kRobotRadius_m = 0.26;
/// B-splines are flattened to chords that stay within this distance of the curve.
inline constexpr double kSplineTolerance_m = 0.0005;

struct RayHit {
  double range_m = 0.0;        // distance from the ray origin to the hit
  int element = -1;            // index into the file's `walls` array
  double incidence_rad = 0.0;  // angle between the beam and the wall normal, in [0, pi/2]
};

enum class WallType : std::uint8_t { kSegment, kPolyline, kArc, kCircle, kBSpline };
const char* wall_type_name(WallType t);

/// One element of the file's `walls`, as written (for drawing and summaries).
struct WallElement {
  WallType type = WallType::kSegment;
  std::string id;                // empty when the file gives none
  std::vector<core::Vec2> points;  // segment: from,to; polyline: points; bspline: control points
  bool closed = false;           // polyline
  core::Vec2 center{0.0, 0.0};   // arc, circle
  double radius_m = 0.0;         // arc, circle
  double start_deg = 0.0, end_deg = 360.0;  // arc (circle: 0..360)
  int degree = 0;                // bspline
  /// A drawable polyline: the points for segments/polylines (closed ones repeat the first point),
  /// the flattened curve for B-splines, arcs and circles sampled every 2 degrees.
  std::vector<core::Vec2> outline;
};

/// Primitive the ray caster works on: every element becomes segments and/or arcs.
struct WallSegment {
  core::Vec2 a, b;
  int element;
};
struct WallArc {
  core::Vec2 center;
  double radius_m;
  double start_rad;  // counter-clockwise from start_rad over span_rad
  double span_rad;   // 2*pi for a circle
  int element;
  core::Vec2 start_dir{1.0, 0.0}, end_dir{1.0, 0.0};  // unit directions of the two ends

  /// Is the direction d (from the centre, any length) within the arc's span? No trigonometry.
  bool covers(const core::Vec2& d) const {
    if (span_rad >= 2.0 * 3.14159265358979323846) return true;
    const double c0 = start_dir.x() * d.y() - start_dir.y() * d.x();  // d left of the start
    const double c1 = d.x() * end_dir.y() - d.y() * end_dir.x();      // d right of the end
    if (span_rad <= 3.14159265358979323846) return c0 >= 0.0 && c1 >= 0.0;
    // More than a half turn: d is in unless strictly inside the complementary wedge.
    const double e0 = end_dir.x() * d.y() - end_dir.y() * d.x(), e1 = d.x() * start_dir.y() - d.y() * start_dir.x();
    return !(e0 > 0.0 && e1 > 0.0);
  }
};

struct Box2 {
  core::Vec2 min{0.0, 0.0}, max{0.0, 0.0};
  double width_m() const { return max.x() - min.x(); }
  double height_m() const { return max.y() - min.y(); }
};

class World {
 public:
  /// Reads, validates (every rule of the spec) and indexes a world file. Throws WorldError.
  static World load_file(const std::filesystem::path& path);
  /// The same from text; `name_for_errors` stands for the file name in messages.
  static World load_string(std::string_view json, std::string name_for_errors);

  const std::string& name() const { return name_; }
  const std::string& notes() const { return notes_; }
  const std::string& source() const { return source_; }  // file (or name_for_errors)
  core::Pose2 start() const { return start_; }

  /// [rt] First hit of the beam from `origin` along `angle_rad` within (0, max_range_m]; nullopt
  /// when nothing is hit. Exact for segments, arcs and circles. No allocation, thread-safe.
  std::optional<RayHit> ray_cast(core::Vec2 origin, double angle_rad, double max_range_m) const;

  /// [rt] True when a disk of `radius_m` at `center` touches or crosses any wall.
  bool disk_collides(core::Vec2 center, double radius_m = kRobotRadius_m) const;
  /// [rt] Distance from `p` to the nearest wall (and that wall's element index when asked).
  double clearance_m(core::Vec2 p, int* element = nullptr) const;

  /// Bounding box of every wall.
  const Box2& bounds() const { return bounds_; }
  const std::vector<WallElement>& elements() const { return elements_; }
  const std::vector<WallSegment>& segments() const { return segments_; }
  const std::vector<WallArc>& arcs() const { return arcs_; }

  /// "walls[3] (id \"door\")": how messages name an element.
  std::string describe_element(int element) const;

 private:
  World() = default;
  void build_index();
  template <class Fn>
  void for_each_in_box(const Box2& box, Fn&& fn) const;
  double brute_force_clearance(core::Vec2 p, int* element) const;

  std::string name_, notes_, source_;
  core::Pose2 start_;
  std::vector<WallElement> elements_;
  std::vector<WallSegment> segments_;
  std::vector<WallArc> arcs_;
  Box2 bounds_;

  // Uniform grid over bounds_ (plus a margin): cell c holds primitive refs
  // refs_[cell_begin_[c] .. cell_begin_[c+1]); a ref >= 0 is a segment, ~ref an arc.
  double cell_m_ = 0.5;
  core::Vec2 grid_origin_{0.0, 0.0};
  int nx_ = 0, ny_ = 0;
  std::vector<std::uint32_t> cell_begin_;
  std::vector<std::int32_t> refs_;

  friend class WorldBuilder;
};

/// Evaluates a clamped uniform B-spline (spec `bspline`) at u in [0, 1] (de Boor).
core::Vec2 bspline_point(const std::vector<core::Vec2>& control, int degree, double u);

}  // namespace splam::hil

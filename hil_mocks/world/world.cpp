#include "hil_mocks/world/world.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <fstream>
#include <limits>
#include <numbers>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

#include "hil_mocks/world/free_space.hpp"

namespace splam::hil {

using core::Vec2;
using Json = nlohmann::json;

namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kTwoPi = 2.0 * std::numbers::pi;
// A ray does not hit the wall it starts on (a beam leaving a surface).
constexpr double kMinHit_m = 1e-9;

double cross(const Vec2& a, const Vec2& b) { return a.x() * b.y() - a.y() * b.x(); }

double wrap_2pi(double a) {
  a = std::fmod(a, kTwoPi);
  return a < 0.0 ? a + kTwoPi : a;
}

bool angle_in_arc(const WallArc& arc, double angle_rad) {
  if (arc.span_rad >= kTwoPi) return true;
  return wrap_2pi(angle_rad - arc.start_rad) <= arc.span_rad;
}

WallArc make_arc(Vec2 c, double r, double a0, double span, int element) {
  WallArc a{c, r, a0, span, element};
  a.start_dir = Vec2(std::cos(a0), std::sin(a0));
  a.end_dir = Vec2(std::cos(a0 + span), std::sin(a0 + span));
  return a;
}

double point_segment_distance(const Vec2& p, const Vec2& a, const Vec2& b) {
  const Vec2 ab = b - a;
  const double len2 = ab.squaredNorm();
  double t = len2 > 0.0 ? (p - a).dot(ab) / len2 : 0.0;
  t = std::clamp(t, 0.0, 1.0);
  return (a + t * ab - p).norm();
}

Vec2 arc_point(const WallArc& arc, double angle_rad) {
  return arc.center + arc.radius_m * Vec2(std::cos(angle_rad), std::sin(angle_rad));
}

double point_arc_distance(const Vec2& p, const WallArc& arc) {
  const Vec2 d = p - arc.center;
  const double r = d.norm();
  if (r < 1e-12) return arc.radius_m;
  if (arc.covers(d)) return std::abs(r - arc.radius_m);
  const double d0 = (arc_point(arc, arc.start_rad) - p).norm();
  const double d1 = (arc_point(arc, arc.start_rad + arc.span_rad) - p).norm();
  return std::min(d0, d1);
}

// Segment hit: origin o, unit direction d; returns t or +inf.
double ray_segment(const Vec2& o, const Vec2& d, const WallSegment& s, Vec2* normal) {
  const Vec2 e = s.b - s.a;
  const double denom = cross(d, e);
  if (std::abs(denom) < 1e-15) return std::numeric_limits<double>::infinity();  // parallel
  const Vec2 ao = s.a - o;
  const double t = cross(ao, e) / denom;
  const double u = cross(ao, d) / denom;
  if (t < kMinHit_m || u < 0.0 || u > 1.0) return std::numeric_limits<double>::infinity();
  *normal = Vec2(-e.y(), e.x());
  return t;
}

double ray_arc(const Vec2& o, const Vec2& d, const WallArc& arc, Vec2* normal) {
  const Vec2 oc = o - arc.center;
  const double b = d.dot(oc);
  const double c = oc.squaredNorm() - arc.radius_m * arc.radius_m;
  const double disc = b * b - c;
  if (disc < 0.0) return std::numeric_limits<double>::infinity();
  const double sq = std::sqrt(disc);
  for (const double t : {-b - sq, -b + sq}) {
    if (t < kMinHit_m) continue;
    const Vec2 p = oc + t * d;
    if (arc.covers(p)) {
      *normal = p;
      return t;
    }
  }
  return std::numeric_limits<double>::infinity();
}

double incidence(const Vec2& d, const Vec2& normal) {
  const double n = normal.norm();
  if (n <= 0.0) return 0.0;
  return std::acos(std::min(1.0, std::abs(d.dot(normal)) / n));
}

Box2 arc_box(const WallArc& arc) {
  Vec2 p0 = arc_point(arc, arc.start_rad), p1 = arc_point(arc, arc.start_rad + arc.span_rad);
  Box2 b{p0.cwiseMin(p1), p0.cwiseMax(p1)};
  for (int k = 0; k < 4; ++k) {  // the axis extremes the arc passes over
    const double a = k * kPi / 2;
    if (angle_in_arc(arc, a)) {
      const Vec2 p = arc_point(arc, a);
      b.min = b.min.cwiseMin(p);
      b.max = b.max.cwiseMax(p);
    }
  }
  return b;
}

// Does segment a-b meet the closed box? (slab clipping)
bool segment_meets_box(const Vec2& a, const Vec2& b, const Box2& box) {
  double t0 = 0.0, t1 = 1.0;
  const Vec2 d = b - a;
  for (int k = 0; k < 2; ++k) {
    if (std::abs(d[k]) < 1e-15) {
      if (a[k] < box.min[k] || a[k] > box.max[k]) return false;
      continue;
    }
    double ta = (box.min[k] - a[k]) / d[k], tb = (box.max[k] - a[k]) / d[k];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
    if (t0 > t1) return false;
  }
  return true;
}

// Does the circle of the arc cross the box (ignoring its angular span, a superset)?
bool circle_meets_box(const WallArc& arc, const Box2& box) {
  const Vec2 nearest = arc.center.cwiseMax(box.min).cwiseMin(box.max);
  const double dmin = (nearest - arc.center).norm();
  double dmax = 0.0;
  for (const Vec2& corner : {box.min, box.max, Vec2(box.min.x(), box.max.y()), Vec2(box.max.x(), box.min.y())})
    dmax = std::max(dmax, (corner - arc.center).norm());
  return dmin <= arc.radius_m && arc.radius_m <= dmax;
}

// ---- loading -------------------------------------------------------------------------------

class Loader {
 public:
  explicit Loader(std::string file) : file_(std::move(file)) {}

  [[noreturn]] void fail(const std::string& what) const { throw WorldError(file_ + ": " + what); }
  [[noreturn]] void fail_element(std::size_t i, const Json& el, const std::string& what) const {
    std::string who = "walls[" + std::to_string(i) + "]";
    if (el.is_object() && el.contains("id") && el["id"].is_string())
      who += " (id \"" + el["id"].get<std::string>() + "\")";
    fail(who + ": " + what);
  }

  static std::string num(double v) {
    std::ostringstream s;
    s << v;
    return s.str();
  }

  double number(std::size_t i, const Json& el, const char* key) const {
    if (!el.contains(key)) fail_element(i, el, std::string("missing key \"") + key + "\"");
    const Json& v = el[key];
    if (!v.is_number()) fail_element(i, el, std::string("\"") + key + "\" must be a number");
    const double d = v.get<double>();
    if (!std::isfinite(d)) fail_element(i, el, std::string("\"") + key + "\" must be finite");
    return d;
  }

  Vec2 point(std::size_t i, const Json& el, const Json& v, const std::string& what) const {
    if (!v.is_array() || v.size() != 2 || !v[0].is_number() || !v[1].is_number())
      fail_element(i, el, what + " must be a point [x, y] of two numbers");
    const Vec2 p(v[0].get<double>(), v[1].get<double>());
    if (!p.allFinite()) fail_element(i, el, what + " must be finite");
    return p;
  }

  std::vector<Vec2> points(std::size_t i, const Json& el, const char* key) const {
    if (!el.contains(key)) fail_element(i, el, std::string("missing key \"") + key + "\"");
    const Json& v = el[key];
    if (!v.is_array()) fail_element(i, el, std::string("\"") + key + "\" must be an array of points");
    std::vector<Vec2> out;
    for (std::size_t k = 0; k < v.size(); ++k)
      out.push_back(point(i, el, v[k], std::string(key) + "[" + std::to_string(k) + "]"));
    return out;
  }

  void check_keys(std::size_t i, const Json& el, std::initializer_list<const char*> required,
                  std::initializer_list<const char*> optional) const {
    for (const char* k : required)
      if (!el.contains(k)) fail_element(i, el, std::string("missing key \"") + k + "\"");
    for (auto it = el.begin(); it != el.end(); ++it) {
      const std::string& k = it.key();
      bool known = k == "type" || k == "id";
      for (const char* r : required) known = known || k == r;
      for (const char* o : optional) known = known || k == o;
      if (!known) fail_element(i, el, "unknown key \"" + k + "\"");
    }
  }

  WallElement element(std::size_t i, const Json& el) const {
    if (!el.is_object()) fail_element(i, el, "must be an object");
    if (!el.contains("type")) fail_element(i, el, "missing key \"type\"");
    if (!el["type"].is_string()) fail_element(i, el, "\"type\" must be a string");
    if (el.contains("id") && !el["id"].is_string()) fail_element(i, el, "\"id\" must be a string");
    WallElement w;
    if (el.contains("id")) w.id = el["id"].get<std::string>();
    const std::string type = el["type"].get<std::string>();
    if (type == "segment") {
      check_keys(i, el, {"from", "to"}, {});
      w.type = WallType::kSegment;
      w.points = {point(i, el, el["from"], "\"from\""), point(i, el, el["to"], "\"to\"")};
      if (w.points[0] == w.points[1]) fail_element(i, el, "segment \"from\" and \"to\" must differ");
    } else if (type == "polyline") {
      check_keys(i, el, {"points"}, {"closed"});
      w.type = WallType::kPolyline;
      w.points = points(i, el, "points");
      if (w.points.size() < 2)
        fail_element(i, el, "polyline needs at least 2 points (got " + std::to_string(w.points.size()) + ")");
      if (el.contains("closed")) {
        if (!el["closed"].is_boolean()) fail_element(i, el, "\"closed\" must be true or false");
        w.closed = el["closed"].get<bool>();
      }
    } else if (type == "arc" || type == "circle") {
      const bool arc = type == "arc";
      if (arc)
        check_keys(i, el, {"center", "radius", "start_deg", "end_deg"}, {});
      else
        check_keys(i, el, {"center", "radius"}, {});
      w.type = arc ? WallType::kArc : WallType::kCircle;
      w.center = point(i, el, el["center"], "\"center\"");
      w.radius_m = number(i, el, "radius");
      if (!(w.radius_m > 0.0)) fail_element(i, el, type + " radius must be > 0 (got " + num(w.radius_m) + ")");
      if (arc) {
        w.start_deg = number(i, el, "start_deg");
        w.end_deg = number(i, el, "end_deg");
        if (!(w.end_deg > w.start_deg))
          fail_element(i, el, "arc end_deg (" + num(w.end_deg) + ") must be greater than start_deg (" +
                                  num(w.start_deg) + ")");
        if (w.end_deg - w.start_deg > 360.0)
          fail_element(i, el, "arc spans " + num(w.end_deg - w.start_deg) + " deg, more than 360");
      }
    } else if (type == "bspline") {
      check_keys(i, el, {"control_points"}, {"degree"});
      w.type = WallType::kBSpline;
      w.degree = 3;
      if (el.contains("degree")) {
        const Json& d = el["degree"];
        if (!d.is_number_integer() && !(d.is_number_float() && d.get<double>() == std::floor(d.get<double>())))
          fail_element(i, el, "bspline \"degree\" must be an integer");
        const double dv = d.get<double>();
        if (dv < 1 || dv > 5) fail_element(i, el, "bspline degree must be 1 to 5 (got " + num(dv) + ")");
        w.degree = static_cast<int>(dv);
      }
      w.points = points(i, el, "control_points");
      if (static_cast<int>(w.points.size()) < w.degree + 1)
        fail_element(i, el, "bspline of degree " + std::to_string(w.degree) + " needs at least " +
                                std::to_string(w.degree + 1) + " control points (got " +
                                std::to_string(w.points.size()) + ")");
    } else {
      fail_element(i, el, "unknown type \"" + type + "\" (segment, polyline, arc, circle or bspline)");
    }
    return w;
  }

  std::string file_;
};

void flatten_bspline(const std::vector<Vec2>& ctrl, int degree, double u0, const Vec2& p0, double u1,
                     const Vec2& p1, int depth, std::vector<Vec2>& out) {
  // Test the chord against the curve at three inner points, so an S-bend between the ends is seen.
  bool flat = depth >= 3;
  if (flat) {
    for (const double s : {0.25, 0.5, 0.75}) {
      const Vec2 q = bspline_point(ctrl, degree, u0 + s * (u1 - u0));
      if (point_segment_distance(q, p0, p1) > kSplineTolerance_m) {
        flat = false;
        break;
      }
    }
  }
  if (flat || depth >= 24) {
    out.push_back(p1);
    return;
  }
  const double um = 0.5 * (u0 + u1);
  const Vec2 pm = bspline_point(ctrl, degree, um);
  flatten_bspline(ctrl, degree, u0, p0, um, pm, depth + 1, out);
  flatten_bspline(ctrl, degree, um, pm, u1, p1, depth + 1, out);
}

}  // namespace

const char* wall_type_name(WallType t) {
  switch (t) {
    case WallType::kSegment: return "segment";
    case WallType::kPolyline: return "polyline";
    case WallType::kArc: return "arc";
    case WallType::kCircle: return "circle";
    case WallType::kBSpline: return "bspline";
  }
  return "?";
}

Vec2 bspline_point(const std::vector<Vec2>& control, int degree, double u) {
  const int n = static_cast<int>(control.size()) - 1;  // last control index
  const int p = degree;
  const int spans = n - p + 1;                           // knot spans of non-zero length
  auto knot = [&](int i) -> double {
    if (i <= p) return 0.0;
    if (i >= n + 1) return 1.0;
    return static_cast<double>(i - p) / spans;
  };
  u = std::clamp(u, 0.0, 1.0);
  int k = p + static_cast<int>(std::floor(u * spans));  // knot span index: knot(k) <= u < knot(k+1)
  k = std::min(k, n);
  std::array<Vec2, 6> d;
  for (int j = 0; j <= p; ++j) d[j] = control[j + k - p];
  for (int r = 1; r <= p; ++r) {
    for (int j = p; j >= r; --j) {
      const double lo = knot(j + k - p), hi = knot(j + 1 + k - r);
      const double alpha = hi > lo ? (u - lo) / (hi - lo) : 0.0;
      d[j] = (1.0 - alpha) * d[j - 1] + alpha * d[j];
    }
  }
  return d[p];
}

std::string World::describe_element(int element) const {
  std::string s = "walls[" + std::to_string(element) + "]";
  if (element >= 0 && element < static_cast<int>(elements_.size()) && !elements_[element].id.empty())
    s += " (id \"" + elements_[element].id + "\")";
  return s;
}

World World::load_file(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw WorldError(path.string() + ": cannot open the world file");
  std::stringstream ss;
  ss << in.rdbuf();
  return load_string(ss.str(), path.string());
}

World World::load_string(std::string_view text, std::string file) {
  Loader L(file);
  Json j;
  try {
    j = Json::parse(text);
  } catch (const Json::parse_error& e) {
    L.fail(std::string("not valid JSON: ") + e.what());
  }
  if (!j.is_object()) L.fail("the top level must be a JSON object");
  for (auto it = j.begin(); it != j.end(); ++it) {
    static const std::set<std::string> known = {"format", "name", "start", "walls", "notes"};
    if (!known.count(it.key())) L.fail("unknown top-level key \"" + it.key() + "\"");
  }
  if (!j.contains("format")) L.fail("missing \"format\" (must be \"splam-world/1\")");
  if (!j["format"].is_string() || j["format"].get<std::string>() != "splam-world/1")
    L.fail("\"format\" must be exactly \"splam-world/1\" (got " + j["format"].dump() + ")");
  if (!j.contains("name") || !j["name"].is_string() || j["name"].get<std::string>().empty())
    L.fail("\"name\" must be a non-empty string");
  World w;
  w.source_ = file;
  w.name_ = j["name"].get<std::string>();
  if (j.contains("notes")) {
    if (!j["notes"].is_string()) L.fail("\"notes\" must be a string");
    w.notes_ = j["notes"].get<std::string>();
  }
  if (!j.contains("start") || !j["start"].is_object()) L.fail("\"start\" must be an object {x, y, theta}");
  const Json& st = j["start"];
  for (auto it = st.begin(); it != st.end(); ++it)
    if (it.key() != "x" && it.key() != "y" && it.key() != "theta") L.fail("start: unknown key \"" + it.key() + "\"");
  for (const char* k : {"x", "y", "theta"})
    if (!st.contains(k) || !st[k].is_number()) L.fail(std::string("start: \"") + k + "\" must be a number");
  w.start_ = core::Pose2{st["x"].get<double>(), st["y"].get<double>(), st["theta"].get<double>()};
  if (!j.contains("walls") || !j["walls"].is_array()) L.fail("\"walls\" must be an array");
  const Json& walls = j["walls"];
  if (walls.empty()) L.fail("\"walls\" is empty: a world needs walls enclosing the start");
  for (std::size_t i = 0; i < walls.size(); ++i) w.elements_.push_back(L.element(i, walls[i]));

  // Primitives and drawable outlines.
  for (std::size_t i = 0; i < w.elements_.size(); ++i) {
    WallElement& e = w.elements_[i];
    const int idx = static_cast<int>(i);
    auto add_chain = [&](const std::vector<Vec2>& pts) {
      for (std::size_t k = 1; k < pts.size(); ++k)
        if (pts[k] != pts[k - 1]) w.segments_.push_back({pts[k - 1], pts[k], idx});  // skip repeats
    };
    switch (e.type) {
      case WallType::kSegment:
      case WallType::kPolyline:
        e.outline = e.points;
        if (e.closed) e.outline.push_back(e.points.front());
        add_chain(e.outline);
        break;
      case WallType::kArc:
      case WallType::kCircle: {
        const double a0 = e.start_deg * kPi / 180.0;
        const double span = (e.end_deg - e.start_deg) / 360.0 * kTwoPi;  // 360 deg is exactly 2 pi
        w.arcs_.push_back(make_arc(e.center, e.radius_m, a0, span, idx));
        const int n = std::max(2, static_cast<int>(std::ceil(span / (2.0 * kPi / 180.0))));
        for (int k = 0; k <= n; ++k) e.outline.push_back(arc_point(w.arcs_.back(), a0 + span * k / n));
        break;
      }
      case WallType::kBSpline: {
        const int spans = static_cast<int>(e.points.size()) - e.degree;
        e.outline.push_back(bspline_point(e.points, e.degree, 0.0));
        for (int s = 0; s < spans; ++s) {
          const double u0 = static_cast<double>(s) / spans, u1 = static_cast<double>(s + 1) / spans;
          flatten_bspline(e.points, e.degree, u0, bspline_point(e.points, e.degree, u0), u1,
                          bspline_point(e.points, e.degree, u1), 0, e.outline);
        }
        add_chain(e.outline);
        break;
      }
    }
  }
  w.build_index();

  // The start: the whole robot disk clear of every wall.
  int nearest = -1;
  const double clear = w.clearance_m(w.start_.translation(), &nearest);
  if (clear <= kRobotRadius_m) {
    std::ostringstream s;
    s << "start (" << w.start_.x_m << ", " << w.start_.y_m << "): the robot disk (radius " << kRobotRadius_m
      << " m) touches " << w.describe_element(nearest) << " (clearance " << clear << " m)";
    L.fail(s.str());
  }
  // The walls enclose the start: the flood fill of reachable space stays inside the grid.
  const auto leak = FreeSpace::find_leak(w);
  if (leak) {
    std::ostringstream s;
    s << "walls do not enclose the start: the robot can leave the walls' bounding box near (" << leak->x()
      << ", " << leak->y() << ")";
    L.fail(s.str());
  }
  return w;
}

void World::build_index() {
  bool first = true;
  auto grow = [&](const Box2& b) {
    if (first) {
      bounds_ = b;
      first = false;
    } else {
      bounds_.min = bounds_.min.cwiseMin(b.min);
      bounds_.max = bounds_.max.cwiseMax(b.max);
    }
  };
  for (const auto& s : segments_) grow({s.a.cwiseMin(s.b), s.a.cwiseMax(s.b)});
  for (const auto& a : arcs_) grow(arc_box(a));

  grid_origin_ = bounds_.min - Vec2(cell_m_, cell_m_);
  nx_ = static_cast<int>(std::ceil((bounds_.max.x() - grid_origin_.x()) / cell_m_)) + 1;
  ny_ = static_cast<int>(std::ceil((bounds_.max.y() - grid_origin_.y()) / cell_m_)) + 1;
  std::vector<std::vector<std::int32_t>> cells(static_cast<std::size_t>(nx_) * ny_);
  const double pad = 1e-6;  // primitives on a cell border belong to both cells
  auto cell_box = [&](int ix, int iy) {
    const Vec2 lo = grid_origin_ + Vec2(ix * cell_m_, iy * cell_m_);
    return Box2{lo - Vec2(pad, pad), lo + Vec2(cell_m_ + pad, cell_m_ + pad)};
  };
  auto range = [&](const Box2& b, int& x0, int& x1, int& y0, int& y1) {
    x0 = std::clamp(static_cast<int>(std::floor((b.min.x() - pad - grid_origin_.x()) / cell_m_)), 0, nx_ - 1);
    x1 = std::clamp(static_cast<int>(std::floor((b.max.x() + pad - grid_origin_.x()) / cell_m_)), 0, nx_ - 1);
    y0 = std::clamp(static_cast<int>(std::floor((b.min.y() - pad - grid_origin_.y()) / cell_m_)), 0, ny_ - 1);
    y1 = std::clamp(static_cast<int>(std::floor((b.max.y() + pad - grid_origin_.y()) / cell_m_)), 0, ny_ - 1);
  };
  for (std::size_t k = 0; k < segments_.size(); ++k) {
    const auto& s = segments_[k];
    int x0, x1, y0, y1;
    range({s.a.cwiseMin(s.b), s.a.cwiseMax(s.b)}, x0, x1, y0, y1);
    for (int iy = y0; iy <= y1; ++iy)
      for (int ix = x0; ix <= x1; ++ix)
        if (segment_meets_box(s.a, s.b, cell_box(ix, iy)))
          cells[static_cast<std::size_t>(iy) * nx_ + ix].push_back(static_cast<std::int32_t>(k));
  }
  for (std::size_t k = 0; k < arcs_.size(); ++k) {
    int x0, x1, y0, y1;
    range(arc_box(arcs_[k]), x0, x1, y0, y1);
    for (int iy = y0; iy <= y1; ++iy)
      for (int ix = x0; ix <= x1; ++ix)
        if (circle_meets_box(arcs_[k], cell_box(ix, iy)))
          cells[static_cast<std::size_t>(iy) * nx_ + ix].push_back(~static_cast<std::int32_t>(k));
  }
  cell_begin_.assign(cells.size() + 1, 0);
  refs_.clear();
  for (std::size_t c = 0; c < cells.size(); ++c) {
    cell_begin_[c] = static_cast<std::uint32_t>(refs_.size());
    refs_.insert(refs_.end(), cells[c].begin(), cells[c].end());
  }
  cell_begin_[cells.size()] = static_cast<std::uint32_t>(refs_.size());
}

std::optional<RayHit> World::ray_cast(Vec2 origin, double angle_rad, double max_range_m) const {
  if (!(max_range_m > 0.0) || !origin.allFinite() || !std::isfinite(angle_rad)) return std::nullopt;
  const Vec2 d(std::cos(angle_rad), std::sin(angle_rad));
  // Clip the ray to the grid, then walk cells (Amanatides-Woo) testing their primitives.
  double t_enter = 0.0, t_exit = max_range_m;
  const Vec2 gmax = grid_origin_ + Vec2(nx_ * cell_m_, ny_ * cell_m_);
  for (int k = 0; k < 2; ++k) {
    if (std::abs(d[k]) < 1e-15) {
      if (origin[k] < grid_origin_[k] || origin[k] >= gmax[k]) return std::nullopt;
      continue;
    }
    double ta = (grid_origin_[k] - origin[k]) / d[k], tb = (gmax[k] - origin[k]) / d[k];
    if (ta > tb) std::swap(ta, tb);
    t_enter = std::max(t_enter, ta);
    t_exit = std::min(t_exit, tb);
  }
  if (t_enter > t_exit) return std::nullopt;
  const Vec2 p = origin + t_enter * d;
  int ix = std::clamp(static_cast<int>(std::floor((p.x() - grid_origin_.x()) / cell_m_)), 0, nx_ - 1);
  int iy = std::clamp(static_cast<int>(std::floor((p.y() - grid_origin_.y()) / cell_m_)), 0, ny_ - 1);
  const int step_x = d.x() > 0 ? 1 : -1, step_y = d.y() > 0 ? 1 : -1;
  const double inf = std::numeric_limits<double>::infinity();
  const double dt_x = std::abs(d.x()) > 1e-15 ? cell_m_ / std::abs(d.x()) : inf;
  const double dt_y = std::abs(d.y()) > 1e-15 ? cell_m_ / std::abs(d.y()) : inf;
  auto next_boundary = [&](int i, int step, double o, double dk, double g) {
    if (std::abs(dk) <= 1e-15) return inf;
    const double edge = g + (i + (step > 0 ? 1 : 0)) * cell_m_;
    return (edge - o) / dk;
  };
  double t_max_x = next_boundary(ix, step_x, origin.x(), d.x(), grid_origin_.x());
  double t_max_y = next_boundary(iy, step_y, origin.y(), d.y(), grid_origin_.y());

  double best_t = inf;
  Vec2 best_n(0, 0);
  int best_el = -1;
  while (true) {
    const std::size_t c = static_cast<std::size_t>(iy) * nx_ + ix;
    for (std::uint32_t r = cell_begin_[c]; r < cell_begin_[c + 1]; ++r) {
      const std::int32_t ref = refs_[r];
      Vec2 n;
      double t;
      int el;
      if (ref >= 0) {
        t = ray_segment(origin, d, segments_[ref], &n);
        el = segments_[ref].element;
      } else {
        t = ray_arc(origin, d, arcs_[~ref], &n);
        el = arcs_[~ref].element;
      }
      if (t < best_t) {
        best_t = t;
        best_n = n;
        best_el = el;
      }
    }
    const double t_cell_exit = std::min(t_max_x, t_max_y);
    // A hit inside this cell (or before) cannot be beaten by a later cell.
    if (best_t <= t_cell_exit || t_cell_exit > t_exit) break;
    if (t_max_x < t_max_y) {
      ix += step_x;
      t_max_x += dt_x;
      if (ix < 0 || ix >= nx_) break;
    } else {
      iy += step_y;
      t_max_y += dt_y;
      if (iy < 0 || iy >= ny_) break;
    }
  }
  if (best_t > max_range_m) return std::nullopt;
  return RayHit{best_t, best_el, incidence(d, best_n)};
}

template <class Fn>
void World::for_each_in_box(const Box2& b, Fn&& fn) const {
  const int x0 = std::clamp(static_cast<int>(std::floor((b.min.x() - grid_origin_.x()) / cell_m_)), 0, nx_ - 1);
  const int x1 = std::clamp(static_cast<int>(std::floor((b.max.x() - grid_origin_.x()) / cell_m_)), 0, nx_ - 1);
  const int y0 = std::clamp(static_cast<int>(std::floor((b.min.y() - grid_origin_.y()) / cell_m_)), 0, ny_ - 1);
  const int y1 = std::clamp(static_cast<int>(std::floor((b.max.y() - grid_origin_.y()) / cell_m_)), 0, ny_ - 1);
  for (int iy = y0; iy <= y1; ++iy)
    for (int ix = x0; ix <= x1; ++ix) {
      const std::size_t c = static_cast<std::size_t>(iy) * nx_ + ix;
      for (std::uint32_t r = cell_begin_[c]; r < cell_begin_[c + 1]; ++r)
        if (!fn(refs_[r])) return;
    }
}

bool World::disk_collides(Vec2 center, double radius_m) const {
  // Walls outside the grid do not exist: a disk there touches nothing the grid does not hold.
  bool hit = false;
  const Box2 box{center - Vec2(radius_m, radius_m), center + Vec2(radius_m, radius_m)};
  const Vec2 gmax = grid_origin_ + Vec2(nx_ * cell_m_, ny_ * cell_m_);
  if (box.max.x() < grid_origin_.x() || box.max.y() < grid_origin_.y() || box.min.x() > gmax.x() ||
      box.min.y() > gmax.y())
    return false;
  for_each_in_box(box, [&](std::int32_t ref) {
    const double dist = ref >= 0 ? point_segment_distance(center, segments_[ref].a, segments_[ref].b)
                                 : point_arc_distance(center, arcs_[~ref]);
    if (dist <= radius_m) hit = true;
    return !hit;
  });
  return hit;
}

double World::brute_force_clearance(Vec2 p, int* element) const {
  double best = std::numeric_limits<double>::infinity();
  int el = -1;
  for (const auto& s : segments_) {
    const double d = point_segment_distance(p, s.a, s.b);
    if (d < best) best = d, el = s.element;
  }
  for (const auto& a : arcs_) {
    const double d = point_arc_distance(p, a);
    if (d < best) best = d, el = a.element;
  }
  if (element) *element = el;
  return best;
}

double World::clearance_m(Vec2 p, int* element) const {
  const double fx = (p.x() - grid_origin_.x()) / cell_m_, fy = (p.y() - grid_origin_.y()) / cell_m_;
  if (!(fx >= 0 && fy >= 0 && fx < nx_ && fy < ny_)) return brute_force_clearance(p, element);
  const int cx = static_cast<int>(fx), cy = static_cast<int>(fy);
  double best = std::numeric_limits<double>::infinity();
  int best_el = -1;
  const int max_ring = std::max(nx_, ny_);
  auto visit = [&](int ix, int iy) {
    if (ix < 0 || iy < 0 || ix >= nx_ || iy >= ny_) return;
    const std::size_t c = static_cast<std::size_t>(iy) * nx_ + ix;
    for (std::uint32_t r = cell_begin_[c]; r < cell_begin_[c + 1]; ++r) {
      const std::int32_t ref = refs_[r];
      double d;
      int el;
      if (ref >= 0) {
        d = point_segment_distance(p, segments_[ref].a, segments_[ref].b);
        el = segments_[ref].element;
      } else {
        d = point_arc_distance(p, arcs_[~ref]);
        el = arcs_[~ref].element;
      }
      if (d < best) best = d, best_el = el;
    }
  };
  for (int ring = 0; ring <= max_ring; ++ring) {
    if (ring == 0) {
      visit(cx, cy);
    } else {
      for (int k = -ring; k <= ring; ++k) {
        visit(cx + k, cy - ring);
        visit(cx + k, cy + ring);
      }
      for (int k = -ring + 1; k <= ring - 1; ++k) {
        visit(cx - ring, cy + k);
        visit(cx + ring, cy + k);
      }
    }
    // Every cell beyond this ring is at least ring * cell away from p.
    if (best <= ring * cell_m_) break;
  }
  if (element) *element = best_el;
  return best;
}

}  // namespace splam::hil

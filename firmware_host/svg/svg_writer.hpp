#pragma once
// A small SVG writer for plots in world coordinates (metres, y up): the drawing's viewBox is in
// metres, so stroke widths and text sizes are given in metres too. A footer strip below the
// drawing holds the scale bar and the legend. Used for world.svg and map.svg.
#include <filesystem>
#include <string>
#include <vector>

#include "core/geometry/pose2.hpp"

namespace splam::host {

struct SvgStyle {
  std::string stroke = "black";
  double stroke_width_m = 0.05;
  std::string fill = "none";
  double opacity = 1.0;
  std::string dash;  // SVG stroke-dasharray in metres, e.g. "0.2 0.1"; empty: solid
};

/// A path in world coordinates: straight pieces and circular arcs.
class SvgPath {
 public:
  SvgPath& move_to(core::Vec2 p);
  SvgPath& line_to(core::Vec2 p);
  /// Arc of a circle (centre c, radius r) counter-clockwise from the current point's angle
  /// start_rad to end_rad (end > start; spans of 2 pi or more are split).
  SvgPath& arc(core::Vec2 c, double r_m, double start_rad, double end_rad);
  SvgPath& close();
  const std::string& d() const { return d_; }
  bool empty() const { return d_.empty(); }

 private:
  std::string d_;
};

class SvgWriter {
 public:
  /// The drawing covers [min, max] (metres) plus `margin_m` on every side; px_per_m sets the
  /// nominal pixel size of the file.
  SvgWriter(core::Vec2 min, core::Vec2 max, double margin_m = 1.0, double px_per_m = 25.0);

  /// A text size that reads well for this drawing's extent.
  double font_m() const { return font_m_; }

  void line(core::Vec2 a, core::Vec2 b, const SvgStyle& s);
  void polyline(const std::vector<core::Vec2>& pts, const SvgStyle& s, bool closed = false);
  void circle(core::Vec2 c, double r_m, const SvgStyle& s);
  void arc(core::Vec2 c, double r_m, double start_rad, double end_rad, const SvgStyle& s);
  void path(const SvgPath& p, const SvgStyle& s);
  /// anchor: "start", "middle" or "end"; size 0 = font_m().
  void text(core::Vec2 at, const std::string& text, double size_m = 0.0, const std::string& colour = "black",
            const std::string& anchor = "start");
  /// Pose marker: a circle with a heading tick.
  void pose(const core::Pose2& p, double r_m, const SvgStyle& s);
  /// Groups for readers of the file (Inkscape layers, tests).
  void begin_group(const std::string& id);
  void end_group();

  /// A scale bar of `length_m` (0: a round length near a fifth of the width) in the footer.
  void scale_bar(double length_m = 0.0);
  enum class LegendMark { kLine, kDot, kFill };
  void legend(const std::string& label, const SvgStyle& s, LegendMark mark = LegendMark::kLine);
  /// Title lines ('\n' separated) above the footer's scale bar and legend.
  void title(const std::string& t) { title_ = t; }

  std::string str() const;
  /// Writes the file; throws std::runtime_error naming the path on failure.
  void save(const std::filesystem::path& path) const;

 private:
  struct LegendEntry {
    std::string label;
    SvgStyle style;
    LegendMark mark;
  };
  std::string style_attr(const SvgStyle& s) const;
  core::Vec2 min_, max_;
  double margin_m_, px_per_m_, font_m_;
  double scale_bar_m_ = -1.0;  // < 0: none
  std::string title_;
  std::vector<LegendEntry> legend_;
  std::string body_;
};

/// XML-escapes text for element content and attributes.
std::string svg_escape(const std::string& s);

}  // namespace splam::host

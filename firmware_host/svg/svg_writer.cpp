#include "firmware_host/svg/svg_writer.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <numbers>
#include <stdexcept>

namespace splam::host {

using core::Vec2;

namespace {
constexpr double kTwoPi = 2.0 * std::numbers::pi;

// Short fixed-point numbers: millimetres are plenty for metres-based drawings.
std::string n(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3f", v);
  std::string s(buf);
  while (!s.empty() && s.back() == '0') s.pop_back();
  if (!s.empty() && s.back() == '.') s.pop_back();
  if (s == "-0") s = "0";
  return s;
}
// SVG's y axis points down; the world's up.
std::string xy(const Vec2& p) { return n(p.x()) + "," + n(-p.y()); }
}  // namespace

std::string svg_escape(const std::string& s) {
  std::string o;
  for (const char c : s) {
    switch (c) {
      case '&': o += "&amp;"; break;
      case '<': o += "&lt;"; break;
      case '>': o += "&gt;"; break;
      case '"': o += "&quot;"; break;
      default: o += c;
    }
  }
  return o;
}

SvgPath& SvgPath::move_to(Vec2 p) {
  d_ += "M" + xy(p) + " ";
  return *this;
}
SvgPath& SvgPath::line_to(Vec2 p) {
  d_ += "L" + xy(p) + " ";
  return *this;
}
SvgPath& SvgPath::close() {
  d_ += "Z ";
  return *this;
}
SvgPath& SvgPath::arc(Vec2 c, double r, double a0, double a1) {
  auto at = [&](double a) { return Vec2(c.x() + r * std::cos(a), c.y() + r * std::sin(a)); };
  if (d_.empty()) move_to(at(a0));
  // Split into pieces under 180 deg so the large-arc flag is never ambiguous.
  const int pieces = std::max(1, static_cast<int>(std::ceil((a1 - a0) / (0.9 * std::numbers::pi))));
  for (int k = 1; k <= pieces; ++k) {
    const double a = a0 + (a1 - a0) * k / pieces;
    // Counter-clockwise in the world is clockwise on screen (y flipped): sweep flag 0.
    d_ += "A" + n(r) + "," + n(r) + " 0 0 0 " + xy(at(a)) + " ";
  }
  return *this;
}

SvgWriter::SvgWriter(Vec2 min, Vec2 max, double margin_m, double px_per_m)
    : min_(min), max_(max), margin_m_(margin_m), px_per_m_(px_per_m) {
  const double extent = std::max({max.x() - min.x(), max.y() - min.y(), 1.0});
  font_m_ = extent / 45.0;
}

std::string SvgWriter::style_attr(const SvgStyle& s) const {
  std::string a = "stroke=\"" + svg_escape(s.stroke) + "\" stroke-width=\"" + n(s.stroke_width_m) + "\" fill=\"" +
                  svg_escape(s.fill) + "\"";
  if (s.opacity < 1.0) a += " opacity=\"" + n(s.opacity) + "\"";
  if (!s.dash.empty()) a += " stroke-dasharray=\"" + svg_escape(s.dash) + "\"";
  return a;
}

void SvgWriter::line(Vec2 a, Vec2 b, const SvgStyle& s) {
  body_ += "<line x1=\"" + n(a.x()) + "\" y1=\"" + n(-a.y()) + "\" x2=\"" + n(b.x()) + "\" y2=\"" + n(-b.y()) + "\" " +
           style_attr(s) + "/>\n";
}

void SvgWriter::polyline(const std::vector<Vec2>& pts, const SvgStyle& s, bool closed) {
  if (pts.empty()) return;
  std::string p;
  for (const auto& q : pts) p += xy(q) + " ";
  body_ += std::string(closed ? "<polygon" : "<polyline") + " points=\"" + p + "\" " + style_attr(s) +
           " stroke-linejoin=\"round\"/>\n";
}

void SvgWriter::circle(Vec2 c, double r, const SvgStyle& s) {
  body_ += "<circle cx=\"" + n(c.x()) + "\" cy=\"" + n(-c.y()) + "\" r=\"" + n(r) + "\" " + style_attr(s) + "/>\n";
}

void SvgWriter::arc(Vec2 c, double r, double a0, double a1, const SvgStyle& s) {
  if (a1 - a0 >= kTwoPi - 1e-12) return circle(c, r, s);
  SvgPath p;
  p.arc(c, r, a0, a1);
  path(p, s);
}

void SvgWriter::path(const SvgPath& p, const SvgStyle& s) {
  if (p.empty()) return;
  body_ += "<path d=\"" + p.d() + "\" " + style_attr(s) + "/>\n";
}

void SvgWriter::text(Vec2 at, const std::string& t, double size_m, const std::string& colour,
                     const std::string& anchor) {
  body_ += "<text x=\"" + n(at.x()) + "\" y=\"" + n(-at.y()) + "\" font-size=\"" + n(size_m > 0 ? size_m : font_m_) +
           "\" font-family=\"sans-serif\" fill=\"" + svg_escape(colour) + "\" text-anchor=\"" + svg_escape(anchor) +
           "\">" + svg_escape(t) + "</text>\n";
}

void SvgWriter::pose(const core::Pose2& p, double r, const SvgStyle& s) {
  circle(p.translation(), r, s);
  line(p.translation(), p.transform({1.8 * r, 0.0}), s);
}

void SvgWriter::begin_group(const std::string& id) { body_ += "<g id=\"" + svg_escape(id) + "\">\n"; }
void SvgWriter::end_group() { body_ += "</g>\n"; }

void SvgWriter::scale_bar(double length_m) {
  if (length_m <= 0.0) {
    // A round 1, 2 or 5 times a power of ten near a fifth of the width.
    const double target = std::max(0.1, (max_.x() - min_.x()) / 5.0);
    const double p = std::pow(10.0, std::floor(std::log10(target)));
    length_m = p;
    for (const double m : {2.0, 5.0, 10.0})
      if (m * p <= target) length_m = m * p;
  }
  scale_bar_m_ = length_m;
}

void SvgWriter::legend(const std::string& label, const SvgStyle& s, LegendMark mark) {
  legend_.push_back({label, s, mark});
}

std::string SvgWriter::str() const {
  const double f = font_m_;
  const bool footer = scale_bar_m_ > 0.0 || !legend_.empty() || !title_.empty();
  // Footer layout: title line, then the scale bar, then legend entries in rows.
  const double x0 = min_.x() - margin_m_, x1 = max_.x() + margin_m_;
  const double row = 1.6 * f;
  std::string foot;
  double y = min_.y() - margin_m_;  // world y of the footer's top; rows go down from there
  for (std::size_t b = 0; b < title_.size();) {  // one footer row per line of the title
    std::size_t e = title_.find('\n', b);
    if (e == std::string::npos) e = title_.size();
    y -= row;
    foot += "<text x=\"" + n(x0 + f * 0.5) + "\" y=\"" + n(-y) + "\" font-size=\"" + n(f) +
            "\" font-family=\"sans-serif\">" + svg_escape(title_.substr(b, e - b)) + "</text>\n";
    b = e + 1;
  }
  if (scale_bar_m_ > 0.0) {
    y -= row;
    const double bx = x0 + f * 0.5, by = y + 0.3 * f;
    foot += "<g id=\"scale-bar\"><line x1=\"" + n(bx) + "\" y1=\"" + n(-by) + "\" x2=\"" + n(bx + scale_bar_m_) +
            "\" y2=\"" + n(-by) + "\" stroke=\"black\" stroke-width=\"" + n(f * 0.15) + "\"/>";
    for (const double t : {0.0, scale_bar_m_})
      foot += "<line x1=\"" + n(bx + t) + "\" y1=\"" + n(-by + 0.3 * f) + "\" x2=\"" + n(bx + t) + "\" y2=\"" +
              n(-by - 0.3 * f) + "\" stroke=\"black\" stroke-width=\"" + n(f * 0.1) + "\"/>";
    foot += "<text x=\"" + n(bx + scale_bar_m_ + 0.5 * f) + "\" y=\"" + n(-y) + "\" font-size=\"" + n(f) +
            "\" font-family=\"sans-serif\">" + n(scale_bar_m_) + " m</text></g>\n";
  }
  if (!legend_.empty()) {
    foot += "<g id=\"legend\">";
    double lx = x0 + 0.5 * f;
    y -= row;
    for (const auto& e : legend_) {
      const double w = 2.5 * f + 0.6 * f * static_cast<double>(e.label.size()) + 1.5 * f;
      if (lx + w > x1 && lx > x0 + f) {
        lx = x0 + 0.5 * f;
        y -= row;
      }
      const double my = y + 0.35 * f;
      SvgStyle st = e.style;
      switch (e.mark) {
        case LegendMark::kLine:
          st.stroke_width_m = std::max(st.stroke_width_m, 0.12 * f);
          foot += "<line x1=\"" + n(lx) + "\" y1=\"" + n(-my) + "\" x2=\"" + n(lx + 2 * f) + "\" y2=\"" + n(-my) +
                  "\" " + style_attr(st) + "/>";
          break;
        case LegendMark::kDot:
          foot += "<circle cx=\"" + n(lx + f) + "\" cy=\"" + n(-my) + "\" r=\"" + n(0.3 * f) + "\" " + style_attr(st) + "/>";
          break;
        case LegendMark::kFill:
          foot += "<rect x=\"" + n(lx + 0.4 * f) + "\" y=\"" + n(-my - 0.4 * f) + "\" width=\"" + n(1.2 * f) +
                  "\" height=\"" + n(0.8 * f) + "\" " + style_attr(st) + "/>";
          break;
      }
      foot += "<text x=\"" + n(lx + 2.5 * f) + "\" y=\"" + n(-y) + "\" font-size=\"" + n(f) +
              "\" font-family=\"sans-serif\">" + svg_escape(e.label) + "</text>";
      lx += w;
    }
    foot += "</g>\n";
  }
  const double bottom = footer ? y - 0.8 * f : min_.y() - margin_m_;
  const double vx = x0, vy = -(max_.y() + margin_m_), vw = x1 - x0, vh = (max_.y() + margin_m_) - bottom;
  std::string out = "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n";
  out += "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" + n(vw * px_per_m_) + "\" height=\"" + n(vh * px_per_m_) +
         "\" viewBox=\"" + n(vx) + " " + n(vy) + " " + n(vw) + " " + n(vh) + "\">\n";
  out += "<rect x=\"" + n(vx) + "\" y=\"" + n(vy) + "\" width=\"" + n(vw) + "\" height=\"" + n(vh) +
         "\" fill=\"white\"/>\n";
  out += body_ + foot + "</svg>\n";
  return out;
}

void SvgWriter::save(const std::filesystem::path& path) const {
  std::ofstream out(path);
  if (!out) throw std::runtime_error(path.string() + ": cannot write the SVG file");
  out << str();
  if (!out) throw std::runtime_error(path.string() + ": write failed");
}

}  // namespace splam::host

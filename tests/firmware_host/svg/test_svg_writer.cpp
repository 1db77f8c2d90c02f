// The SVG writer (world coordinates, y up, metres) and the world demo that uses it.
#include <catch2/catch.hpp>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <sstream>
#include <string>
#include <unistd.h>

#include <sys/wait.h>

#include "firmware_host/common/exit_codes.hpp"
#include "firmware_host/svg/svg_writer.hpp"
#include "tests/support/shared_data.hpp"

using Catch::Matchers::Contains;
using splam::host::SvgPath;
using splam::host::SvgStyle;
using splam::host::SvgWriter;

TEST_CASE("svg: the viewBox is in metres with y flipped", "[host]") {
  SvgWriter svg({0, 0}, {10, 5}, 1.0, 10.0);
  svg.circle({2, 3}, 0.5, SvgStyle{});
  svg.line({0, 0}, {1, 2}, SvgStyle{"red", 0.1, "none", 1.0, ""});
  const std::string s = svg.str();
  CHECK_THAT(s, Contains("viewBox=\"-1 -6 12 7\""));
  CHECK_THAT(s, Contains("width=\"120\" height=\"70\""));
  CHECK_THAT(s, Contains("<circle cx=\"2\" cy=\"-3\" r=\"0.5\""));
  CHECK_THAT(s, Contains("x2=\"1\" y2=\"-2\" stroke=\"red\" stroke-width=\"0.1\""));
}

TEST_CASE("svg: arcs go counter-clockwise in the world and split beyond 180 deg", "[host]") {
  SvgPath p;
  p.arc({0, 0}, 1.0, 0.0, std::numbers::pi / 2);
  CHECK(p.d() == "M1,0 A1,1 0 0 0 0,-1 ");
  SvgPath q;
  q.arc({0, 0}, 2.0, 0.0, 1.5 * std::numbers::pi);
  // Two pieces of 135 deg each: to (-sqrt2, sqrt2) then (0, -2).
  CHECK(q.d() == "M2,0 A2,2 0 0 0 -1.414,-1.414 A2,2 0 0 0 0,2 ");
  SvgWriter svg({0, 0}, {4, 4});
  svg.arc({2, 2}, 1.0, 0.0, 2 * std::numbers::pi, SvgStyle{});  // a full turn is a circle
  CHECK_THAT(svg.str(), Contains("<circle cx=\"2\" cy=\"-2\" r=\"1\""));
}

TEST_CASE("svg: text is escaped, and scale bar, legend and title go in a footer", "[host]") {
  SvgWriter svg({0, 0}, {10, 5}, 1.0);
  svg.text({1, 1}, "a<b & \"c\"");
  svg.title("line one\nline two");
  svg.scale_bar();
  svg.legend("walls", SvgStyle{});
  svg.legend("hits", SvgStyle{"none", 0, "red", 1, ""}, SvgWriter::LegendMark::kDot);
  const std::string s = svg.str();
  CHECK_THAT(s, Contains("a&lt;b &amp; &quot;c&quot;"));
  CHECK_THAT(s, Contains(">line one</text>"));
  CHECK_THAT(s, Contains(">line two</text>"));
  CHECK_THAT(s, Contains("<g id=\"scale-bar\">"));
  CHECK_THAT(s, Contains(">2 m</text>"));  // a round length near a fifth of the 10 m width
  CHECK_THAT(s, Contains("<g id=\"legend\">"));
  CHECK_THAT(s, Contains(">walls</text>"));
  // The footer grows the drawing downwards: the viewBox is taller than 5 + 2 m.
  const auto vb = s.find("viewBox=\"");
  std::istringstream in(s.substr(vb + 9));
  double x, y, w, h;
  in >> x >> y >> w >> h;
  CHECK(w == Approx(12.0));
  CHECK(h > 7.0 + 4 * svg.font_m());
}

TEST_CASE("svg: save writes the file and names a bad path", "[host]") {
  const auto path = std::filesystem::temp_directory_path() / "splam_test_svg_writer.svg";
  SvgWriter svg({0, 0}, {1, 1});
  svg.polyline({{0, 0}, {1, 1}}, SvgStyle{}, true);
  svg.save(path);
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  CHECK_THAT(ss.str(), Contains("<polygon points=\"0,0 1,-1 \""));
  CHECK_THAT(ss.str(), Contains("</svg>"));
  std::filesystem::remove(path);
  CHECK_THROWS_WITH(svg.save("/nonexistent-dir/x.svg"), Contains("/nonexistent-dir/x.svg"));
}

TEST_CASE("splam-world-demo draws world.svg for every shipped world", "[host]") {
  const auto exe = splam::test::binary_dir() / "bin" / "splam-world-demo";
  if (!std::filesystem::exists(exe)) splam::test::skip_test("splam-world-demo is not built");
  for (const char* world : {"corridors", "rotunda", "office", "twin-wards", "atrium"}) {
    INFO(world);
    const auto out = std::filesystem::temp_directory_path() / (std::string("splam_test_world_demo_") + world + "_" + std::to_string(::getpid()));
    std::filesystem::remove_all(out);
    const std::string cmd = exe.string() + " --out " + out.string() + " --scan-spacing-m 2 --world " +
                            (splam::test::source_dir() / "config/worlds" / (std::string(world) + ".json")).string() +
                            " > " + (out.string() + ".log") + " 2>&1";
    REQUIRE(std::system(cmd.c_str()) == 0);
    std::ifstream in(out / "world.svg");
    std::stringstream ss;
    ss << in.rdbuf();
    const std::string s = ss.str();
    CHECK_THAT(s, Contains("<g id=\"walls\">"));
    CHECK_THAT(s, Contains("<g id=\"beams\">"));
    CHECK_THAT(s, Contains("<g id=\"scale-bar\">"));
    CHECK_THAT(s, Contains(std::string("world ") + world));
    std::ifstream log(out.string() + ".log");
    std::stringstream ls;
    ls << log.rdbuf();
    CHECK_THAT(ls.str(), Contains("coverage: "));
    std::filesystem::remove_all(out);
    std::filesystem::remove(out.string() + ".log");
  }
}

TEST_CASE("splam-world-demo exit codes: usage 64, a malformed world or tour 65, an unwritable output 78", "[host]") {
  const auto exe = splam::test::binary_dir() / "bin" / "splam-world-demo";
  if (!std::filesystem::exists(exe)) splam::test::skip_test("splam-world-demo is not built");
  const auto dir = std::filesystem::temp_directory_path() / ("splam_test_world_demo_exit_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  {
    std::ofstream w(dir / "broken.json");
    w << "{\"walls\": [";
    std::ofstream t(dir / "broken-tour.json");
    t << "{\"world\": \"corridors\", \"waypoints\": [[0, 0]]}";
    std::ofstream f(dir / "a-file");
    f << "not a folder\n";
  }
  auto run = [&](const std::string& args) {
    const int st = std::system((exe.string() + " " + args + " > " + (dir / "log.txt").string() + " 2>&1").c_str());
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  };
  const std::string out = " --out " + (dir / "out").string();
  const std::string world = " --world " + (splam::test::source_dir() / "config/worlds/office.json").string();
  CHECK(run("--bogus") == splam::host::kExitUsage);
  CHECK(run("--world x.json") == splam::host::kExitUsage);  // no --out
  CHECK(run(out + " --scan-spacing-m") == splam::host::kExitUsage);
  CHECK(run(out + " --world " + (dir / "broken.json").string()) == splam::host::kExitData);
  CHECK(run(out + " --world " + (dir / "absent.json").string()) == splam::host::kExitData);
  CHECK(run(out + world + " --tour " + (dir / "broken-tour.json").string()) == splam::host::kExitData);
  CHECK(run(" --out " + (dir / "a-file" / "out").string() + world + " --scan-spacing-m 2") == splam::host::kExitConfig);
  std::filesystem::remove_all(dir);
}

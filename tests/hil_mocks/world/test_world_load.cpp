// The loader: every rule of the spec refused with a message naming the file, the element and
// what is wrong; the spec's own example and every shipped world load.
#include <catch2/catch.hpp>

#include <fstream>
#include <string>

#include "hil_mocks/world/free_space.hpp"
#include "hil_mocks/world/world.hpp"
#include "tests/hil_mocks/world/world_test_util.hpp"

using Catch::Matchers::Contains;
using splam::hil::World;
using splam::hil::WorldError;

namespace {
const char* kBox = R"({"type": "polyline", "points": [[0, 0], [6, 0], [6, 4], [0, 4]], "closed": true})";

std::string world_with(const std::string& element, const std::string& top_extra = "") {
  return R"({"format": "splam-world/1", "name": "t", "start": {"x": 1, "y": 1, "theta": 0}, "walls": [)" +
         std::string(kBox) + (element.empty() ? "" : ", " + element) + "]" + top_extra + "}";
}

void refused(const std::string& json, const std::string& needle) {
  INFO(json);
  REQUIRE_THROWS_AS(World::load_string(json, "bad.json"), WorldError);
  REQUIRE_THROWS_WITH(World::load_string(json, "bad.json"), Contains("bad.json: ") && Contains(needle));
}
}  // namespace

TEST_CASE("the spec's example world loads", "[hil][world]") {
  const World w = World::load_string(R"({
    "format": "splam-world/1", "name": "tiny-room", "start": {"x": 1.0, "y": 1.0, "theta": 0.0},
    "walls": [
      {"type": "polyline", "points": [[0, 0], [6, 0], [6, 4], [0, 4]], "closed": true},
      {"type": "circle", "center": [4.0, 2.0], "radius": 0.3},
      {"type": "arc", "center": [0.0, 4.0], "radius": 1.5, "start_deg": 270, "end_deg": 360}
    ], "notes": "from the spec"})",
                                     "tiny.json");
  CHECK(w.name() == "tiny-room");
  CHECK(w.notes() == "from the spec");
  CHECK(w.start().x_m == 1.0);
  CHECK(w.elements().size() == 3);
  CHECK(w.segments().size() == 4);
  CHECK(w.arcs().size() == 2);
  CHECK(w.bounds().min.x() == Approx(0.0).margin(1e-9));
  CHECK(w.bounds().max.x() == Approx(6.0));
  CHECK(w.bounds().max.y() == Approx(4.0));
}

TEST_CASE("optional keys: id, closed, degree default, bspline with the minimum points", "[hil][world]") {
  const World w = World::load_string(
      world_with(R"({"type": "bspline", "id": "curve", "control_points": [[3, 1], [4, 3], [5, 1], [5.5, 2]]},
                    {"type": "polyline", "points": [[3, 3.5], [4, 3.5]], "closed": false},
                    {"type": "segment", "from": [1, 3], "to": [2, 3], "id": ""})"),
      "ok.json");
  CHECK(w.elements()[1].id == "curve");
  CHECK(w.elements()[1].degree == 3);
  CHECK(w.describe_element(1) == "walls[1] (id \"curve\")");
  CHECK(w.describe_element(2) == "walls[2]");
}

TEST_CASE("top-level rules are enforced", "[hil][world]") {
  refused("{", "not valid JSON");
  refused("[]", "top level must be a JSON object");
  refused(R"({"name": "t", "start": {"x": 1, "y": 1, "theta": 0}, "walls": [)" + std::string(kBox) + "]}",
          "missing \"format\"");
  std::string w = world_with("");
  std::string v = w;
  v.replace(v.find("splam-world/1"), 13, "splam-world/2");
  refused(v, "\"format\" must be exactly \"splam-world/1\"");
  v = w;
  v.replace(v.find("\"name\": \"t\""), 11, "\"name\": \"\"");
  refused(v, "\"name\" must be a non-empty string");
  v = w;
  v.replace(v.find("\"name\": \"t\""), 11, "\"nmae\": \"t\"");
  refused(v, "unknown top-level key \"nmae\"");
  refused(world_with("", R"(, "colour": "red")"), "unknown top-level key \"colour\"");
  refused(R"({"format": "splam-world/1", "name": "t", "start": {"x": 1, "y": 1, "theta": 0}, "walls": []})",
          "\"walls\" is empty");
  refused(R"({"format": "splam-world/1", "name": "t", "start": {"x": 1, "y": 1, "theta": 0}, "walls": {}})",
          "\"walls\" must be an array");
  v = w;
  v.replace(v.find("\"theta\": 0"), 10, "\"heading\": 0");
  refused(v, "start: unknown key \"heading\"");
  v = w;
  v.replace(v.find("\"y\": 1"), 6, "\"y\": \"1\"");
  refused(v, "start: \"y\" must be a number");
  refused(R"({"format": "splam-world/1", "name": "t", "walls": [)" + std::string(kBox) + "]}", "\"start\" must be");
}

TEST_CASE("start must have the whole robot disk clear", "[hil][world]") {
  std::string w = world_with(R"({"type": "circle", "center": [1.5, 1.0], "radius": 0.3, "id": "col"})");
  refused(w, "start (1, 1): the robot disk (radius 0.26 m) touches walls[1] (id \"col\")");
  w = world_with("");
  w.replace(w.find("\"x\": 1"), 6, "\"x\": 0.2");
  refused(w, "touches walls[0]");
  // Just clear: 0.27 m from the box's left side.
  w = world_with("");
  w.replace(w.find("\"x\": 1"), 6, "\"x\": 0.27");
  CHECK_NOTHROW(World::load_string(w, "ok.json"));
}

TEST_CASE("walls must enclose the start", "[hil][world]") {
  // A 1 m gap in the box's top lets the robot out.
  refused(R"({"format": "splam-world/1", "name": "t", "start": {"x": 1, "y": 1, "theta": 0}, "walls": [
            {"type": "polyline", "points": [[2.5, 4], [6, 4], [6, 0], [0, 0], [0, 4], [1.5, 4]]}]})",
          "walls do not enclose the start");
  // Only a column: nothing encloses anything.
  refused(R"({"format": "splam-world/1", "name": "t", "start": {"x": 1, "y": 1, "theta": 0}, "walls": [
            {"type": "circle", "center": [3, 3], "radius": 1}]})",
          "walls do not enclose the start");
  // A gap narrower than the robot (0.4 m < 0.52 m) keeps it in.
  CHECK_NOTHROW(World::load_string(
      R"({"format": "splam-world/1", "name": "t", "start": {"x": 1, "y": 1, "theta": 0}, "walls": [
            {"type": "polyline", "points": [[2.2, 4], [6, 4], [6, 0], [0, 0], [0, 4], [1.8, 4]]}]})",
      "ok.json"));
  // Inside a circle is enclosed.
  CHECK_NOTHROW(World::load_string(
      R"({"format": "splam-world/1", "name": "t", "start": {"x": 1, "y": 1, "theta": 0}, "walls": [
            {"type": "circle", "center": [1, 1], "radius": 2}]})",
      "ok.json"));
}

TEST_CASE("element rules name the element index and id", "[hil][world]") {
  refused(world_with(R"("segment")"), "walls[1]: must be an object");
  refused(world_with(R"({"from": [1, 1], "to": [2, 2]})"), "walls[1]: missing key \"type\"");
  refused(world_with(R"({"type": "wall", "id": "w7"})"), "walls[1] (id \"w7\"): unknown type \"wall\"");
  refused(world_with(R"({"type": "segment", "id": 3, "from": [1, 3], "to": [2, 3]})"),
          "walls[1]: \"id\" must be a string");
  refused(world_with(R"({"type": "segment", "from": [1, 3], "to": [2, 3], "colour": 1})"),
          "walls[1]: unknown key \"colour\"");
  refused(world_with(R"({"type": "segment", "id": "s", "from": [2, 3], "to": [2, 3]})"),
          "walls[1] (id \"s\"): segment \"from\" and \"to\" must differ");
  refused(world_with(R"({"type": "segment", "from": [2, 3]})"), "walls[1]: missing key \"to\"");
  refused(world_with(R"({"type": "segment", "from": [2, 3, 4], "to": [2, 3]})"),
          "walls[1]: \"from\" must be a point [x, y]");
  refused(world_with(R"({"type": "polyline", "points": [[2, 3]]})"),
          "walls[1]: polyline needs at least 2 points (got 1)");
  refused(world_with(R"({"type": "polyline", "points": [[2, 3], [3, "a"]]})"),
          "walls[1]: points[1] must be a point");
  refused(world_with(R"({"type": "polyline", "points": [[2, 3], [3, 3]], "closed": 1})"),
          "\"closed\" must be true or false");
  refused(world_with(R"({"type": "polyline", "points": [[2, 3], [3, 3]], "radius": 1})"),
          "walls[1]: unknown key \"radius\"");
  refused(world_with(R"({"type": "arc", "id": "a", "center": [3, 2], "radius": 0, "start_deg": 0, "end_deg": 90})"),
          "walls[1] (id \"a\"): arc radius must be > 0 (got 0)");
  refused(world_with(R"({"type": "arc", "center": [3, 2], "radius": 1, "start_deg": 90, "end_deg": 90})"),
          "arc end_deg (90) must be greater than start_deg (90)");
  refused(world_with(R"({"type": "arc", "center": [3, 2], "radius": 1, "start_deg": 0, "end_deg": 361})"),
          "arc spans 361 deg, more than 360");
  refused(world_with(R"({"type": "arc", "center": [3, 2], "radius": 1, "start_deg": 0})"),
          "missing key \"end_deg\"");
  refused(world_with(R"({"type": "arc", "center": [3, 2], "radius": "1", "start_deg": 0, "end_deg": 9})"),
          "\"radius\" must be a number");
  refused(world_with(R"({"type": "circle", "center": [3, 2], "radius": -1})"), "circle radius must be > 0 (got -1)");
  refused(world_with(R"({"type": "circle", "center": [3, 2], "radius": 1, "start_deg": 0})"),
          "unknown key \"start_deg\"");
  refused(world_with(R"({"type": "bspline", "degree": 0, "control_points": [[1, 3], [2, 3]]})"),
          "bspline degree must be 1 to 5 (got 0)");
  refused(world_with(R"({"type": "bspline", "degree": 6, "control_points": [[1, 3], [2, 3]]})"),
          "bspline degree must be 1 to 5 (got 6)");
  refused(world_with(R"({"type": "bspline", "degree": 2.5, "control_points": [[1, 3], [2, 3]]})"),
          "bspline \"degree\" must be an integer");
  refused(world_with(R"({"type": "bspline", "id": "b", "control_points": [[1, 3], [2, 3], [3, 3.5]]})"),
          "walls[1] (id \"b\"): bspline of degree 3 needs at least 4 control points (got 3)");
  refused(world_with(R"({"type": "bspline", "points": [[1, 3], [2, 3], [3, 3.5], [4, 3]]})"),
          "missing key \"control_points\"");
  // A later element is named by its own index.
  refused(world_with(R"({"type": "circle", "center": [3, 2], "radius": 0.2},
                        {"type": "circle", "center": [4, 2], "radius": 0.2},
                        {"type": "circle", "id": "third", "center": [5, 2], "radius": 0})"),
          "walls[3] (id \"third\"): circle radius must be > 0");
}

TEST_CASE("a missing file is named", "[hil][world]") {
  REQUIRE_THROWS_WITH(World::load_file("/nonexistent/w.json"), Contains("/nonexistent/w.json") && Contains("cannot open"));
}

TEST_CASE("every shipped world loads and is enclosed", "[hil][world]") {
  const auto paths = splam::test::shipped_worlds();
  CHECK(paths.size() >= 3);
  for (const auto& p : paths) {
    INFO(p.string());
    const World w = World::load_file(p);
    CHECK(w.name() == p.stem().string());
    CHECK_FALSE(splam::hil::FreeSpace::find_leak(w));
    CHECK_FALSE(w.disk_collides(w.start().translation()));
  }
  for (const char* required : {"corridors.json", "rotunda.json", "office.json", "twin-wards.json", "atrium.json"})
    CHECK(std::filesystem::exists(splam::test::source_dir() / "config/worlds" / required));
}

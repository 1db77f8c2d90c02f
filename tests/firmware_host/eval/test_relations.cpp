#include <catch2/catch.hpp>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <random>
#include <string>
#include <sys/wait.h>
#include <unistd.h>

#include "firmware_host/common/exit_codes.hpp"
#include "firmware_host/eval/relations.hpp"
#include "tests/support/shared_data.hpp"

namespace fs = std::filesystem;
using namespace splam::host::eval;
using splam::core::Pose2;

namespace {

std::vector<TimedPose> straight_path(int n, double dt_s) {
  std::vector<TimedPose> p;
  for (int i = 0; i < n; ++i) p.push_back({i * dt_s, {0.1 * i, 0.0, 0.01 * i}});
  return p;
}

}  // namespace

TEST_CASE("relations of a trajectory against itself score zero", "[host][eval]") {
  const auto poses = straight_path(100, 1.0);
  std::vector<Relation> rel;
  for (int i = 0; i + 5 < 100; i += 3) rel.push_back({poses[i].t_s, poses[i + 5].t_s, splam::core::between(poses[i].pose, poses[i + 5].pose)});
  rel.push_back({2.0, 50.0, splam::core::between(poses[2].pose, poses[50].pose)});  // not local
  const auto r = evaluate_relations(poses, rel);
  CHECK(r.relations == rel.size());
  CHECK(r.used == rel.size());
  CHECK(r.local.count == rel.size() - 1);
  CHECK(r.all.trans_mean_m == Approx(0.0).margin(1e-12));
  CHECK(r.all.rot_mean_deg == Approx(0.0).margin(1e-9));
}

TEST_CASE("relations errors: known offsets give known mean and sample std", "[host][eval]") {
  const auto poses = straight_path(10, 1.0);
  std::vector<Relation> rel;
  // Two relations whose truth is off by 0.1 m and 0.3 m in x, and by +2 and -4 deg in heading.
  Pose2 a = splam::core::between(poses[0].pose, poses[1].pose);
  a.x_m += 0.1;
  a.th_rad += 2.0 * std::numbers::pi / 180.0;
  Pose2 b = splam::core::between(poses[2].pose, poses[3].pose);
  b.x_m -= 0.3;
  b.th_rad -= 4.0 * std::numbers::pi / 180.0;
  rel.push_back({0.0, 1.0, a});
  rel.push_back({2.0, 3.0, b});
  rel.push_back({2.0, 3.5, b});   // 3.5 s is 0.5 s from any pose: skipped
  const auto r = evaluate_relations(poses, rel);
  CHECK(r.used == 2);
  CHECK(r.skipped == 1);
  CHECK(r.all.trans_mean_m == Approx(0.2));
  CHECK(r.all.trans_std_m == Approx(std::sqrt(0.02)));  // sample std of {0.1, 0.3}
  CHECK(r.all.rot_mean_deg == Approx(3.0));
  CHECK(r.all.rot_std_deg == Approx(std::sqrt(2.0)));
  const std::string text = format_relations(r);
  CHECK(text.rfind("relations 3 used 2\nall trans_m 0.20000 0.14142 rot_deg 3.0000 1.4142\nlocal trans_m", 0) == 0);
}

TEST_CASE("relations heading errors wrap across pi", "[host][eval]") {
  std::vector<TimedPose> poses{{0.0, {0, 0, 3.13}}, {1.0, {0, 0, -3.13}}};
  std::vector<Relation> rel{{0.0, 1.0, {0, 0, 0.0}}};
  const auto r = evaluate_relations(poses, rel);
  CHECK(r.all.rot_mean_deg == Approx((2 * std::numbers::pi - 6.26) * 180 / std::numbers::pi));
}

TEST_CASE("relations loader names the file and line of a malformed line", "[host][eval]") {
  const fs::path p = fs::temp_directory_path() / ("splam_bad_rel_" + std::to_string(::getpid()));
  {
    std::ofstream f(p);
    f << "1 2 0 0 0 0 0 0\n# comment\n\n3 4 x 0 0 0 0 0\n";
  }
  std::vector<Relation> rel;
  std::string error;
  CHECK_FALSE(load_relations(p, rel, error));
  CHECK(error.find(p.string() + ":4:") != std::string::npos);
  fs::remove(p);
}

namespace {

RelationsResult score_raw(const std::string& log, const std::string& relations) {
  const fs::path clf = splam::test::shared_file_or_skip(log);
  const fs::path relf = splam::test::shared_file_or_skip(relations);
  std::vector<TimedPose> poses;
  std::vector<Relation> rel;
  std::string error;
  REQUIRE(load_clf_poses(clf, poses, error));
  REQUIRE(load_relations(relf, rel, error));
  return evaluate_relations(poses, rel);
}

}  // namespace

TEST_CASE("relations reproduce the raw odometry figures of ACES", "[host][eval][data]") {
  const auto r = score_raw("carmen/aces.clf.gz", "carmen/relations/aces.relations");
  CHECK(r.relations == 1279);
  CHECK(r.skipped == 0);
  CHECK(r.all.trans_mean_m == Approx(0.549).margin(0.0005));
  CHECK(r.local.trans_mean_m == Approx(0.0338).margin(0.00005));
  CHECK(r.local.rot_mean_deg == Approx(0.85).margin(0.005));
}

TEST_CASE("relations reproduce the raw odometry figures of FR079", "[host][eval][data]") {
  const auto r = score_raw("carmen/fr079.clf.gz", "carmen/relations/fr079.relations");
  CHECK(r.relations == 1685);
  CHECK(r.skipped == 0);
  CHECK(r.all.trans_mean_m == Approx(6.50).margin(0.005));
  CHECK(r.local.trans_mean_m == Approx(0.0579).margin(0.00005));
  CHECK(r.local.rot_mean_deg == Approx(2.33).margin(0.005));
}

TEST_CASE("splam-eval prints the relation figures of ACES", "[host][eval][data]") {
  const fs::path clf = splam::test::shared_file_or_skip("carmen/aces.clf.gz");
  const fs::path relf = splam::test::shared_file_or_skip("carmen/relations/aces.relations");
  const fs::path exe = splam::test::binary_dir() / "bin" / "splam-eval";
  REQUIRE(fs::exists(exe));
  const std::string cmd = exe.string() + " relations " + clf.string() + " " + relf.string();
  FILE* pipe = ::popen(cmd.c_str(), "r");
  REQUIRE(pipe != nullptr);
  std::string out;
  char buf[256];
  while (std::fgets(buf, sizeof buf, pipe) != nullptr) out += buf;
  CHECK(::pclose(pipe) == 0);
  CHECK(out.rfind("relations 1279 used 1279\nall trans_m 0.549", 0) == 0);
  CHECK(out.find("\nlocal trans_m 0.033") != std::string::npos);
}

TEST_CASE("splam-eval exit codes: usage 64, a missing or malformed log or relations file 65", "[host][eval]") {
  const fs::path exe = splam::test::binary_dir() / "bin" / "splam-eval";
  REQUIRE(fs::exists(exe));
  const fs::path dir = fs::temp_directory_path() / ("splam_test_eval_exit_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  {
    std::ofstream clf(dir / "ten.clf");
    for (int i = 0; i < 10; ++i)
      clf << "FLASER 3 1.0 1.0 1.0 0 0 0 " << 0.1 * i << " 0 0 " << i << ".0 h " << i << ".0\n";
    std::ofstream bad_clf(dir / "bad.clf");
    bad_clf << "FLASER 3 1.0 1.0 1.0 0 0 0 0 0 0 1.0 h 1.0\nFLASER 3 1.0 abc\n";
    std::ofstream rel(dir / "ok.relations");
    rel << "1.0 3.0 0.2 0 0 0 0 0\n";
    std::ofstream bad_rel(dir / "bad.relations");
    bad_rel << "1.0 3.0 zero\n";
    std::ofstream far(dir / "far.relations");
    far << "100.0 103.0 0.2 0 0 0 0 0\n";
  }
  auto run = [&](const std::string& args) {
    const int st = std::system((exe.string() + " " + args + " > " + (dir / "out.txt").string() + " 2>&1").c_str());
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  };
  const std::string clf = (dir / "ten.clf").string();
  CHECK(run("relations " + clf + " " + (dir / "ok.relations").string()) == splam::host::kExitOk);
  CHECK(run("--help") == splam::host::kExitOk);
  for (const std::string& args : {std::string(""), std::string("score a b"), "relations " + clf,
                                 "relations " + clf + " " + (dir / "ok.relations").string() + " --slot gps"}) {
    INFO(args);
    CHECK(run(args) == splam::host::kExitUsage);
  }
  for (const std::string& args : {"relations " + (dir / "absent.clf").string() + " " + (dir / "ok.relations").string(),
                                 "relations " + (dir / "bad.clf").string() + " " + (dir / "ok.relations").string(),
                                 "relations " + clf + " " + (dir / "absent.relations").string(),
                                 "relations " + clf + " " + (dir / "bad.relations").string(),
                                 "relations " + clf + " " + (dir / "far.relations").string()}) {
    INFO(args);
    CHECK(run(args) == splam::host::kExitData);
  }
  fs::remove_all(dir);
}

// splam-eval: scores a run against ground truth.
//   splam-eval relations CORRECTED.clf RELATIONS [--slot odom|laser]
// prints "relations N used M", "all trans_m MEAN STD rot_deg MEAN STD" and the same for "local"
// (|t2 - t1| <= 10 s), as in ../shared/data/README.md.
// Exit codes (firmware_host/common/exit_codes.hpp): 0 ok, 64 usage, 65 a log or relations file
// missing, unreadable or malformed, or no relation the log's poses can score, 70 internal.
#include <cstdio>
#include <exception>
#include <string>
#include <vector>

#include "firmware_host/common/exit_codes.hpp"
#include "firmware_host/eval/relations.hpp"

namespace {

using splam::host::kExitData;
using splam::host::kExitInternal;
using splam::host::kExitOk;
using splam::host::kExitUsage;

int usage() {
  std::fprintf(stderr,
               "usage: splam-eval relations CORRECTED.clf RELATIONS [--slot odom|laser]\n"
               "  scores the FLASER poses of a CARMEN log (the odometry slot by default) against a\n"
               "  relations file (t1 t2 x y z roll pitch yaw a line)\n"
               "exit: 0 ok, 64 usage, 65 a bad log or relations file (or none of the relations scored),\n"
               "  70 internal error\n");
  return kExitUsage;
}

int run(int argc, char** argv) {
  using namespace splam::host::eval;
  std::vector<std::string> args(argv + 1, argv + argc);
  if (!args.empty() && (args[0] == "--help" || args[0] == "-h")) return usage(), kExitOk;
  if (args.empty()) return usage();
  if (args[0] != "relations") {
    std::fprintf(stderr, "splam-eval: unknown command '%s'\n", args[0].c_str());
    return usage();
  }
  PoseSlot slot = PoseSlot::kOdometry;
  std::vector<std::string> positional;
  for (std::size_t i = 1; i < args.size(); ++i) {
    if (args[i] == "--slot" && i + 1 < args.size()) {
      const std::string& v = args[++i];
      if (v == "odom")
        slot = PoseSlot::kOdometry;
      else if (v == "laser")
        slot = PoseSlot::kLaserPose;
      else {
        std::fprintf(stderr, "splam-eval: --slot takes odom or laser, not '%s'\n", v.c_str());
        return kExitUsage;
      }
    } else {
      positional.push_back(args[i]);
    }
  }
  if (positional.size() != 2) return usage();
  std::string error;
  std::vector<TimedPose> poses;
  if (!load_clf_poses(positional[0], poses, error, slot)) {
    std::fprintf(stderr, "splam-eval: %s\n", error.c_str());
    return kExitData;
  }
  std::vector<Relation> relations;
  if (!load_relations(positional[1], relations, error)) {
    std::fprintf(stderr, "splam-eval: %s\n", error.c_str());
    return kExitData;
  }
  const RelationsResult r = evaluate_relations(poses, relations);
  std::fputs(format_relations(r).c_str(), stdout);
  if (r.used == 0) {  // the log's poses and the relations do not overlap in time: no figure
    std::fprintf(stderr, "splam-eval: none of the %zu relations falls within the log's poses\n", r.relations);
    return kExitData;
  }
  return kExitOk;
}

}  // namespace

int main(int argc, char** argv) { return splam::host::guarded_main("splam-eval", run, argc, argv); }

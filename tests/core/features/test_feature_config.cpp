#include <catch2/catch.hpp>

#include <string>

#include "firmware_host/config/config.hpp"

using splam::host::load_config_string;

TEST_CASE("the features section sets the extractor's thresholds and rejects bad values", "[features][config]") {
  const auto c = load_config_string("[features]\ncluster_c0_m = 0.4\nmin_points = 8\ncurve_min_segment_m = 0.6\n"
                                    "lmeds_outlier_fraction = 0.3\nlmeds_seed = 7\nrefill_max_rms_sigmas = 2.0\n"
                                    "refill_max_points = 32\n",
                                    "test.toml");
  CHECK(c.features.cluster_c0_m == 0.4);
  CHECK(c.features.min_points == 8);
  CHECK(c.features.curve_min_segment_m == 0.6);
  CHECK(c.features.lmeds_outlier_fraction == 0.3);
  CHECK(c.features.lmeds_seed == 7u);
  CHECK(c.features.refill_max_rms_sigmas == 2.0);
  CHECK(c.features.refill_max_points == 32);
  // Absent keys keep the defaults.
  CHECK(c.features.split_threshold_m == splam::core::FeatureParams{}.split_threshold_m);
  CHECK_THROWS_WITH(load_config_string("[features]\ncluster_c0_m = -1\n", "bad.toml"),
                    Catch::Contains("cluster_c0_m"));
  CHECK_THROWS_WITH(load_config_string("[features]\nmin_range_m = 2.0\nmax_range_m = 1.0\n", "bad.toml"),
                    Catch::Contains("max_range_m"));
  CHECK_THROWS_WITH(load_config_string("[features]\nclusterc0_m = 0.3\n", "bad.toml"), Catch::Contains("clusterc0_m"));
  CHECK_THROWS_WITH(load_config_string("[features]\nrefill_max_rms_sigmas = -1\n", "bad.toml"),
                    Catch::Contains("refill_max_rms_sigmas"));
}

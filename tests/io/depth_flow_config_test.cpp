#include "daemon/io/depth_flow_config.hpp"

#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

namespace stereoflow {
namespace {

// Emits c (as GetConfig does), then reads the emitted section back.
std::pair<YAML::Node, DepthFlowConfig> round_trip(const DepthFlowConfig& c) {
  YAML::Emitter e;
  emit_depth_flow_config(e, c);
  const YAML::Node n = YAML::Load(e.c_str());
  return {n, parse_depth_flow_config(n, "emitted.yaml")};
}

// For each (value, name): a config with `field` set to value emits `name` under
// section.key, and reading that back gives value again.
template <typename E, typename Field>
void expect_names(const char* section, const char* key, Field field,
                  const std::vector<std::pair<E, std::string>>& names) {
  for (const auto& [value, name] : names) {
    DepthFlowConfig c;
    field(c) = value;
    auto [n, back] = round_trip(c);
    ASSERT_TRUE(n[section][key]) << section << "." << key;
    EXPECT_EQ(n[section][key].Scalar(), name) << section << "." << key;
    EXPECT_EQ(field(back), value) << section << "." << key << ": " << name;
  }
}

TEST(DepthFlowConfig, EveryEnumValueIsEmittedByTheNameTheReaderTakes) {
  expect_names<Disparity::Matcher>(
      "disparity", "matcher",
      [](DepthFlowConfig & c) -> auto& { return c.pipeline.disparity.matcher; },
      {{Disparity::Matcher::kBM, "bm"}, {Disparity::Matcher::kSGBM, "sgbm"}});
  expect_names<DenseOpticalFlow::Method>(
      "flow", "method", [](DepthFlowConfig & c) -> auto& { return c.pipeline.flow.method; },
      {{DenseOpticalFlow::Method::kDIS, "dis"},
       {DenseOpticalFlow::Method::kLucasKanade, "lucas_kanade"}});
  expect_names<int>("flow", "dis_preset",
                    [](DepthFlowConfig & c) -> auto& { return c.pipeline.flow.dis_preset; },
                    {{cv::DISOpticalFlow::PRESET_ULTRAFAST, "ultrafast"},
                     {cv::DISOpticalFlow::PRESET_FAST, "fast"},
                     {cv::DISOpticalFlow::PRESET_MEDIUM, "medium"}});
  expect_names<DepthFlow::Sampling>("consistency", "sampling", [](DepthFlowConfig & c) -> auto& {
    return c.pipeline.depth_flow.sampling;
  },
                                    {{DepthFlow::Sampling::kEdgeAware, "edge_aware"},
                                     {DepthFlow::Sampling::kNearest, "nearest"}});
  expect_names<EgoMotion::Source>("ego_motion", "source", [](DepthFlowConfig & c) -> auto& {
    return c.pipeline.ego_motion.source;
  },
                                  {{EgoMotion::Source::kAuto, "auto"},
                                   {EgoMotion::Source::kOdometry, "odometry"},
                                   {EgoMotion::Source::kEstimated, "estimated"}});
}

TEST(DepthFlowConfig, AnUnknownEnumNameIsAnErrorListingTheNames) {
  try {
    parse_depth_flow_config(YAML::Load("{flow: {dis_preset: slow}}"), "t.yaml");
    FAIL() << "slow accepted";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("depth_flow.flow.dis_preset"), std::string::npos)
        << e.what();
    EXPECT_NE(std::string(e.what()).find("expected one of: ultrafast, fast, medium"),
              std::string::npos)
        << e.what();
  }
}

// The low-texture gate and the tracker's consistency test are read, emitted and read back;
// a size filter whose largest side is not above its smallest is refused.
TEST(DepthFlowConfig, LowTextureAndConfirmationKeysRoundTrip) {
  const DepthFlowConfig c = parse_depth_flow_config(
      YAML::Load("{objects: {min_texture_snr: 6, image_noise_sigma: 1.5, "
                 "max_extent_m: 2.5, min_check_margin: 0.4, grow_velocity_ratio: 0.3},"
                 " tracker: {consistency_sigmas: 2, tentative_hits: 0}}"),
      "t.yaml");
  EXPECT_FLOAT_EQ(c.pipeline.objects.min_texture_snr, 6.f);
  EXPECT_FLOAT_EQ(c.pipeline.objects.image_noise_sigma, 1.5f);
  EXPECT_FLOAT_EQ(c.pipeline.objects.max_extent_m, 2.5f);
  EXPECT_FLOAT_EQ(c.pipeline.tracker.consistency_sigmas, 2.f);
  EXPECT_FLOAT_EQ(c.pipeline.objects.min_check_margin, 0.4f);
  EXPECT_FLOAT_EQ(c.pipeline.objects.grow_velocity_ratio, 0.3f);
  EXPECT_EQ(c.pipeline.tracker.tentative_hits, 0);
  const DepthFlowConfig back = round_trip(c).second;
  EXPECT_FLOAT_EQ(back.pipeline.objects.min_texture_snr, 6.f);
  EXPECT_FLOAT_EQ(back.pipeline.objects.image_noise_sigma, 1.5f);
  EXPECT_FLOAT_EQ(back.pipeline.objects.max_extent_m, 2.5f);
  EXPECT_FLOAT_EQ(back.pipeline.tracker.consistency_sigmas, 2.f);
  EXPECT_FLOAT_EQ(back.pipeline.objects.min_check_margin, 0.4f);
  EXPECT_FLOAT_EQ(back.pipeline.objects.grow_velocity_ratio, 0.3f);
  EXPECT_EQ(back.pipeline.tracker.tentative_hits, 0);
  EXPECT_THROW(parse_depth_flow_config(YAML::Load("{objects: {min_check_margin: 1.5}}"), "t.yaml"),
               std::exception);
  EXPECT_THROW(parse_depth_flow_config(
                   YAML::Load("{objects: {min_extent_m: 1, max_extent_m: 0.5}}"), "t.yaml"),
               std::exception);
}

}  // namespace
}  // namespace stereoflow

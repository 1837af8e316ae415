#include "daemon/io/pipeline_config.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include "daemon/core/input_error.hpp"

namespace stereoflow {
namespace {

std::string error_of(const std::string& yaml) {
  try {
    parse_pipeline_config(YAML::Load(yaml), "cfg.yaml");
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(PipelineConfig, EmptyGivesDefaults) {
  const PipelineConfig c = parse_pipeline_config(YAML::Load(""), "cfg.yaml");
  EXPECT_EQ(c.pouring.stereo.row_step, 10);
  EXPECT_EQ(c.pouring.mask.temporal_length, 5);
  EXPECT_TRUE(c.roi.empty());
}

TEST(PipelineConfig, PaperPresetThenOverrides) {
  const PipelineConfig c = parse_pipeline_config(
      YAML::Load(
          "pipeline:\n  preset: paper\n  stereo: {match_threshold: 20}\nsummary: {z_max_m: 0.2}\n"),
      "cfg.yaml");
  EXPECT_EQ(c.pouring.mask.cue, FlowMask::Cue::kLucasKanade);
  EXPECT_EQ(c.pouring.stereo.correlation, FlowStereo::Correlation::kBinary);
  EXPECT_FALSE(c.pouring.stereo.subpixel);
  EXPECT_EQ(c.pouring.stereo.match_threshold, 20);
  EXPECT_DOUBLE_EQ(c.pouring.summary.z_max_m, 0.2);
}

TEST(PipelineConfig, LandingHeightOfTheStreamModel) {
  EXPECT_TRUE(
      std::isnan(parse_pipeline_config(YAML::Load(""), "cfg.yaml").pouring.stream.landing_z_m));
  const PipelineConfig c =
      parse_pipeline_config(YAML::Load("summary: {landing_z_m: 0.09}\n"), "cfg.yaml");
  EXPECT_DOUBLE_EQ(c.pouring.stream.landing_z_m, 0.09);
  EXPECT_NE(error_of("summary: {landing_z_m: .nan}\n").find("landing_z_m"), std::string::npos);
}

TEST(PipelineConfig, DaemonSectionsAreAccepted) {
  EXPECT_EQ(error_of("cameras: {left: {}}\napi: {}\nservice: {}\n"), "");
}

TEST(PipelineConfig, ErrorsNameLineKeyAndRange) {
  const std::string e1 = error_of("pipeline:\n  stereo:\n    row_step: 0\n");
  EXPECT_NE(e1.find("cfg.yaml:3"), std::string::npos) << e1;
  EXPECT_NE(e1.find("pipeline.stereo.row_step"), std::string::npos) << e1;
  EXPECT_NE(e1.find("out of range"), std::string::npos) << e1;
  EXPECT_NE(error_of("pipeline:\n  mask: {cue: magic}\n").find("lucas_kanade"), std::string::npos);
  EXPECT_NE(error_of("pipline: {}\n").find("did you mean 'pipeline'"), std::string::npos);
  EXPECT_NE(error_of("summary: {z_min_m: 1, z_max_m: 0.5}\n").find("z_min_m"), std::string::npos);
  EXPECT_NE(error_of("pipeline:\n  stereo: {exist_threshold: .nan}\n").find("finite"),
            std::string::npos);
  EXPECT_NE(error_of("pipeline: {mask: {lk_window: 4}}\n").find("3 or 5"), std::string::npos);
}

TEST(PipelineConfig, FallingTextureKeys) {
  const PipelineConfig c = parse_pipeline_config(
      YAML::Load(
          "pipeline:\n  mask:\n    fall: {enabled: true, min_px: 5, max_px: 40, ratio: 0.3}\n"),
      "cfg.yaml");
  EXPECT_TRUE(c.pouring.mask.fall.enabled);
  EXPECT_EQ(c.pouring.mask.fall.min_px, 5);
  EXPECT_EQ(c.pouring.mask.fall.max_px, 40);
  EXPECT_FLOAT_EQ(c.pouring.mask.fall.ratio, 0.3f);
  EXPECT_FALSE(parse_pipeline_config(YAML::Load(""), "cfg.yaml").pouring.mask.fall.enabled);
  // Checks across keys name the section.
  const std::string e = error_of("pipeline:\n  mask:\n    fall: {min_px: 3, near_px: 3}\n");
  EXPECT_NE(e.find("pipeline.mask.fall"), std::string::npos) << e;
  EXPECT_NE(e.find("near_px"), std::string::npos) << e;
  EXPECT_NE(error_of("pipeline: {mask: {fall: {strip_px: 8}}}\n").find("odd"), std::string::npos);
  EXPECT_NE(error_of("pipeline: {mask: {fall: {reach: 8}}}\n").find("reach_px"), std::string::npos);
}

TEST(PipelineConfig, StaticRoi) {
  const PipelineConfig c = parse_pipeline_config(
      YAML::Load("roi:\n  boxes: [{min: [-1, -1, 0], max: [1, 1, 1]}]\n  apply: points\n"),
      "cfg.yaml");
  ASSERT_EQ(c.roi.boxes.size(), 1u);
  EXPECT_EQ(c.roi.boxes[0].apply, RoiApply::kPoints);
}

TEST(PipelineConfig, RuntimeParamUsesTheSameChecks) {
  PipelineConfig c;
  set_pipeline_param(c, "pipeline.stereo.match_threshold", "24");
  EXPECT_EQ(c.pouring.stereo.match_threshold, 24);
  set_pipeline_param(c, "summary.z_max_m", "0.3");
  EXPECT_DOUBLE_EQ(c.pouring.summary.z_max_m, 0.3);
  EXPECT_THROW(set_pipeline_param(c, "pipeline.stereo.row_step", "-3"), InputError);
  EXPECT_EQ(c.pouring.stereo.row_step, 10) << "a rejected value leaves the config untouched";
  EXPECT_THROW(set_pipeline_param(c, "pipeline.stereo.nonsense", "1"), InputError);
  EXPECT_THROW(set_pipeline_param(c, "cameras.left.device", "x"), InputError);
}

}  // namespace
}  // namespace stereoflow

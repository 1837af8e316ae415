#include "daemon/service/daemon_config.hpp"

#include <unistd.h>
#include <zmq.h>

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "daemon/service/curve_security.hpp"

namespace stereoflow {
namespace {

std::vector<std::string> errors_of(const std::string& yaml) {
  try {
    parse_daemon_config(yaml, "t.yaml");
  } catch (const ConfigError& e) {
    return e.errors();
  }
  return {};
}

bool any_contains(const std::vector<std::string>& errs, const std::string& what) {
  for (const auto& e : errs) {
    if (e.find(what) != std::string::npos) return true;
  }
  return false;
}

std::string joined(const std::vector<std::string>& errs) {
  std::string s;
  for (const auto& e : errs) s += e + "\n";
  return s;
}

TEST(DaemonConfig, EmptyFileIsTheSyntheticDefault) {
  const DaemonConfig c = parse_daemon_config("", "t.yaml");
  EXPECT_EQ(c.cameras.left.kind, SourceKind::kSynthetic);
  EXPECT_EQ(c.cameras.right.kind, SourceKind::kSynthetic);
  EXPECT_EQ(c.api.pub_endpoint, "tcp://127.0.0.1:5555");
  EXPECT_EQ(c.api.control_endpoint, "tcp://127.0.0.1:5556");
  EXPECT_EQ(c.service.queue_depth, 4);
  EXPECT_TRUE(c.roi.empty());
}

TEST(DaemonConfig, ReadsTheSectionsItOwns) {
  const DaemonConfig c = parse_daemon_config(R"(
cameras:
  left: {source: synthetic, scenario: water_path, seed: 3}
  right: {source: synthetic, scenario: water_path, seed: 3}
api:
  pub_endpoint: ipc:///tmp/sf-pub
  control_endpoint: ipc:///tmp/sf-ctl
  pub_hwm: 50
  publish_points: false
service:
  camera_id: wrist
  queue_depth: 2
  status_period_s: 0.5
  recordings_dir: /tmp/rec
  log_level: debug
)",
                                             "t.yaml");
  EXPECT_EQ(c.cameras.left.seed, 3u);
  EXPECT_EQ(c.api.pub_endpoint, "ipc:///tmp/sf-pub");
  EXPECT_EQ(c.api.pub_hwm, 50);
  EXPECT_FALSE(c.api.publish_points);
  EXPECT_EQ(c.service.camera_id, "wrist");
  EXPECT_EQ(c.service.queue_depth, 2);
  EXPECT_DOUBLE_EQ(c.service.status_period_s, 0.5);
  EXPECT_EQ(c.service.log_level, LogLevel::kDebug);
}

TEST(DaemonConfig, UnknownKeysAreErrorsWithASuggestion) {
  const auto errs = errors_of("service:\n  queue_dpth: 3\n");
  ASSERT_EQ(errs.size(), 1u) << joined(errs);
  EXPECT_NE(errs[0].find("t.yaml:2"), std::string::npos) << errs[0];
  EXPECT_NE(errs[0].find("service.queue_dpth"), std::string::npos) << errs[0];
  EXPECT_NE(errs[0].find("did you mean 'queue_depth'"), std::string::npos) << errs[0];
  EXPECT_TRUE(any_contains(errors_of("camras: {}\n"), "did you mean 'cameras'"));
}

TEST(DaemonConfig, EveryErrorIsReportedAtOnceWithItsPath) {
  const auto errs = errors_of(R"(
api:
  pub_endpoint: http://x
  pub_hwm: 0
service:
  queue_depth: many
  status_period_s: 100
  log_level: loud
cameras:
  left: {source: v4l2}
  right: {source: carrier_pigeon}
)");
  EXPECT_TRUE(any_contains(errs, "api.pub_endpoint")) << joined(errs);
  EXPECT_TRUE(any_contains(errs, "api.pub_hwm")) << joined(errs);
  EXPECT_TRUE(any_contains(errs, "service.queue_depth: expected an integer")) << joined(errs);
  EXPECT_TRUE(any_contains(errs, "service.status_period_s: out of range")) << joined(errs);
  EXPECT_TRUE(any_contains(errs, "service.log_level")) << joined(errs);
  EXPECT_TRUE(any_contains(errs, "cameras.left.device")) << joined(errs);
  EXPECT_TRUE(any_contains(errs, "cameras.right.source")) << joined(errs);
  EXPECT_TRUE(any_contains(errs, "cameras.calibration")) << joined(errs);  // v4l2 needs one
  EXPECT_GE(errs.size(), 8u);
}

TEST(DaemonConfig, SourceKindRequirements) {
  EXPECT_TRUE(
      any_contains(errors_of("cameras:\n  left: {source: replay}\n"), "cameras.left.sequence_dir"));
  EXPECT_TRUE(
      any_contains(errors_of("cameras:\n  left: {source: replay, sequence_dir: /nonexistent/x}\n"),
                   "not a directory"));
  EXPECT_TRUE(
      any_contains(errors_of("cameras:\n  left: {scenario: nope}\n  right: {scenario: nope}\n"),
                   "unknown scenario 'nope'"));
  EXPECT_TRUE(
      any_contains(errors_of("cameras:\n  left: {seed: 1}\n  right: {seed: 2}\n"), "same scene"));
  EXPECT_TRUE(
      any_contains(errors_of("cameras:\n  left: {slow_motion: 2}\n  right: {slow_motion: 3}\n"),
                   "cameras.right.slow_motion"));
  EXPECT_TRUE(
      any_contains(errors_of("cameras:\n  left: {slow_motion: 0.5}\n  right: {slow_motion: 0.5}\n"),
                   "cameras.left.slow_motion"));
  EXPECT_TRUE(any_contains(
      errors_of("cameras:\n  left: {right_offset_ms: 2}\n  right: {right_offset_ms: 3}\n"),
      "cameras.right.right_offset_ms"));
  EXPECT_TRUE(any_contains(
      errors_of("cameras:\n  left: {right_offset_ms: 17}\n  right: {right_offset_ms: 17}\n"),
      "cameras.left.right_offset_ms"));
  EXPECT_TRUE(
      errors_of("cameras:\n  left: {right_offset_ms: 8.5}\n  right: {right_offset_ms: 8.5}\n")
          .empty());
  EXPECT_TRUE(
      any_contains(errors_of("api: {pub_endpoint: 'tcp://a:1', control_endpoint: 'tcp://a:1'}\n"),
                   "must differ"));
}

TEST(DaemonConfig, SyntaxErrorsNameTheLine) {
  const auto errs = errors_of("service:\n  queue_depth: [1,\n");
  ASSERT_EQ(errs.size(), 1u);
  EXPECT_NE(errs[0].find("t.yaml:"), std::string::npos);
  EXPECT_TRUE(any_contains(errors_of("- a\n- b\n"), "expected a map"));
}

// Regression (found by tests/service/fuzz/fuzz_config_loader.cpp): a section that is not a
// map escaped as a YAML exception (operator[] on a scalar) instead of a ConfigError.
TEST(DaemonConfig, SectionsThatAreNotMapsAreConfigErrors) {
  for (const char* section : {"cameras", "api", "service", "pipeline", "summary", "roi"}) {
    for (const char* value : {"word", "[a, b]", "3"}) {
      const std::string yaml = std::string(section) + ": " + value + "\n";
      std::vector<std::string> errs;
      EXPECT_NO_THROW(errs = errors_of(yaml)) << yaml;
      EXPECT_TRUE(any_contains(errs, section)) << yaml << joined(errs);
    }
  }
  EXPECT_NO_THROW(errors_of("cameras:\n  left: word\n  right: [1]\n"));
}

TEST(DaemonConfig, ShippedConfigIsValid) {
  const std::string path = std::string(STEREOFLOW_SOURCE_DIR) + "/config/stereoflowd.yaml";
  ASSERT_TRUE(std::filesystem::exists(path));
  EXPECT_NO_THROW(load_daemon_config(path));
}

TEST(DaemonConfig, EffectiveYamlParsesBackToTheSameValues) {
  DaemonConfig c = parse_daemon_config("service: {camera_id: cam7, queue_depth: 6}\n", "t.yaml");
  const std::string yaml = daemon_config_yaml(c);
  const DaemonConfig back = parse_daemon_config(yaml, "effective.yaml");
  EXPECT_EQ(back.service.camera_id, "cam7");
  EXPECT_EQ(back.service.queue_depth, 6);
  EXPECT_EQ(daemon_config_yaml(back), yaml);
}

TEST(DaemonConfig, UnreadableFile) {
  try {
    load_daemon_config("/nonexistent/stereoflowd.yaml");
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("cannot read"), std::string::npos);
  }
}

// ---- service.pipeline and the depth_flow section ---------------------------------------

TEST(DaemonConfig, PipelineDefaultsToPouringOnThePouringScene) {
  const DaemonConfig c = parse_daemon_config("", "t.yaml");
  EXPECT_EQ(c.service.pipeline, PipelineMode::kPouring);
  EXPECT_EQ(c.cameras.left.scenario, "water_path");
  EXPECT_EQ(c.depth_flow.grid_step_px, 16);
  EXPECT_EQ(c.depth_flow.pipeline.disparity.matcher, Disparity::Matcher::kBM);
}

TEST(DaemonConfig, DepthFlowAloneShowsTheWalkingSceneAtItsOwnSizeAndRate) {
  const DaemonConfig c = parse_daemon_config("service: {pipeline: depth_flow}\n", "t.yaml");
  EXPECT_EQ(c.service.pipeline, PipelineMode::kDepthFlow);
  for (const SourceConfig* s : {&c.cameras.left, &c.cameras.right}) {
    EXPECT_EQ(s->scenario, "walking");
    EXPECT_EQ(s->width, 320);
    EXPECT_EQ(s->height, 240);
    EXPECT_DOUBLE_EQ(s->fps, 10.0);
  }
  // A scenario given explicitly is kept; both keeps the pouring scene by default.
  const DaemonConfig k = parse_daemon_config(R"(
service: {pipeline: depth_flow}
cameras:
  left: {scenario: walking_static, width: 160, height: 120}
  right: {scenario: walking_static, width: 160, height: 120}
)",
                                             "t.yaml");
  EXPECT_EQ(k.cameras.left.scenario, "walking_static");
  EXPECT_EQ(k.cameras.left.width, 160);
  EXPECT_DOUBLE_EQ(k.cameras.left.fps, 10.0);
  EXPECT_EQ(parse_daemon_config("service: {pipeline: both}\n", "t.yaml").cameras.left.scenario,
            "water_path");
}

TEST(DaemonConfig, ReadsTheDepthFlowSection) {
  const DaemonConfig c = parse_daemon_config(R"(
service: {pipeline: both}
depth_flow:
  queue_depth: 3
  grid_step_px: 8
  disparity: {matcher: sgbm, num_disparities: 32, block_size: 7, left_right_check: true, matcher_disp12_max_diff: -1}
  flow: {method: lucas_kanade, dis_preset: fast, check_finest_scale: 3}
  consistency: {max_speed_mps: 4, max_disparity_change_px: 5}
  ego_motion: {source: estimated}
  objects: {min_speed_mps: 0.5, min_cells: 4}
  tracker: {confirm_hits: 2}
  avoidance: {alpha: 2, beta: 0, gamma: 0.5, robot_position_m: [0, 0.8, -0.2], horizon_s: 1}
)",
                                             "t.yaml");
  const DepthFlowPipeline::Params& p = c.depth_flow.pipeline;
  EXPECT_EQ(c.service.pipeline, PipelineMode::kBoth);
  EXPECT_EQ(c.depth_flow.queue_depth, 3);
  EXPECT_EQ(c.depth_flow.grid_step_px, 8);
  EXPECT_EQ(p.disparity.matcher, Disparity::Matcher::kSGBM);
  EXPECT_EQ(p.disparity.num_disparities, 32);
  EXPECT_EQ(p.disparity.block_size, 7);
  EXPECT_TRUE(p.disparity.left_right_check);
  EXPECT_EQ(p.disparity.matcher_disp12_max_diff, -1);
  EXPECT_EQ(p.flow.check_finest_scale, 3);
  EXPECT_EQ(p.flow.method, DenseOpticalFlow::Method::kLucasKanade);
  EXPECT_EQ(p.flow.dis_preset, cv::DISOpticalFlow::PRESET_FAST);
  EXPECT_FLOAT_EQ(p.depth_flow.max_speed_mps, 4.f);
  EXPECT_FLOAT_EQ(p.depth_flow.max_disparity_change_px, 5.f);
  EXPECT_EQ(p.ego_motion.source, EgoMotion::Source::kEstimated);
  EXPECT_FLOAT_EQ(p.objects.min_speed_mps, 0.5f);
  EXPECT_EQ(p.objects.min_cells, 4);
  EXPECT_EQ(p.tracker.confirm_hits, 2);
  EXPECT_FLOAT_EQ(p.avoidance.alpha, 2.f);
  EXPECT_FLOAT_EQ(p.avoidance.beta, 0.f);
  EXPECT_FLOAT_EQ(p.avoidance.gamma, 0.5f);
  EXPECT_FLOAT_EQ(p.avoidance.robot_position_m[1], 0.8f);
  EXPECT_FLOAT_EQ(p.avoidance.horizon_s, 1.f);
  // GetConfig's YAML carries the section and reads back to the same values.
  const DaemonConfig again = parse_daemon_config(daemon_config_yaml(c), "again.yaml");
  EXPECT_EQ(again.service.pipeline, PipelineMode::kBoth);
  EXPECT_EQ(again.depth_flow.pipeline.disparity.matcher, Disparity::Matcher::kSGBM);
  EXPECT_FLOAT_EQ(again.depth_flow.pipeline.avoidance.robot_position_m[2], -0.2f);
  EXPECT_EQ(again.depth_flow.pipeline.flow.method, DenseOpticalFlow::Method::kLucasKanade);
  EXPECT_TRUE(again.depth_flow.pipeline.disparity.left_right_check);
  EXPECT_EQ(again.depth_flow.pipeline.disparity.matcher_disp12_max_diff, -1);
  EXPECT_EQ(again.depth_flow.pipeline.flow.check_finest_scale, 3);
}

TEST(DaemonConfig, BadPipelineAndDepthFlowValuesNameTheKey) {
  const auto errs = errors_of(R"(
service:
  pipeline: depthflow
)");
  EXPECT_TRUE(
      any_contains(errs, "t.yaml:3: service.pipeline: expected one of: pouring, depth_flow, both"))
      << joined(errs);
  struct Case {
    const char* yaml;
    const char* key;
  } cases[] = {
      {"depth_flow: {disparity: {matcher: sgm}}", "depth_flow.disparity.matcher"},
      {"depth_flow: {disparity: {num_disparities: 60}}", "depth_flow.disparity.num_disparities"},
      {"depth_flow: {disparity: {block_size: 8}}", "depth_flow.disparity.block_size"},
      {"depth_flow: {flow: {method: farneback}}", "depth_flow.flow.method"},
      {"depth_flow: {grid_step_px: 0}", "depth_flow.grid_step_px"},
      {"depth_flow: {queue_depth: 0}", "depth_flow.queue_depth"},
      {"depth_flow: {consistency: {max_speed_mps: -1}}", "depth_flow.consistency.max_speed_mps"},
      {"depth_flow: {ego_motion: {source: gps}}", "depth_flow.ego_motion.source"},
      {"depth_flow: {avoidance: {alpha: 0, beta: 0, gamma: 0}}", "depth_flow.avoidance.alpha"},
      {"depth_flow: {avoidance: {robot_position_m: [0, 1]}}",
       "depth_flow.avoidance.robot_position_m"},
      {"depth_flow: {avoidance: {gama: 1}}", "did you mean 'gamma'?"},
      {"depth_flow: {trackr: {}}", "did you mean 'tracker'?"},
      {"cameras: {left: {scenario: walkin}, right: {scenario: walkin}}", "cameras.left.scenario"},
  };
  for (const Case& c : cases) {
    const auto e = errors_of(c.yaml);
    EXPECT_TRUE(any_contains(e, c.key)) << c.yaml << "\n" << joined(e);
  }
}

}  // namespace
}  // namespace stereoflow

namespace stereoflow {
namespace {

TEST(ApiSecurity, OnlyIpcAndLoopbackCountAsLocal) {
  for (const char* e : {"ipc:///run/stereoflow/pub.sock", "tcp://127.0.0.1:5555",
                        "tcp://127.3.2.1:1", "tcp://localhost:5555", "tcp://[::1]:5556"})
    EXPECT_TRUE(is_local_endpoint(e)) << e;
  for (const char* e :
       {"tcp://0.0.0.0:5555", "tcp://*:5555", "tcp://eth0:5555", "tcp://192.168.1.5:5555",
        "tcp://[::]:5555", "tcp://128.0.0.1:5555", "tcp://127.0.0.1.example.com:5555",
        "tcp://[::1.evil]:5", "pgm://eth0;239.192.1.1:5555"})
    EXPECT_FALSE(is_local_endpoint(e)) << e;
}

TEST(ApiSecurity, AnEndpointOtherHostsReachIsRefusedWithoutKeysSayingHowToMakeThem) {
  const auto errs = errors_of("api: {pub_endpoint: 'tcp://0.0.0.0:5555'}\n");
  ASSERT_TRUE(any_contains(
      errs, "t.yaml:1: api.pub_endpoint: tcp://0.0.0.0:5555 is reachable from other hosts"))
      << joined(errs);
  EXPECT_TRUE(any_contains(errs, "stereoflowctl keygen")) << joined(errs);
  EXPECT_TRUE(
      errors_of("api: {pub_endpoint: 'tcp://127.0.0.1:5555', control_endpoint: 'ipc:///tmp/c'}\n")
          .empty());
}

TEST(ApiSecurity, KeyFilesMustHoldZ85Keys) {
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("sf_keys_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir / "clients");
  std::ofstream(dir / "server.secret") << "# a comment\n\n  not a key  \n";
  const std::string yaml =
      "api:\n  pub_endpoint: tcp://0.0.0.0:5555\n  security:\n    server_secret_key_file: " +
      (dir / "server.secret").string() +
      "\n    authorized_keys_dir: " + (dir / "clients").string() + "\n";
  auto errs = errors_of(yaml);
  EXPECT_TRUE(any_contains(errs, "server.secret: expected a 40-character Z85 CURVE key"))
      << joined(errs);
  EXPECT_FALSE(any_contains(errs, "reachable from other hosts")) << joined(errs);
  char pub[41], secret[41];
  ASSERT_EQ(zmq_curve_keypair(pub, secret), 0);
  std::ofstream(dir / "server.secret") << "# a comment\n" << secret << "\n";
  std::ofstream(dir / "clients" / "a.pub") << pub << "\n";
  EXPECT_TRUE(errors_of(yaml).empty()) << joined(errors_of(yaml));
  EXPECT_EQ(read_authorized_keys((dir / "clients").string()), std::vector<std::string>{pub});
  std::ofstream(dir / "clients" / "b.pub") << "short\n";
  errs = errors_of(yaml);
  EXPECT_TRUE(any_contains(errs, "b.pub: expected a 40-character Z85 CURVE key")) << joined(errs);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace stereoflow

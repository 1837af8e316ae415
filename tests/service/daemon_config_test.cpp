#include "daemon/service/daemon_config.hpp"

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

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
  EXPECT_TRUE(any_contains(errors_of("cameras:\n  left: {source: replay}\n"), "cameras.left.sequence_dir"));
  EXPECT_TRUE(any_contains(errors_of("cameras:\n  left: {source: replay, sequence_dir: /nonexistent/x}\n"),
                           "not a directory"));
  EXPECT_TRUE(any_contains(errors_of("cameras:\n  left: {scenario: nope}\n  right: {scenario: nope}\n"),
                           "unknown scenario 'nope'"));
  EXPECT_TRUE(any_contains(errors_of("cameras:\n  left: {seed: 1}\n  right: {seed: 2}\n"), "same scene"));
  EXPECT_TRUE(any_contains(errors_of("api: {pub_endpoint: 'tcp://a:1', control_endpoint: 'tcp://a:1'}\n"),
                           "must differ"));
}

TEST(DaemonConfig, SyntaxErrorsNameTheLine) {
  const auto errs = errors_of("service:\n  queue_depth: [1,\n");
  ASSERT_EQ(errs.size(), 1u);
  EXPECT_NE(errs[0].find("t.yaml:"), std::string::npos);
  EXPECT_TRUE(any_contains(errors_of("- a\n- b\n"), "expected a map"));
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

}  // namespace
}  // namespace stereoflow

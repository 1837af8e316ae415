// stereoflow-export: a simulated pouring run as MCAP, counted per topic, then read by readers
// that are not ours (tests/node: @mcap/core's stream and indexed readers with CRCs validated,
// protobufjs decoding each channel's first message from the schema the file carries), and a
// corrupted copy refused by them. The node checks need the npm packages that scripts/test.sh
// installs (scripts/node_deps.sh, into <build>/node); without them those tests skip, saying so.
#include "daemon/tools/mcap_export.hpp"

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <string>

#include <google/protobuf/descriptor.pb.h>
#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include "command_output.hpp"
#include "daemon/core/input_error.hpp"
#include "daemon/io/sequence.hpp"
#include "daemon/tools/results_io.hpp"
#include "descriptor_set.hpp"

namespace stereoflow {
namespace {
namespace fs = std::filesystem;

const std::string kBin = std::string(STEREOFLOW_BINARY_DIR);
const std::string kNodeModules = kBin + "/node/node_modules";

using Output = stereoflow::testing::CommandOutput;
Output run(const std::string& cmd) { return stereoflow::testing::run_command(cmd); }

// Why the node checks cannot run here, or "" when they can.
std::string node_missing() {
  if (run("node --version").code != 0) return "node is not installed";
  if (!fs::exists(kNodeModules + "/@mcap/core") || !fs::exists(kNodeModules + "/protobufjs") ||
      !fs::exists(kNodeModules + "/@foxglove/schemas"))
    return "the npm test packages are not installed in " + kNodeModules +
           " (bash scripts/node_deps.sh, which scripts/test.sh runs)";
  return "";
}

Output node(const std::string& script, const std::string& args) {
  return run("NODE_PATH=" + kNodeModules + " node " + std::string(STEREOFLOW_SOURCE_DIR) +
             "/tests/node/" + script + " " + args);
}

// One short simulated run (sequence, results with points), shared by the tests.
class McapExport : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("sf_mcap_export_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    const Output sim =
        run(kBin + "/daemon/tools/stereoflow-sim --scenario coke --seconds 0.5 --out " +
            (dir_ / "seq").string());
    ASSERT_EQ(sim.code, 0) << sim.out;
    const Output r = run(kBin + "/daemon/tools/stereoflow-run " + (dir_ / "seq").string() +
                         " --out " + (dir_ / "out").string() + " --points --quiet");
    ASSERT_EQ(r.code, 0) << r.out;
  }
  static void TearDownTestSuite() { fs::remove_all(dir_); }
  static fs::path dir_;
};
fs::path McapExport::dir_;

TEST(McapSchemas, AFileDescriptorSetCarriesEveryImportBeforeItsUser) {
  google::protobuf::FileDescriptorSet set;
  ASSERT_TRUE(set.ParseFromString(file_descriptor_set("foxglove.PointCloud")));
  std::vector<std::string> names;
  for (const auto& f : set.file()) names.push_back(f.name());
  ASSERT_FALSE(names.empty());
  EXPECT_EQ(names.back(), "foxglove/PointCloud.proto");
  for (const char* dep :
       {"foxglove/Pose.proto", "foxglove/Vector3.proto", "foxglove/Quaternion.proto",
        "foxglove/PackedElementField.proto", "google/protobuf/timestamp.proto"})
    EXPECT_NE(std::find(names.begin(), names.end() - 1, dep), names.end() - 1) << dep;
  EXPECT_EQ(std::set<std::string>(names.begin(), names.end()).size(), names.size());
  EXPECT_THROW(file_descriptor_set("no.such.Message"), std::runtime_error);
}

TEST(McapSchemas, YamlBecomesJsonWithNumbersAndBooleansUnquoted) {
  EXPECT_EQ(yaml_to_json("{t_ns: 12, set_roi: {cones: [{half_angle_deg: 30.5}]}, on: true}"),
            R"({"t_ns":12,"set_roi":{"cones":[{"half_angle_deg":30.5}]},"on":true})");
  EXPECT_EQ(yaml_to_json(R"([a "q", '12', 1e-3, inf, "x\ty"])"),
            R"(["a \"q\"","12",1e-3,"inf","x\u0009y"])");
}

TEST_F(McapExport, EveryFrameResultAndRequestIsOneMessageOnItsTopic) {
  const Sequence seq = open_sequence(dir_ / "seq");
  const auto results = read_results(dir_ / "out" / "results.csv");
  const YAML::Node control = YAML::LoadFile((dir_ / "seq" / "control.yaml").string());
  McapExportOptions opt;
  opt.results_dir = dir_ / "out";
  opt.chunk_bytes = 256 << 10;
  const McapExportStats st = export_mcap(dir_ / "seq", dir_ / "a.mcap", opt);
  const uint64_t frames = seq.frames.size();
  ASSERT_GT(frames, 10u);
  EXPECT_EQ(st.per_topic.at("/camera/left/image"), frames);
  EXPECT_EQ(st.per_topic.at("/camera/right/image"), frames);
  EXPECT_EQ(st.per_topic.at("/camera/left/calibration"), frames);
  EXPECT_EQ(st.per_topic.at("/tf"), 2 * frames);
  EXPECT_EQ(st.per_topic.at("/flow/summary"), results.size());
  EXPECT_EQ(st.per_topic.at("/flow/points"), results.size());
  EXPECT_EQ(st.per_topic.at("/control"), control.size());
  uint64_t sum = 0;
  for (const auto& [topic, n] : st.per_topic) sum += n;
  EXPECT_EQ(st.messages, sum);
  EXPECT_GT(st.chunks, 1u);
}

TEST_F(McapExport, ABadSequenceIsAnInputError) {
  EXPECT_THROW(export_mcap(dir_ / "no-such-seq", dir_ / "x.mcap", {}), InputError);
  McapExportOptions opt;
  opt.results_dir = dir_ / "no-such-out";
  EXPECT_THROW(export_mcap(dir_ / "seq", dir_ / "x.mcap", opt), InputError);
  const Output cli = run(kBin + "/daemon/tools/stereoflow-export " + (dir_ / "nothing").string() +
                         " " + (dir_ / "x.mcap").string());
  EXPECT_EQ(cli.code, 2) << cli.out;
  EXPECT_NE(cli.out.find("nothing"), std::string::npos) << cli.out;
}

TEST_F(McapExport, McapCoreReadsEveryRecordAndMessageAndProtobufjsDecodesThem) {
  if (const std::string why = node_missing(); !why.empty()) GTEST_SKIP() << why;
  const fs::path file = dir_ / "b.mcap";
  const Output cli =
      run(kBin + "/daemon/tools/stereoflow-export " + (dir_ / "seq").string() + " " +
          file.string() + " --results " + (dir_ / "out").string() + " --chunk-kib 256");
  ASSERT_EQ(cli.code, 0) << cli.out;
  const Sequence seq = open_sequence(dir_ / "seq");
  const std::string n = std::to_string(seq.frames.size());
  const Output v = node("validate_mcap.js", file.string() + " '{\"/camera/left/image\": " + n +
                                                ", \"/camera/right/calibration\": " + n + "}'");
  ASSERT_EQ(v.code, 0) << v.out;
  for (const char* type :
       {"foxglove.CompressedImage", "foxglove.CameraCalibration", "foxglove.FrameTransform",
        "foxglove.PointCloud", "stereoflow.v1.FlowSummaryMsg"})
    EXPECT_NE(v.out.find(type), std::string::npos) << type << " not decoded:\n" << v.out;

  // The same readers refuse a copy with one byte of a chunk changed (its CRC no longer holds).
  std::string bytes;
  {
    std::ifstream in(file, std::ios::binary);
    std::ostringstream s;
    s << in.rdbuf();
    bytes = s.str();
  }
  bytes[bytes.size() / 3] ^= 0x40;
  const fs::path bad = dir_ / "bad.mcap";
  std::ofstream(bad, std::ios::binary) << bytes;
  const Output vb = node("validate_mcap.js", bad.string());
  EXPECT_NE(vb.code, 0) << vb.out;
}

TEST_F(McapExport, RawImagesAreValidatedToo) {
  if (const std::string why = node_missing(); !why.empty()) GTEST_SKIP() << why;
  const fs::path file = dir_ / "raw.mcap";
  McapExportOptions opt;
  opt.raw_images = true;
  export_mcap(dir_ / "seq", file, opt);
  const Output v = node("validate_mcap.js", file.string());
  ASSERT_EQ(v.code, 0) << v.out;
  EXPECT_NE(v.out.find("foxglove.RawImage"), std::string::npos) << v.out;
}

TEST(FoxgloveSchemas, OurCopiesMatchThePublishedSchemasFieldForField) {
  if (const std::string why = node_missing(); !why.empty()) GTEST_SKIP() << why;
  const Output v = node("check_foxglove_schemas.js", std::string(STEREOFLOW_SOURCE_DIR) + "/proto");
  EXPECT_EQ(v.code, 0) << v.out;
}

}  // namespace
}  // namespace stereoflow

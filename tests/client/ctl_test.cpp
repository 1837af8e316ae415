// stereoflowctl run as a process against the real stereoflowd: exit codes, outputs, and the
// files it writes (snapshot and plot PNGs, recordings).
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include <google/protobuf/descriptor.h>
#include <google/protobuf/message.h>
#include <google/protobuf/struct.pb.h>
#include <google/protobuf/util/json_util.h>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "daemon_process.hpp"

namespace stereoflow::client {
namespace {

using namespace std::chrono_literals;
using testing::DaemonProcess;
using testing::ProcessResult;
using testing::run_process;
using testing::SharedDaemonTest;
using testing::TempDir;
namespace fs = std::filesystem;

// Parses JSON text into a protobuf Struct (a generic JSON object); false if it is not JSON.
bool parse_json(const std::string& text, google::protobuf::Struct& out) {
  return google::protobuf::util::JsonStringToMessage(text, &out).ok();
}

// Struct's map is read through reflection, not through Struct::fields(): the inline map accessors
// compile protobuf's map_field.h, whose MapFieldBase has two extra members under
// -fsanitize=thread, so in the TSan build they would read a Struct laid out by the uninstrumented
// libprotobuf at the wrong offsets (a SEGV in Map::find). Reflection runs inside libprotobuf.
const google::protobuf::Value* find_field(const google::protobuf::Struct& s, const std::string& k) {
  const auto* fields = s.GetDescriptor()->FindFieldByName("fields");
  const auto* refl = s.GetReflection();
  for (int i = 0; i < refl->FieldSize(s, fields); ++i) {
    const auto& entry = refl->GetRepeatedMessage(s, fields, i);
    const auto* er = entry.GetReflection();
    const auto* d = entry.GetDescriptor();
    if (er->GetString(entry, d->FindFieldByName("key")) == k)
      return &static_cast<const google::protobuf::Value&>(
          er->GetMessage(entry, d->FindFieldByName("value")));
  }
  return nullptr;
}

const google::protobuf::Value& field(const google::protobuf::Struct& s, const std::string& k) {
  static const google::protobuf::Value kNull;
  const auto* v = find_field(s, k);
  return v ? *v : kNull;
}

class Ctl : public SharedDaemonTest<Ctl> {
 protected:
  // stereoflowctl with the daemon's endpoints and `args`.
  ProcessResult ctl(std::vector<std::string> args, std::chrono::milliseconds deadline = 30s) {
    std::vector<std::string> argv = {STEREOFLOWCTL_PATH, "--pub", daemon_->pub(), "--control",
                                     daemon_->control()};
    // A slow (sanitizer) daemon answers slowly: the reply timeout scaled like the test's own
    // waits (the client's options()); the default run keeps the CLI's default.
    if (::stereoflow::testing::wait_scale() > 1)
      argv.insert(argv.end(),
                  {"--timeout-ms", std::to_string(3000 * ::stereoflow::testing::wait_scale())});
    argv.insert(argv.end(), args.begin(), args.end());
    return run_process(argv, dir_.path(), deadline);
  }

  TempDir dir_;
};

TEST_F(Ctl, StatusPrintsCamerasAndRates) {
  const auto r = ctl({"status"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("camera left"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("camera right"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("pairs "), std::string::npos) << r.out;
  EXPECT_NE(r.out.find(" /s"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("heap in use "), std::string::npos) << r.out;

  const auto j = ctl({"status", "--json"});
  ASSERT_EQ(j.exit_code, 0) << j.err;
  google::protobuf::Struct s;
  ASSERT_TRUE(parse_json(j.out, s)) << j.out;
  EXPECT_EQ(field(s, "cameras").list_value().values_size(), 2);
  EXPECT_EQ(field(s, "paused").bool_value(), false);
  EXPECT_GT(field(s, "heap_in_use_kb").number_value(), 0);
  EXPECT_GE(field(s, "heap_held_kb").number_value(), field(s, "heap_in_use_kb").number_value());
}

TEST_F(Ctl, LatestJsonParsesAndRoiSetConeShowsUpInIt) {
  const auto r = ctl({"latest", "--json"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  google::protobuf::Struct s;
  ASSERT_TRUE(parse_json(r.out, s)) << r.out;
  const auto& header = field(s, "header").struct_value();
  EXPECT_GT(field(header, "sequence").number_value(), 0);
  EXPECT_EQ(field(header, "frame_id").string_value(), "world");
  ASSERT_TRUE(field(field(s, "summary").struct_value(), "flow").has_bool_value());
  EXPECT_EQ(find_field(s, "points"), nullptr);  // only with --points

  const auto withp = ctl({"latest", "--json", "--points"});
  ASSERT_EQ(withp.exit_code, 0) << withp.err;
  ASSERT_TRUE(parse_json(withp.out, s)) << withp.out;
  EXPECT_EQ(field(s, "points").list_value().values_size(), field(s, "point_count").number_value());

  const auto set = ctl({"roi", "set-cone", "--apex", "0,0,0.09", "--axis", "0,0,1",
                        "--half-angle-deg", "30", "--length-m", "0.25", "--apply", "points"});
  ASSERT_EQ(set.exit_code, 0) << set.err;
  unsigned long long version = 0;
  ASSERT_EQ(std::sscanf(set.out.c_str(), "roi version %llu", &version), 1) << set.out;
  EXPECT_GT(version, 0u);
  // Wait (in-process, cheaply) until frames carry the version, then check the CLI shows it.
  Client c(daemon_->options());
  bool applied = false;
  for (int i = 0; i < 200 * ::stereoflow::testing::wait_scale() && !applied; ++i) {
    const auto f = c.latest(false);
    applied = f.ok() && f.value() && f.value()->header.roi_version >= version;
    if (!applied) std::this_thread::sleep_for(50ms);
  }
  ASSERT_TRUE(applied) << "frames never carried roi_version " << version;
  const auto l = ctl({"latest", "--json"});
  ASSERT_EQ(l.exit_code, 0) << l.err;
  ASSERT_TRUE(parse_json(l.out, s)) << l.out;
  EXPECT_EQ(field(field(s, "header").struct_value(), "roi_version").number_value(),
            static_cast<double>(version));

  const auto clear = ctl({"roi", "clear"});
  ASSERT_EQ(clear.exit_code, 0) << clear.err;
  unsigned long long v2 = 0;
  ASSERT_EQ(std::sscanf(clear.out.c_str(), "roi version %llu", &v2), 1) << clear.out;
  EXPECT_GT(v2, version);
}

TEST_F(Ctl, LatestJsonAndWatchShowTheOpeningRelativeFieldsOnceFitted) {
  // The synthetic scene's receiver: rim centre at (0, 0, 0.09) m, radius 0.05 m (PouringLayout's
  // defaults); start the fit a little off.
  const auto fit =
      ctl({"fit-opening", "--radius", "0.05", "--centre", "0.01", "-0.01", "0.095"}, 60s);
  ASSERT_EQ(fit.exit_code, 0) << fit.out << fit.err;
  Client c(daemon_->options());
  bool related = false;
  for (int i = 0; i < 200 * ::stereoflow::testing::wait_scale() && !related; ++i) {
    const auto f = c.latest(false);
    related = f.ok() && f.value() && f.value()->summary.opening_fitted &&
              f.value()->summary.n_points_avg > 0;
    if (!related) std::this_thread::sleep_for(50ms);
  }
  ASSERT_TRUE(related) << "no frame related to the fitted opening";
  // The scene pours into the cup from above: every frame from now on has the opening fields.
  google::protobuf::Struct s;
  bool shown = false;
  for (int attempt = 0; attempt < 20 && !shown; ++attempt) {
    const auto l = ctl({"latest", "--json"});
    ASSERT_EQ(l.exit_code, 0) << l.err;
    ASSERT_TRUE(parse_json(l.out, s)) << l.out;
    const auto& summary = field(s, "summary").struct_value();
    ASSERT_TRUE(field(summary, "opening_fitted").bool_value()) << l.out;
    if (field(summary, "n_points_avg").number_value() == 0)
      continue;  // nothing to relate in this one
    shown = true;
    const auto& rel = field(summary, "avg_rel_opening").list_value();  // [x, y, z]
    const auto& avg = field(summary, "avg").list_value();
    ASSERT_EQ(rel.values_size(), 3) << l.out;
    ASSERT_EQ(avg.values_size(), 3) << l.out;
    // avg - centre, and the centre is within a few mm of the true rim centre.
    EXPECT_NEAR(avg.values(2).number_value() - rel.values(2).number_value(), 0.09, 0.005) << l.out;
    EXPECT_TRUE(field(summary, "inside_opening").has_bool_value()) << l.out;
    EXPECT_TRUE(field(summary, "avg_height_above_opening_m").has_number_value()) << l.out;
  }
  EXPECT_TRUE(shown) << "no latest frame with an average flow position";

  const auto w = ctl({"watch", "--seconds", "2"}, 20s);
  ASSERT_EQ(w.exit_code, 0) << w.err;
  EXPECT_NE(w.out.find("opening"), std::string::npos) << w.out;
}

TEST_F(Ctl, DaemonErrorsExitOneAndNameTheField) {
  const auto r = ctl({"roi", "set-cone", "--apex", "0,0,0.09", "--axis", "0,0,1",
                      "--half-angle-deg", "95", "--length-m", "0.25"});
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("OUT_OF_RANGE"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("half_angle_deg"), std::string::npos) << r.err;

  const auto p = ctl({"params", "set", "no.such.param=3"});
  EXPECT_EQ(p.exit_code, 1);
  EXPECT_NE(p.err.find("NOT_FOUND"), std::string::npos) << p.err;
}

TEST_F(Ctl, UsageErrorsExitTwo) {
  EXPECT_EQ(ctl({"no-such-command"}).exit_code, 2);
  EXPECT_EQ(ctl({"roi", "set-cone", "--apex", "0,0"}).exit_code, 2);
  EXPECT_EQ(ctl({"pose", "set", "1", "0", "0"}).exit_code, 2);
  EXPECT_EQ(ctl({"params", "set", "novalue"}).exit_code, 2);
  const auto help = ctl({"--help"});
  EXPECT_EQ(help.exit_code, 0);
  EXPECT_NE(help.out.find("snapshot"), std::string::npos);
}

TEST_F(Ctl, ParamsPoseAndPause) {
  const auto g = ctl({"params", "get"});
  ASSERT_EQ(g.exit_code, 0) << g.err;
  EXPECT_NE(g.out.find("service.status_period_s"), std::string::npos) << g.out;
  const auto y = ctl({"params", "get", "--yaml"});
  ASSERT_EQ(y.exit_code, 0) << y.err;
  EXPECT_NE(y.out.find("control_endpoint"), std::string::npos) << y.out;
  const auto s = ctl({"params", "set", "service.status_period_s=0.3"});
  ASSERT_EQ(s.exit_code, 0) << s.err;
  EXPECT_NE(s.out.find("service.status_period_s = 0.3"), std::string::npos) << s.out;
  ASSERT_EQ(ctl({"params", "set", "service.status_period_s=0.25"}).exit_code, 0);

  // Negative numbers are values, not options.
  const auto pose = ctl({"pose", "set", "1", "0", "0", "-0.01", "0", "1", "0", "0", "0", "0", "1",
                         "0", "0", "0", "0", "1"});
  EXPECT_EQ(pose.exit_code, 0) << pose.err;
  const auto id = ctl({"pose", "set", "1", "0", "0", "0", "0", "1", "0", "0", "0", "0", "1", "0",
                       "0", "0", "0", "1"});
  EXPECT_EQ(id.exit_code, 0) << id.err;

  const auto pa = ctl({"pause"});
  ASSERT_EQ(pa.exit_code, 0) << pa.err;
  EXPECT_NE(pa.out.find("paused"), std::string::npos);
  const auto re = ctl({"resume"});
  ASSERT_EQ(re.exit_code, 0) << re.err;
  EXPECT_NE(re.out.find("running"), std::string::npos);
}

TEST_F(Ctl, ContainerSetPoseAndClear) {
  const auto help = ctl({"container", "set", "--help"});
  EXPECT_EQ(help.exit_code, 0) << help.err;
  EXPECT_NE(help.out.find("--cylinder"), std::string::npos) << help.out;
  const auto set = ctl({"container", "set", "--box", "-0.04,-0.03,-0.06,0.04,0.03,0.06", "--spout",
                        "0.04,0,0.06", "--margin-px", "2"});
  ASSERT_EQ(set.exit_code, 0) << set.err;
  const auto version = [](const std::string& out) {
    const size_t at = out.find("container version ");
    return at == std::string::npos ? 0ul : std::stoul(out.substr(at + 18));
  };
  const unsigned long v = version(set.out);
  EXPECT_GT(v, 0ul) << set.out;
  const auto cyl =
      ctl({"container", "set", "--cylinder", "0.035,-0.05,0.07", "--spout", "0.035,0,0.07"});
  ASSERT_EQ(cyl.exit_code, 0) << cyl.err;
  EXPECT_EQ(version(cyl.out), v + 1) << cyl.out;
  const auto prism = ctl(
      {"container", "set", "--prism", "0,0,0.05,0,0,0.05", "--z", "0,0.1", "--spout", "0,0,0.1"});
  ASSERT_EQ(prism.exit_code, 0) << prism.err;
  const auto pose = ctl({"container", "pose", "1", "0", "0", "-0.01", "0", "1", "0", "0", "0", "0",
                         "1", "0.2", "0", "0", "0", "1"});
  ASSERT_EQ(pose.exit_code, 0) << pose.err;
  EXPECT_NE(pose.out.find("poses held"), std::string::npos) << pose.out;
  const auto cone = ctl({"roi", "set-cone", "--apex", "0.04,0,0.06", "--axis", "0,0,-1",
                         "--half-angle-deg", "20", "--length-m", "0.3", "--frame", "container"});
  ASSERT_EQ(cone.exit_code, 0) << cone.err;
  const auto bad = ctl({"container", "set", "--prism", "0,0,0.1,0,0.02,0.01,0,0.1", "--z", "0,0.1",
                        "--spout", "0,0,0"});
  EXPECT_EQ(bad.exit_code, 1) << bad.out;
  EXPECT_NE(bad.err.find("set_source_container.prism.polygon"), std::string::npos) << bad.err;
  EXPECT_EQ(ctl({"container", "set", "--spout", "0,0,0"}).exit_code, 2)
      << "no shape is a usage error";
  const auto clear = ctl({"container", "clear"});
  ASSERT_EQ(clear.exit_code, 0) << clear.err;
  EXPECT_EQ(version(clear.out), v + 3) << clear.out;
  ASSERT_EQ(ctl({"roi", "clear"}).exit_code, 0);
}

TEST_F(Ctl, WatchShowsTheTableAndStops) {
  const auto r = ctl({"watch", "--seconds", "2"}, 20s);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  // Not a terminal: one data line per second, each with a flow state and a rate.
  EXPECT_TRUE(r.out.find(" ON ") != std::string::npos || r.out.find(" off ") != std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find("/s"), std::string::npos) << r.out;
}

TEST_F(Ctl, RecordWritesASequenceDirectory) {
  const fs::path dir = daemon_->dir() / "recordings" / "ctl_rec";
  // A fixed time, as the CLI records: the test asserts no pair count (a loaded or sanitized
  // daemon may record none in a second; ClientDaemon.RecordingWritesASequenceDirectory waits
  // for rows), only that the count printed is the rows on disk.
  const auto r = ctl({"record", dir.string(), "--seconds", "1"}, 30s);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  unsigned long long pairs = 0, dropped = 0;
  const size_t at = r.out.find("recorded ");
  ASSERT_NE(at, std::string::npos) << r.out;
  ASSERT_EQ(std::sscanf(r.out.c_str() + at, "recorded %llu pairs (%llu dropped)", &pairs, &dropped),
            2)
      << r.out;
  EXPECT_TRUE(fs::exists(dir / "frames.csv"));
  EXPECT_EQ(pairs, testing::frames_csv_rows(dir)) << r.out;
  EXPECT_TRUE(fs::exists(dir / "calib.yaml"));
}

TEST_F(Ctl, SnapshotWritesThreeByTwoTilesOfTheCameraSize) {
  Client c(daemon_->options());
  auto snap = c.snapshot();
  for (int i = 0; i < 3 && !snap.ok() && snap.error().code == ErrorCode::kUnavailable; ++i)
    snap = c.snapshot();  // a loaded machine may process no pair within the daemon's timeout
  ASSERT_TRUE(snap.ok() && snap.value()) << (snap.ok() ? "none" : snap.error().to_string());
  const int w = snap.value()->left.width, h = snap.value()->left.height;

  const fs::path png = dir_.path() / "snapshot.png";
  const auto r = ctl({"snapshot", png.string()});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const cv::Mat img = cv::imread(png.string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.cols, 3 * w);
  EXPECT_EQ(img.rows, 2 * h);
}

TEST_F(Ctl, PlotFromLiveSummariesAndFromResultsCsv) {
  const fs::path live = dir_.path() / "live.png";
  const auto r = ctl(
      {"plot", live.string(), "--seconds", "2", "--target", "0,0,0.09", "--radius-m", "0.05"}, 20s);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  cv::Mat img = cv::imread(live.string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.size(), cv::Size(960, 540));

  const fs::path csv = dir_.path() / "results.csv";
  {
    std::ofstream f(csv);
    f << "index,t_ns,flow,n_points,avg_x,avg_y,avg_z\n";
    for (int i = 0; i < 120; ++i) {
      const bool flow = i < 50 || i > 70;
      f << i << "," << 1000000000LL + i * 16666667LL << "," << (flow ? 1 : 0) << ","
        << (flow ? 40 : 0) << ",";
      if (flow)
        f << 0.01 * std::sin(i * 0.1) << "," << 0.01 * std::cos(i * 0.1) << ",0.15";
      else
        f << ",,";
      f << "\n";
    }
  }
  const fs::path off = dir_.path() / "offline.png";
  const auto o = ctl({"plot", off.string(), "--results", csv.string(), "--size", "800x400"});
  ASSERT_EQ(o.exit_code, 0) << o.err;
  EXPECT_NE(o.out.find("120 samples, 99 with flow"), std::string::npos) << o.out;
  img = cv::imread(off.string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.size(), cv::Size(800, 400));

  // A malformed results.csv is reported with its file and line.
  {
    std::ofstream f(csv);
    f << "index,t_ns,flow,n_points,avg_x,avg_y,avg_z\n0,abc,1,1,0,0,0\n";
  }
  const auto bad = ctl({"plot", off.string(), "--results", csv.string()});
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("results.csv:2"), std::string::npos) << bad.err;
}

TEST(CtlNoDaemon, ExitsOneWithATimeoutInsteadOfHanging) {
  TempDir dir;
  const std::string none = "ipc://" + (dir.path() / "none.sock").string();
  const auto r = run_process(
      {STEREOFLOWCTL_PATH, "--control", none, "--pub", none, "--timeout-ms", "200", "status"},
      dir.path(), 20s);
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("TIMEOUT"), std::string::npos) << r.err;
  const auto w = run_process(
      {STEREOFLOWCTL_PATH, "--control", none, "--pub", none, "watch", "--seconds", "0.5"},
      dir.path(), 20s);
  EXPECT_EQ(w.exit_code, 1);
  EXPECT_NE(w.err.find("no flow summaries"), std::string::npos) << w.err;
}

}  // namespace
}  // namespace stereoflow::client

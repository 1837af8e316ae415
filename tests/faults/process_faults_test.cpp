// Faults of the daemon's process and its machine, on the real stereoflowd (synthetic cameras,
// tests/service/daemon_harness.hpp): the disk full during a recording, SIGHUP with a broken
// configuration file, SIGKILL during a recording, and a CPU hog on the daemon's core. Every wait
// is for a condition (a status, a file's rows), never for a period.
#include <sched.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "daemon/io/sequence.hpp"
#include "service/daemon_harness.hpp"

namespace stereoflow {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using testing::Daemon;
using testing::wait_for;

/// Lines of a text file (0 when it cannot be read).
size_t line_count(const fs::path& p) {
  std::ifstream f(p);
  size_t n = 0;
  for (std::string line; std::getline(f, line);) ++n;
  return n;
}

bool start_recording(Daemon& d, const std::string& dir, v1::Reply& r) {
  v1::Request req;
  req.mutable_start_recording()->set_dir(dir);
  return d.request(req, r) && r.has_start_recording();
}

TEST(ProcessFaults, TheDiskFullDuringARecordingStopsItWithItsErrorInTheStatusAndTheDaemonLives) {
  // Every file the daemon writes may grow to 16 kB (RLIMIT_FSIZE, inherited through fork and
  // exec): less than one recorded image. The daemon must not die of SIGXFSZ; its writes fail
  // with EFBIG as they would with ENOSPC on a full disk.
  rlimit old{};
  ASSERT_EQ(::getrlimit(RLIMIT_FSIZE, &old), 0);
  rlimit small = old;
  small.rlim_cur = 16 * 1024;
  ASSERT_EQ(::setrlimit(RLIMIT_FSIZE, &small), 0);
  Daemon d("", "full");
  ASSERT_EQ(::setrlimit(RLIMIT_FSIZE, &old), 0);
  ASSERT_TRUE(d.wait_ready()) << d.log();
  v1::Reply r;
  ASSERT_TRUE(start_recording(d, "full", r)) << r.DebugString();
  v1::Status st;
  ASSERT_TRUE(wait_for(
      [&] {
        st = d.status();
        return !d.alive() || (!st.recording() && !st.recording_error().empty());
      },
      20s))
      << st.DebugString();
  ASSERT_TRUE(d.alive()) << "the daemon died of the full disk:\n" << d.log();
  EXPECT_NE(st.recording_error().find("File too large"), std::string::npos) << st.recording_error();
  EXPECT_EQ(st.recording_stopped().rfind("write error: ", 0), 0u) << st.recording_stopped();
  // It serves and publishes on; StopRecording collects the stopped recording with its error.
  const uint64_t pairs = st.pairs();
  EXPECT_TRUE(wait_for([&] { return d.status().pairs() >= pairs + 30; }, 10s));
  v1::Request stop;
  stop.mutable_stop_recording();
  ASSERT_TRUE(d.request(stop, r));
  ASSERT_TRUE(r.has_error()) << r.DebugString();
  EXPECT_NE(r.error().message().find("File too large"), std::string::npos) << r.error().message();
  EXPECT_EQ(d.stop(), 0) << d.log();
}

TEST(ProcessFaults, SighupWithABrokenFileKeepsTheRunningConfigurationAndSaysWhy) {
  Daemon d("pipeline:\n  stereo:\n    row_step: 3\n", "hup");
  ASSERT_TRUE(d.wait_ready()) << d.log();
  const auto running = [&](double& row_step, uint64_t& version) {
    v1::Request req;
    req.mutable_get_config();
    v1::Reply r;
    if (!d.request(req, r, 1000ms)) return false;
    version = r.config().params_version();
    for (const auto& p : r.config().params())
      if (p.name() == "pipeline.stereo.row_step") row_step = p.value();
    return true;
  };
  double row_step = 0;
  uint64_t version = 0;
  ASSERT_TRUE(running(row_step, version));
  ASSERT_EQ(row_step, 3);
  std::string good;
  {
    std::ifstream f(d.config_path());
    good.assign(std::istreambuf_iterator<char>(f), {});
  }
  struct Broken {
    const char* what;
    std::function<void()> make;
    const char* reason;  // in Status.reload_error
  };
  const fs::path cfg = d.config_path();
  const Broken broken[] = {
      {"the file removed", [&] { fs::remove(cfg); }, cfg.c_str()},
      {"the file cut short in a key",
       [&] { std::ofstream(cfg) << good.substr(0, good.find("row_step") + 3); }, cfg.c_str()},
      {"a value out of its range",
       [&] { std::ofstream(cfg) << good.substr(0, good.find("row_step")) << "row_step: 5000\n"; },
       "row_step"},
      {"not YAML", [&] { std::ofstream(cfg) << "\x01\x02 ][ {\n"; }, cfg.c_str()},
  };
  for (const Broken& b : broken) {
    SCOPED_TRACE(b.what);
    b.make();
    const uint64_t status_before = d.status().sequence();
    d.signal(SIGHUP);
    v1::Status st;
    ASSERT_TRUE(wait_for(
        [&] {
          st = d.status();
          return !d.alive() || st.reload_error().find(b.reason) != std::string::npos;
        },
        10s))
        << st.reload_error() << "\n"
        << d.log();
    ASSERT_TRUE(d.alive()) << d.log();
    // The running configuration is kept and the daemon publishes on.
    double now_row_step = 0;
    uint64_t now_version = 0;
    ASSERT_TRUE(running(now_row_step, now_version));
    EXPECT_EQ(now_row_step, 3);
    EXPECT_EQ(now_version, version);
    EXPECT_TRUE(wait_for([&] { return d.status().sequence() > status_before + 2; }, 10s));
    EXPECT_NE(d.log().find("reload"), std::string::npos);
    std::ofstream(cfg) << good;  // the next case starts from the good file
  }
  d.signal(SIGHUP);
  EXPECT_TRUE(wait_for([&] { return d.status().reload_error().empty(); }, 10s))
      << d.status().reload_error();
  EXPECT_EQ(d.stop(), 0) << d.log();
}

TEST(ProcessFaults, SigkillDuringARecordingLeavesASequenceThatReadsBackToTheLastWholeFrame) {
  Daemon d("", "kill");
  ASSERT_TRUE(d.wait_ready()) << d.log();
  v1::Reply r;
  ASSERT_TRUE(start_recording(d, "killed", r)) << r.DebugString();
  const fs::path seq = d.dir() / "rec" / "killed";
  ASSERT_TRUE(wait_for([&] { return line_count(seq / "frames.csv") >= 1 + 10; }, 20s)) << d.log();
  d.signal(SIGKILL);
  ASSERT_TRUE(wait_for([&] { return !d.alive(); }, 5s));
  EXPECT_EQ(d.stop(), 128 + SIGKILL);

  // Every row of frames.csv is a whole frame: both images decode at the calibration's size.
  const size_t rows = line_count(seq / "frames.csv") - 1;
  Sequence s = open_sequence(seq);
  ASSERT_EQ(s.frames.size(), rows);
  cv::Mat img;
  for (const SequenceFrame& f : s.frames) {
    EXPECT_NO_THROW(read_gray(seq / f.left, img, s.calib.image_size)) << f.left;
    EXPECT_NO_THROW(read_gray(seq / f.right, img, s.calib.image_size)) << f.right;
  }
  // It replays (without control.yaml and pairs.csv, which the kill left unwritten).
  const fs::path out = d.dir() / "replay";
  const std::string cmd = std::string(STEREOFLOW_BINARY_DIR) + "/daemon/tools/stereoflow-run '" +
                          seq.string() + "' --out '" + out.string() + "' --quiet 2>&1";
  FILE* p = ::popen(cmd.c_str(), "r");
  ASSERT_NE(p, nullptr);
  std::string output;
  char buf[4096];
  for (size_t n; (n = std::fread(buf, 1, sizeof buf, p)) > 0;) output.append(buf, n);
  EXPECT_EQ(::pclose(p), 0) << output;
  EXPECT_EQ(line_count(out / "results.csv"), rows + 1) << output;

  // A row the kill cut short (the last line without its newline) is not read: the sequence
  // still ends at the last whole frame.
  std::ofstream(seq / "frames.csv", std::ios::app) << rows << ",left/" << rows << ".png,righ";
  s = open_sequence(seq);
  EXPECT_EQ(s.frames.size(), rows);
}

TEST(ProcessFaults, ACpuHogOnTheDaemonsCoreCostsCountedDropsNotACrashAndRatesAreReported) {
  // The daemon and a busy loop on one core (the first this process may use).
  cpu_set_t all, one;
  ASSERT_EQ(::sched_getaffinity(0, sizeof all, &all), 0);
  int cpu = 0;
  while (!CPU_ISSET(cpu, &all)) ++cpu;
  CPU_ZERO(&one);
  CPU_SET(cpu, &one);
  ASSERT_EQ(::sched_setaffinity(0, sizeof one, &one), 0);
  Daemon d("", "hog");
  ASSERT_EQ(::sched_setaffinity(0, sizeof all, &all), 0);
  ASSERT_TRUE(d.wait_ready(120s)) << d.log();

  const pid_t hog = ::fork();
  if (hog == 0) {
    ::prctl(PR_SET_PDEATHSIG, SIGKILL);
    ::sched_setaffinity(0, sizeof one, &one);
    volatile uint64_t spins = 0;
    for (;;) spins = spins + 1;
  }
  ASSERT_GT(hog, 0);
  const v1::Status before = d.status();
  // Four status periods and 60 more pairs under the hog.
  v1::Status st;
  const bool ran = wait_for(
      [&] {
        st = d.status();
        return !d.alive() ||
               (st.sequence() >= before.sequence() + 4 && st.pairs() >= before.pairs() + 60);
      },
      60s);
  ::kill(hog, SIGKILL);
  ::waitpid(hog, nullptr, 0);
  ASSERT_TRUE(d.alive()) << d.log();
  ASSERT_TRUE(ran) << st.DebugString();
  // Rates reported for the last period.
  EXPECT_GT(st.pairs_per_s(), 0) << st.DebugString();
  EXPECT_GT(st.cameras(0).fps(), 0);
  EXPECT_GT(st.cameras(1).fps(), 0);
  EXPECT_GT(st.cpu_percent(), 0);
  EXPECT_TRUE(st.failed_threads().empty());
  // Every left frame is accounted for: published, skipped, or counted as dropped somewhere;
  // at most the frames in flight (the capture queue, the flow slots) are neither yet.
  const v1::CameraStatus& L = st.cameras(0);
  const int64_t accounted = static_cast<int64_t>(st.pairs() + st.pairs_skipped() + L.queue_drops() +
                                                 L.flow_drops() + L.size_drops());
  const int64_t in_flight = static_cast<int64_t>(L.frames()) - accounted;
  EXPECT_GE(in_flight, -2) << st.DebugString();
  EXPECT_LE(in_flight, 4 + 20 + 4) << st.DebugString();
  std::printf(
      "under the hog: %.1f pairs/s, cameras %.1f / %.1f fps, drops: queue %llu/%llu flow %llu/%llu "
      "source %llu/%llu\n",
      st.pairs_per_s(), st.cameras(0).fps(), st.cameras(1).fps(),
      static_cast<unsigned long long>(L.queue_drops()),
      static_cast<unsigned long long>(st.cameras(1).queue_drops()),
      static_cast<unsigned long long>(L.flow_drops()),
      static_cast<unsigned long long>(st.cameras(1).flow_drops()),
      static_cast<unsigned long long>(L.source_drops()),
      static_cast<unsigned long long>(st.cameras(1).source_drops()));
  EXPECT_EQ(d.stop(), 0) << d.log();
}

}  // namespace
}  // namespace stereoflow

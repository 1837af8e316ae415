// stereoflow-loadtest: measures a running (or freshly started) stereoflowd from the outside:
// capture -> publish latency, pairs per second, drops and CPU use, against the targets of
// the latency budget (p99 <= 10 ms, 60 pairs/s, no drops). `--minutes N` makes it a soak.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>
#include <zmq.hpp>

#include "daemon/capture/start_clock.hpp"
#include "daemon/core/input_error.hpp"
#include "daemon/service/curve_security.hpp"
#include "daemon/service/stats.hpp"
#include "stereoflow/v1/control.pb.h"
#include "stereoflow/v1/flow.pb.h"
#include "stereoflow/v1/status.pb.h"

namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using stereoflow::monotonic_now_ns;

struct Samples {
  std::vector<double> v;
  double p(double q) {
    if (v.empty()) return 0;
    std::vector<double> c = v;
    return stereoflow::percentile(c.data(), c.size(), q);
  }
};

fs::path self_dir() {
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  return ec ? fs::current_path() : exe.parent_path();
}

// CPU time (user + system, s) of a process from /proc/PID/stat.
double process_cpu_s(pid_t pid) {
  std::ifstream f("/proc/" + std::to_string(pid) + "/stat");
  std::string s((std::istreambuf_iterator<char>(f)), {});
  const size_t close = s.rfind(')');
  if (close == std::string::npos) return -1;
  std::istringstream rest(s.substr(close + 2));
  std::string field;
  double utime = 0, stime = 0;
  for (int i = 3; i <= 15 && rest >> field; ++i) {
    if (i == 14) utime = std::stod(field);
    if (i == 15) stime = std::stod(field);
  }
  return (utime + stime) / static_cast<double>(sysconf(_SC_CLK_TCK));
}

struct Args {
  std::string pub, control, daemon, config, server_key, client_key;
  double seconds = 10, minutes = 0, warmup_s = 2;
  double target_p99_ms = 10, target_rate = 60;
  double right_offset_ms = -1;
};

// The CURVE keys (docs/service.md, "Who may talk to the daemon"): Z85 text, as keygen writes
// them. Empty without --server-key / --client-key.
struct Keys {
  std::string server_public, client_public, client_secret;
};

// Returns false (after saying why) when the keys are given wrongly or cannot be read.
bool read_keys(const Args& a, Keys& k) {
  if (a.server_key.empty() && a.client_key.empty()) return true;
  if (a.pub.empty() || a.server_key.empty() || a.client_key.empty()) {
    std::fprintf(stderr, "--server-key and --client-key go together, with --pub/--control\n");
    return false;
  }
  try {
    k.server_public = stereoflow::read_curve_key_file(a.server_key);
    k.client_secret = stereoflow::read_curve_key_file(a.client_key);
  } catch (const stereoflow::InputError& e) {
    std::fprintf(stderr, "%s\n", e.what());
    return false;
  }
  char derived[41] = {};
  if (zmq_curve_public(derived, k.client_secret.c_str()) != 0) {
    std::fprintf(stderr, "%s: not a CURVE secret key\n", a.client_key.c_str());
    return false;
  }
  k.client_public = derived;
  return true;
}

// Starts a stereoflowd on the synthetic scene with ipc sockets in `tmp`; sets a.pub and
// a.control. Returns its pid, 0 after saying why it cannot.
pid_t start_daemon(Args& a, const fs::path& tmp) {
  fs::create_directories(tmp / "rec");
  a.pub = "ipc://" + (tmp / "pub.sock").string();
  a.control = "ipc://" + (tmp / "ctl.sock").string();
  std::string extra_yaml;
  if (!a.config.empty()) {
    std::ifstream extra(a.config);
    extra_yaml.assign(std::istreambuf_iterator<char>(extra), {});
  }
  if (a.right_offset_ms >= 0) {
    if (extra_yaml.find("cameras:") != std::string::npos) {
      std::fprintf(stderr,
                   "--right-offset-ms sets the cameras: not with a --config that has cameras\n");
      return 0;
    }
    char cams[160];
    std::snprintf(cams, sizeof cams,
                  "cameras:\n  left: {source: synthetic, right_offset_ms: %.3f}\n"
                  "  right: {source: synthetic, right_offset_ms: %.3f}\n",
                  a.right_offset_ms, a.right_offset_ms);
    extra_yaml += cams;
  }
  const std::string cfg = (tmp / "stereoflowd.yaml").string();
  {
    std::ofstream f(cfg);
    f << "api:\n  pub_endpoint: " << a.pub << "\n  control_endpoint: " << a.control << "\n";
    f << "service:\n  recordings_dir: " << (tmp / "rec").string() << "\n  log_level: warning\n";
    f << extra_yaml;
  }
  if (a.daemon.empty()) a.daemon = (self_dir() / "stereoflowd").string();
  const pid_t child = ::fork();
  if (child == 0) {
    ::execl(a.daemon.c_str(), a.daemon.c_str(), "--config", cfg.c_str(),
            static_cast<char*>(nullptr));
    ::_exit(127);
  }
  std::printf("started %s (pid %d)\n", a.daemon.c_str(), static_cast<int>(child));
  return child;
}

// What the subscriber measured.
struct Measurement {
  Samples daemon_ms, receive_ms;
  uint64_t frames = 0, gaps = 0, last_seq = 0;
  double cpu_sum = 0;
  int cpu_n = 0;
  uint64_t drops_first = UINT64_MAX, drops_last = 0;
  // The daemon's RSS (status.rss_kb): at the first status measured, once a tenth of the run has
  // passed (caches, rings and protobuf buffers are warm by then), and at the end.
  int64_t rss_first = -1, rss_tenth = -1, rss_last = -1;
  int64_t t_first = 0, t_last = 0;
  bool any = false;

  void flow(const stereoflow::v1::FlowFrame& f, int64_t now) {
    const auto& h = f.header();
    const int64_t cap = std::max(h.t_left_ns(), h.t_right_ns());
    daemon_ms.v.push_back(static_cast<double>(h.t_done_ns() - cap) * 1e-6);
    receive_ms.v.push_back(static_cast<double>(now - cap) * 1e-6);
    if (any && h.sequence() != last_seq + 1) gaps += h.sequence() - last_seq - 1;
    last_seq = h.sequence();
    if (!any) t_first = now;
    t_last = now;
    any = true;
    ++frames;
  }

  void status(const stereoflow::v1::Status& s, bool past_a_tenth) {
    cpu_sum += s.cpu_percent();
    ++cpu_n;
    uint64_t d = s.publish_drops();
    for (const auto& c : s.cameras()) d += c.source_drops() + c.queue_drops() + c.flow_drops();
    drops_first = std::min(drops_first, d);
    drops_last = d;
    const auto rss = static_cast<int64_t>(s.rss_kb());
    if (rss_first < 0) rss_first = rss;
    if (rss_tenth < 0 && past_a_tenth) rss_tenth = rss;
    rss_last = rss;
  }

  double span_s() const {
    return any && t_last > t_first ? static_cast<double>(t_last - t_first) * 1e-9 : 0;
  }
};

// Subscribes to the daemon's flow and status until the run's end (or the started daemon's
// exit: then *child becomes 0). child_cpu_0: the daemon's CPU seconds when measuring began.
Measurement measure(const Args& a, const Keys& k, pid_t* child, double* child_cpu_0) {
  zmq::context_t ctx(1);
  zmq::socket_t sub(ctx, zmq::socket_type::sub);
  sub.set(zmq::sockopt::rcvhwm, 100000);
  sub.set(zmq::sockopt::subscribe, "flow");
  sub.set(zmq::sockopt::subscribe, "status");
  if (!k.server_public.empty()) {
    sub.set(zmq::sockopt::curve_serverkey, k.server_public);
    sub.set(zmq::sockopt::curve_publickey, k.client_public);
    sub.set(zmq::sockopt::curve_secretkey, k.client_secret);
  }
  sub.connect(a.pub);

  Measurement m;
  const int64_t t_start = monotonic_now_ns();
  const int64_t t_measure = t_start + static_cast<int64_t>(a.warmup_s * 1e9);
  const int64_t t_end = t_measure + static_cast<int64_t>(a.seconds * 1e9);
  int64_t next_progress = t_measure + 10'000'000'000LL;
  while (monotonic_now_ns() < t_end) {
    zmq::pollitem_t item{static_cast<void*>(sub), 0, ZMQ_POLLIN, 0};
    zmq::poll(&item, 1, 200ms);
    if (*child > 0) {
      int st = 0;
      if (::waitpid(*child, &st, WNOHANG) == *child) {
        std::fprintf(stderr, "the daemon exited (status %d)\n", st);
        *child = 0;
        break;
      }
    }
    if (!(item.revents & ZMQ_POLLIN)) continue;
    zmq::message_t topic, payload;
    if (!sub.recv(topic) || !topic.more() || !sub.recv(payload)) continue;
    const int64_t now = monotonic_now_ns();
    const std::string t(static_cast<const char*>(topic.data()), topic.size());
    if (now < t_measure) continue;
    if (*child_cpu_0 < 0 && *child > 0) *child_cpu_0 = process_cpu_s(*child);
    if (t == "flow") {
      stereoflow::v1::FlowFrame f;
      if (f.ParseFromArray(payload.data(), static_cast<int>(payload.size()))) m.flow(f, now);
    } else if (t == "status") {
      stereoflow::v1::Status s;
      if (s.ParseFromArray(payload.data(), static_cast<int>(payload.size())))
        m.status(s, now >= t_measure + (t_end - t_measure) / 10);
    }
    if (now >= next_progress) {
      std::printf("  %.0f s: %llu updates, %llu gaps, rss %lld kB\n",
                  static_cast<double>(now - t_measure) * 1e-9,
                  static_cast<unsigned long long>(m.frames),
                  static_cast<unsigned long long>(m.gaps), static_cast<long long>(m.rss_last));
      std::fflush(stdout);
      next_progress += 10'000'000'000LL;
    }
  }
  return m;
}

// Prints the figures and the verdict; true on PASS.
bool report(const Args& a, const Measurement& m, double child_cpu_pct) {
  const double span_s = m.span_s();
  const double rate = span_s > 0 ? static_cast<double>(m.frames - 1) / span_s : 0;
  const uint64_t drops = m.drops_first == UINT64_MAX ? 0 : m.drops_last - m.drops_first;
  Samples daemon_ms = m.daemon_ms, receive_ms = m.receive_ms;
  std::printf("stereoflow-loadtest: %.1f s measured after %.1f s warm-up\n", span_s, a.warmup_s);
  std::printf("  updates received        %llu\n", static_cast<unsigned long long>(m.frames));
  std::printf("  pairs/s                 %.2f\n", rate);
  std::printf("  capture->publish  p50   %.2f ms   p99 %.2f ms   (daemon, header times)\n",
              daemon_ms.p(0.5), daemon_ms.p(0.99));
  std::printf("  capture->receive  p50   %.2f ms   p99 %.2f ms   (this subscriber)\n",
              receive_ms.p(0.5), receive_ms.p(0.99));
  std::printf("  sequence gaps           %llu\n", static_cast<unsigned long long>(m.gaps));
  std::printf("  daemon drops            %llu   (camera + queue + flow ring + publish)\n",
              static_cast<unsigned long long>(drops));
  std::printf("  CPU                     %.1f %% of one core (daemon status)",
              m.cpu_n ? m.cpu_sum / m.cpu_n : 0.0);
  if (child_cpu_pct >= 0) std::printf(", %.1f %% (/proc)", child_cpu_pct);
  std::printf(", %ld cores\n", sysconf(_SC_NPROCESSORS_ONLN));
  // Memory must stay flat: from the tenth of the run to its end, RSS may move by allocator
  // noise (2 MB or 2 %), not grow with the number of frames.
  const int64_t rss_growth = m.rss_tenth >= 0 && m.rss_last >= 0 ? m.rss_last - m.rss_tenth : 0;
  const bool rss_flat = rss_growth <= std::max<int64_t>(2048, m.rss_tenth / 50);
  std::printf(
      "  daemon RSS              %lld kB at start, %lld kB after a tenth, %lld kB at the end "
      "(%+lld kB)\n",
      static_cast<long long>(m.rss_first), static_cast<long long>(m.rss_tenth),
      static_cast<long long>(m.rss_last), static_cast<long long>(rss_growth));
  const bool pass = m.frames > 0 && daemon_ms.p(0.99) <= a.target_p99_ms &&
                    rate >= 0.98 * a.target_rate && m.gaps == 0 && drops == 0 && rss_flat;
  std::printf("%s: p99 <= %.1f ms, >= %.1f pairs/s, no drops, RSS flat\n", pass ? "PASS" : "FAIL",
              a.target_p99_ms, 0.98 * a.target_rate);
  return pass;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "stereoflow-loadtest: latency, rate, drops and CPU of stereoflowd, measured from a "
      "subscriber.\n"
      "By default it starts its own stereoflowd (synthetic scene, ipc sockets in a temporary\n"
      "directory); --pub/--control attach to a running one instead (with --server-key and\n"
      "--client-key for a daemon with api.security). Prints capture->publish\n"
      "latency p50/p99 (daemon side, from the FlowFrame headers) and capture->receive (this\n"
      "subscriber), pairs/s, sequence gaps, camera/queue drops and CPU use, then PASS or FAIL\n"
      "against the targets. Exit status 0 on PASS, 1 on FAIL, 2 on usage errors."};
  Args a;
  app.add_option("--pub", a.pub, "attach: the daemon's PUB endpoint");
  app.add_option("--control", a.control, "attach: the daemon's control endpoint");
  app.add_option("--daemon", a.daemon, "stereoflowd to start (default: next to this program)");
  app.add_option("--config", a.config, "extra YAML appended to the started daemon's configuration");
  app.add_option("--seconds", a.seconds, "measurement length (after the warm-up)")
      ->check(CLI::PositiveNumber);
  app.add_option("--minutes", a.minutes, "soak: measure this many minutes instead (e.g. 10)")
      ->check(CLI::PositiveNumber);
  app.add_option("--warmup", a.warmup_s, "seconds ignored at the start")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--target-p99-ms", a.target_p99_ms, "capture->publish p99 target (ms)");
  app.add_option("--target-rate", a.target_rate, "pairs/s target (the camera frame rate)");
  app.add_option(
         "--right-offset-ms", a.right_offset_ms,
         "the started daemon's synthetic right camera runs this many ms after the left one\n"
         "(0..16.6, the camera phase; default: the scene's, from its seed)")
      ->check(CLI::Range(0.0, 16.6));
  app.add_option("--server-key", a.server_key,
                 "attach, CURVE: the daemon's public key file (its api.security; SERVER.pub of "
                 "stereoflowctl keygen)");
  app.add_option("--client-key", a.client_key,
                 "attach, CURVE: this client's secret key file (CLIENT.secret; CLIENT.pub "
                 "authorised by the daemon)");
  CLI11_PARSE(app, argc, argv);
  if (a.minutes > 0) a.seconds = a.minutes * 60;
  if (!a.pub.empty() && a.right_offset_ms >= 0) {
    std::fprintf(stderr,
                 "--right-offset-ms configures the daemon it starts: not with --pub/--control\n");
    return 2;
  }
  if (a.pub.empty() != a.control.empty()) {
    std::fprintf(stderr, "--pub and --control go together\n");
    return 2;
  }
  Keys keys;
  if (!read_keys(a, keys)) return 2;

  pid_t child = 0;
  fs::path tmp;
  if (a.pub.empty()) {
    tmp = fs::temp_directory_path() / ("sf_loadtest_" + std::to_string(::getpid()));
    child = start_daemon(a, tmp);
    if (child == 0) {
      fs::remove_all(tmp);
      return 2;
    }
  }
  double cpu_child_0 = -1;
  const Measurement m = measure(a, keys, &child, &cpu_child_0);
  double child_cpu_pct = -1;
  if (child > 0 && cpu_child_0 >= 0 && m.span_s() > 0)
    child_cpu_pct = 100.0 * (process_cpu_s(child) - cpu_child_0) / m.span_s();
  const bool pass = report(a, m, child_cpu_pct);

  if (child > 0) {
    ::kill(child, SIGTERM);
    int st = 0;
    ::waitpid(child, &st, 0);
  }
  if (!tmp.empty()) fs::remove_all(tmp);
  return pass ? 0 : 1;
}

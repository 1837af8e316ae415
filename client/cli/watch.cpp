// stereoflowctl watch: a live table of the flow summaries and the daemon's status.
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <deque>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include "commands.hpp"
#include "interrupt.hpp"

namespace stereoflow::ctl {
namespace {

using clock = std::chrono::steady_clock;

struct WatchState {
  std::mutex mutex;
  std::optional<client::SummaryMessage> last;
  std::optional<client::Status> status;
  std::deque<clock::time_point> arrivals;  // of the last second, for the rate
  uint64_t received = 0;
};

std::string camera_text(const client::Status& s) {
  std::string out;
  for (const auto& c : s.cameras) {
    char buf[96];
    std::snprintf(buf, sizeof buf, "%s%s %s %.1f fps", out.empty() ? "" : ", ", c.side.c_str(),
                  c.up ? "up" : "DOWN", c.fps);
    out += buf;
  }
  return out.empty() ? "no cameras" : out;
}

}  // namespace

int cmd_watch(client::Client& c, double seconds, const client::Vec3& target) {
  WatchState st;
  client::Subscription sub;
  sub.on_summary = [&](const client::SummaryMessage& m) {
    std::lock_guard lock(st.mutex);
    const auto now = clock::now();
    st.last = m;
    ++st.received;
    st.arrivals.push_back(now);
    while (!st.arrivals.empty() && now - st.arrivals.front() > std::chrono::seconds(1))
      st.arrivals.pop_front();
  };
  sub.on_status = [&](const client::Status& s) {
    std::lock_guard lock(st.mutex);
    st.status = s;
  };
  const auto r = c.subscribe(sub);
  if (!r) return fail("watch", r.error());
  install_interrupt_handler();

  const bool tty = isatty(STDOUT_FILENO);
  const bool relative = target.x != 0 || target.y != 0 || target.z != 0;
  const auto start = clock::now();
  auto next_plain_line = start;
  int lines_drawn = 0;
  while (!interrupted()) {
    const double elapsed = std::chrono::duration<double>(clock::now() - start).count();
    if (seconds > 0 && elapsed >= seconds) break;
    std::string table;
    {
      std::lock_guard lock(st.mutex);
      const auto now = clock::now();
      while (!st.arrivals.empty() && now - st.arrivals.front() > std::chrono::seconds(1))
        st.arrivals.pop_front();
      char line[512];
      std::snprintf(line, sizeof line, "%-10s %-5s %-28s %7s %9s\n", "sequence", "flow",
                    relative ? "avg - target [m] (x y z)" : "avg [m] (x y z)", "points", "rate");
      table += line;
      if (st.last) {
        const auto& s = st.last->summary;
        std::string avg = "-";
        if (s.flow && s.n_points_avg > 0) {
          avg = format_vec3({s.avg.x - target.x, s.avg.y - target.y, s.avg.z - target.z});
        }
        // Once an opening is fitted: the average relative to it (paper Fig. 15, 18).
        std::string opening;
        if (s.opening_fitted) {
          opening = "  opening -";
          if (s.flow && s.n_points_avg > 0) {
            char buf[128];
            std::snprintf(buf, sizeof buf, "  opening %s %s h %+.3f m",
                          format_vec3(s.avg_rel_opening).c_str(), s.inside_opening ? "IN" : "out",
                          s.avg_height_above_opening_m);
            opening = buf;
          }
        }
        // The stream model: where the stream leaving now lands (relative to the target, as
        // the average) and how fast it flows there.
        std::string stream;
        const auto& d = s.dynamics;
        if (d.landing_valid) {
          char buf[160];
          std::snprintf(
              buf, sizeof buf, "  land %s +-%.1f mm%s  v %.2f m/s",
              format_vec3({d.landing_point.x - target.x, d.landing_point.y - target.y,
                           d.landing_point.z - target.z})
                  .c_str(),
              1e3 * d.landing_sigma_m,
              d.landing_plane == "opening" ? (d.landing_inside_opening ? " IN" : " out") : "",
              d.flow_speed_mps);
          stream = buf;
        } else if (!d.fit.empty() && d.fit != "no_points") {
          stream = "  stream " + d.fit;
        }
        std::snprintf(line, sizeof line, "%-10llu %-5s %-28s %7u %7zu/s%s%s\n",
                      static_cast<unsigned long long>(st.last->header.sequence),
                      s.flow ? "ON" : "off", avg.c_str(), s.n_points, st.arrivals.size(),
                      opening.c_str(), stream.c_str());
      } else {
        std::snprintf(line, sizeof line, "%-10s waiting for flow.summary on %s\n", "-",
                      c.options().pub_endpoint.c_str());
      }
      table += line;
      if (st.status) {
        const auto& s = *st.status;
        std::snprintf(
            line, sizeof line,
            "daemon: %.1f pairs/s  cpu %.0f%%  %s  capture->publish p99 %.1f ms  roi v%llu%s%s\n",
            s.pairs_per_s, s.cpu_percent, camera_text(s).c_str(), s.capture_to_publish.p99_ms,
            static_cast<unsigned long long>(s.roi_version), s.paused ? "  PAUSED" : "",
            s.recording ? "  RECORDING" : "");
      } else {
        std::snprintf(line, sizeof line, "daemon: no status yet\n");
      }
      table += line;
    }
    if (tty) {
      // Move back over the previous table and overwrite it line by line.
      for (int i = 0; i < lines_drawn; ++i) std::fputs("\033[1A\033[2K", stdout);
      std::fputs(table.c_str(), stdout);
      lines_drawn = 3;
      std::fflush(stdout);
    } else if (clock::now() >= next_plain_line) {
      // Not a terminal (a log, a pipe): the data line once a second.
      const auto first_nl = table.find('\n');
      const auto second_nl = table.find('\n', first_nl + 1);
      std::fputs(table.substr(first_nl + 1, second_nl - first_nl).c_str(), stdout);
      std::fflush(stdout);
      next_plain_line += std::chrono::seconds(1);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  c.unsubscribe();
  if (st.received == 0) {
    std::fprintf(stderr, "stereoflowctl: watch: no flow summaries received from %s\n",
                 c.options().pub_endpoint.c_str());
    return kExitFailed;
  }
  return kExitOk;
}

}  // namespace stereoflow::ctl

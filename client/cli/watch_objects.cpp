// stereoflowctl watch-objects: a live table of the depth-flow pipeline's tracked moving objects
// and its avoidance direction.
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include "commands.hpp"
#include "interrupt.hpp"

namespace stereoflow::ctl {
namespace {

using clock = std::chrono::steady_clock;

struct ObjectsState {
  std::mutex mutex;
  std::optional<client::ObjectsMessage> objects;
  std::optional<client::AvoidanceMessage> avoidance;
  std::optional<client::Status> status;
  uint64_t received = 0;
};

double norm(const client::Vec3& v) { return std::sqrt(v.x * v.x + v.y * v.y + v.z * v.z); }

// The lines under the column header: one per object, then avoidance and daemon lines.
std::string data_lines(const ObjectsState& st, const std::string& endpoint) {
  std::string out;
  char line[256];
  if (!st.objects) {
    std::snprintf(line, sizeof line, "waiting for objects on %s\n", endpoint.c_str());
    return line;
  }
  const auto& m = *st.objects;
  const auto confirmed = std::count_if(m.objects.begin(), m.objects.end(),
                                       [](const client::TrackedObject& o) { return o.confirmed; });
  std::snprintf(line, sizeof line,
                "depth-flow seq %llu  %zu tracked (%lld confirmed, %lld tentative)  %u detected\n",
                static_cast<unsigned long long>(m.header.sequence), m.objects.size(),
                static_cast<long long>(confirmed),
                static_cast<long long>(m.objects.size()) - static_cast<long long>(confirmed),
                m.detections);
  out += line;
  for (const auto& o : m.objects) {
    const client::Vec3 size{o.extent_max.x - o.extent_min.x, o.extent_max.y - o.extent_min.y,
                            o.extent_max.z - o.extent_min.z};
    std::snprintf(line, sizeof line, "%-5u %-24s %-24s %6.2f %-17s %7u %5.2f %5u%s\n", o.id,
                  format_vec3(o.centroid, 2).c_str(), format_vec3(o.velocity, 2).c_str(),
                  norm(o.velocity), format_vec3(size, 1).c_str(), o.points, o.confidence,
                  o.age_frames,
                  !o.confirmed   ? "  tentative"
                  : o.misses > 0 ? "  coasting"
                                 : "");
    out += line;
  }
  if (st.avoidance) {
    const auto& a = *st.avoidance;
    std::snprintf(line, sizeof line, "avoidance: direction %s  magnitude %.3f /m  potential %.4f\n",
                  format_vec3(a.direction, 2).c_str(), a.magnitude, a.potential);
    out += line;
  }
  if (st.status) {
    const auto& s = *st.status;
    std::snprintf(
        line, sizeof line,
        "daemon: %s  %.1f depth-flow/s  drops %llu  ego-motion %s  odometry %llu  cpu %.0f%%\n",
        s.pipeline.c_str(), s.depth_flow_per_s, static_cast<unsigned long long>(s.depth_flow_drops),
        s.ego_motion_source.c_str(), static_cast<unsigned long long>(s.odometry_samples),
        s.cpu_percent);
    out += line;
  }
  return out;
}

}  // namespace

int cmd_watch_objects(client::Client& c, double seconds) {
  ObjectsState st;
  client::Subscription sub;
  sub.on_objects = [&](const client::ObjectsMessage& m) {
    std::lock_guard lock(st.mutex);
    st.objects = m;
    ++st.received;
  };
  sub.on_avoidance = [&](const client::AvoidanceMessage& m) {
    std::lock_guard lock(st.mutex);
    st.avoidance = m;
  };
  sub.on_status = [&](const client::Status& s) {
    std::lock_guard lock(st.mutex);
    st.status = s;
  };
  // A late joiner sees the current objects at once.
  if (auto latest = c.latest_depth_flow(false); latest && latest.value()) {
    st.objects = latest.value()->objects;
    st.avoidance = latest.value()->avoidance;
  }
  const auto r = c.subscribe(sub);
  if (!r) return fail("watch-objects", r.error());
  install_interrupt_handler();

  const bool tty = isatty(STDOUT_FILENO);
  char header[160];
  std::snprintf(header, sizeof header, "%-5s %-24s %-24s %6s %-17s %7s %5s %5s\n", "id",
                "centroid [m] (x y z)", "velocity [m/s]", "speed", "size [m]", "points", "conf",
                "age");
  const auto start = clock::now();
  auto next_plain = start;
  int lines_drawn = 0;
  while (!interrupted()) {
    const double elapsed = std::chrono::duration<double>(clock::now() - start).count();
    if (seconds > 0 && elapsed >= seconds) break;
    std::string body;
    {
      std::lock_guard lock(st.mutex);
      body = data_lines(st, c.options().pub_endpoint);
    }
    if (tty) {
      for (int i = 0; i < lines_drawn; ++i) std::fputs("\033[1A\033[2K", stdout);
      const std::string table = header + body;
      std::fputs(table.c_str(), stdout);
      lines_drawn = static_cast<int>(std::count(table.begin(), table.end(), '\n'));
      std::fflush(stdout);
    } else if (clock::now() >= next_plain) {
      // Not a terminal: the whole block once a second (the header once).
      if (next_plain == start) std::fputs(header, stdout);
      std::fputs(body.c_str(), stdout);
      std::fflush(stdout);
      next_plain += std::chrono::seconds(1);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  c.unsubscribe();
  if (st.received == 0 && !st.objects) {
    std::fprintf(
        stderr,
        "stereoflowctl: watch-objects: no objects messages received from %s (is service.pipeline "
        "depth_flow or both?)\n",
        c.options().pub_endpoint.c_str());
    return kExitFailed;
  }
  return kExitOk;
}

}  // namespace stereoflow::ctl

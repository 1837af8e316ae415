// Example pouring planner: restricts the daemon to a cone above the receiver, subscribes to
// the flow summaries and prints where the flow is relative to the receiver's opening (the
// quantity a pouring controller closes its loop on, paper Fig. 4).
//
//   planner [--pub ENDPOINT] [--control ENDPOINT] [--target x,y,z] [--seconds N]
//
// Build against an installed stereoflow with examples/CMakeLists.txt (find_package(stereoflow)).
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>

#include <stereoflow/client.hpp>

namespace {

bool parse_vec3(const char* s, stereoflow::client::Vec3& v) {
  return std::sscanf(s, "%lf,%lf,%lf", &v.x, &v.y, &v.z) == 3;
}

int usage(const char* argv0) {
  std::fprintf(stderr,
               "usage: %s [--pub ENDPOINT] [--control ENDPOINT] [--target x,y,z] [--seconds N]\n"
               "  --target   centre of the receiver opening, world frame, m (default 0,0,0.09)\n"
               "  --seconds  stop after N seconds (default 10)\n",
               argv0);
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  namespace sfc = stereoflow::client;
  stereoflow::ClientOptions options;
  sfc::Vec3 target{0.0, 0.0, 0.09};
  double seconds = 10;
  for (int i = 1; i < argc; ++i) {
    const bool has_value = i + 1 < argc;
    if (!std::strcmp(argv[i], "--pub") && has_value) {
      options.pub_endpoint = argv[++i];
    } else if (!std::strcmp(argv[i], "--control") && has_value) {
      options.control_endpoint = argv[++i];
    } else if (!std::strcmp(argv[i], "--target") && has_value) {
      if (!parse_vec3(argv[++i], target)) return usage(argv[0]);
    } else if (!std::strcmp(argv[i], "--seconds") && has_value) {
      seconds = std::atof(argv[++i]);
    } else {
      return usage(argv[0]);
    }
  }

  stereoflow::Client client(options);

  // The flow enters the receiver from above: an upright cone whose apex is the opening's
  // centre keeps the stream and drops the source container and everything beside the cup.
  sfc::Roi roi;
  roi.cones.push_back({target, {0, 0, 1}, 30.0, 0.25, std::nullopt});
  const auto version = client.set_roi(roi);
  if (!version) {
    std::fprintf(stderr, "planner: set_roi failed: %s\n", version.error().to_string().c_str());
    return 1;
  }
  std::printf("planner: ROI version %llu set; target %.3f %.3f %.3f\n",
              static_cast<unsigned long long>(version.value()), target.x, target.y, target.z);

  std::atomic<unsigned long long> updates{0};
  sfc::Subscription subscription;
  // Runs on the client's subscriber thread, one summary at a time.
  subscription.on_summary = [&](const sfc::SummaryMessage& m) {
    ++updates;
    const auto seq = static_cast<unsigned long long>(m.header.sequence);
    if (m.header.roi_version < version.value()) return;  // processed before our ROI applied
    if (!m.summary.flow || m.summary.n_points_avg == 0) {
      std::printf("%8llu  no flow\n", seq);
      return;
    }
    const auto& a = m.summary.avg;
    std::printf("%8llu  flow  dx %+.4f  dy %+.4f  dz %+.4f m  (%u points)\n", seq, a.x - target.x,
                a.y - target.y, a.z - target.z, m.summary.n_points);
    std::fflush(stdout);
  };
  const auto sub = client.subscribe(subscription);
  if (!sub) {
    std::fprintf(stderr, "planner: subscribe failed: %s\n", sub.error().to_string().c_str());
    return 1;
  }
  std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
  client.unsubscribe();
  std::printf("planner: %llu updates received\n", updates.load());
  return updates.load() > 0 ? 0 : 1;
}

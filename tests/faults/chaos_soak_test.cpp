// The chaos soak (STEREOFLOW_EXTENDED=1, `scripts/test.sh --extended`; skipped otherwise): the
// real stereoflowd for 10 minutes (STEREOFLOW_CHAOS_SECONDS to change it) while a subscriber
// connects and never reads, and in every 30 s cycle four clients rest for 10 s and then send
// random valid and invalid requests as fast as they are answered for 20 s, the configuration
// reloaded at the start of each attack, alternately from a good and a broken file. It asserts
// that the daemon never dies and exits cleanly, answers every request (valid ones without an
// error, invalid ones with one), keeps its memory flat (malloc's bytes in use and held,
// Status.heap_*_kb, from a tenth of the run to its end; RSS is printed: docs/testing.md says why
// it is not the measure) and holds its publish rate: the updates a healthy subscriber receives
// per frame the left camera delivered, during each attack at least 80 % of that share in the
// quiet 10 s before and after it (the lower of the two). Per camera frame, because the machine
// running the soak decides how many frames the synthetic cameras render (and the clients share
// its cores); against the quiet phases, because a loaded machine makes the pipeline drop some
// of them whether or not it is attacked.
#include <signal.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <mutex>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <zmq.hpp>

#include "daemon/service/control_handler.hpp"
#include "service/daemon_harness.hpp"

namespace stereoflow {
namespace {

using namespace std::chrono_literals;
using testing::ControlClient;
using testing::Daemon;
using testing::Subscriber;
using testing::wait_for;

bool extended() {
  const char* e = std::getenv("STEREOFLOW_EXTENDED");
  return e && std::string(e) == "1";
}

double soak_seconds() {
  const char* s = std::getenv("STEREOFLOW_CHAOS_SECONDS");
  return s ? std::max(30.0, std::atof(s)) : 600.0;
}

// Each cycle: the hostile clients rest, then attack (the reload comes as the attack starts).
constexpr double kCycleS = 30, kQuietS = 10;
bool quiet_at(double t) { return std::fmod(t, kCycleS) < kQuietS; }

/// One random request and whether it is valid (the daemon must answer it without an error).
struct RandomRequest {
  std::string bytes;
  bool valid = false;
  bool multipart = false;  // sent as two frames: always refused
};

RandomRequest random_request(std::mt19937_64& rng) {
  RandomRequest out;
  v1::Request req;
  req.set_request_id(rng());
  const auto set_param = [&](const char* name, double value) {
    v1::ParamValue* p = req.mutable_set_params()->add_params();
    p->set_name(name);
    p->set_value(value);
  };
  switch (rng() % 12) {
    case 0:
      req.mutable_get_status();
      out.valid = true;
      break;
    case 1:
      req.mutable_get_latest_flow();
      out.valid = true;
      break;
    case 2:
      req.mutable_get_config();
      out.valid = true;
      break;
    case 3:
      set_param("pipeline.stereo.row_step", 1 + static_cast<double>(rng() % 4));
      out.valid = true;
      break;
    case 4:
      set_param("pipeline.stereo.row_step", 1e9);
      break;  // out of range
    case 5:
      set_param("no.such.parameter", 1);
      break;  // unknown
    case 6:
      set_param("pipeline.stereo.row_step", std::numeric_limits<double>::quiet_NaN());
      break;
    case 7:
      break;   // no kind at all
    case 8: {  // random bytes
      out.bytes.resize(1 + rng() % 512);
      for (char& c : out.bytes) c = static_cast<char>(rng());
      // Random bytes may happen to parse as a valid request: make sure they do not.
      out.bytes[0] = '\xff';
      return out;
    }
    case 9: {  // a valid request cut short
      v1::Request v;
      v.mutable_get_config();
      v.set_request_id(rng() | 1);
      out.bytes = v.SerializeAsString();
      out.bytes.resize(out.bytes.size() - 1);
      return out;
    }
    case 10:
      out.bytes.assign(ControlHandler::kMaxRequestBytes + 1, 'x');
      return out;  // over the size limit
    default:
      req.mutable_get_status();
      out.bytes = req.SerializeAsString();
      out.multipart = true;
      return out;
  }
  out.bytes = req.SerializeAsString();
  return out;
}

TEST(ChaosSoak, TenMinutesOfHostileClientsAStalledSubscriberAndReloads) {
  if (!extended())
    GTEST_SKIP() << "the chaos soak runs with STEREOFLOW_EXTENDED=1 (scripts/test.sh --extended)";
  const double seconds = soak_seconds();
  Daemon d("", "chaos");
  ASSERT_TRUE(d.wait_ready()) << d.log();
  std::string good;
  {
    std::ifstream f(d.config_path());
    good.assign(std::istreambuf_iterator<char>(f), {});
  }

  std::atomic<bool> done{false};
  // A subscriber that connects and never reads (its queue fills; the daemon drops for it).
  Subscriber stalled(d.ctx(), d.pub_endpoint(), "", 10);
  // A healthy one counting the flow updates.
  std::atomic<uint64_t> received{0};
  std::thread counter([&] {
    Subscriber sub(d.ctx(), d.pub_endpoint(), "flow", 100000);
    std::string topic, payload;
    while (!done.load()) {
      if (sub.next(topic, payload, 200ms) && topic == "flow") received.fetch_add(1);
    }
  });
  // Four hostile clients, attacking while `attack` is set.
  std::mutex attack_mu;
  std::condition_variable attack_cv;
  bool attack = false;
  const auto set_attack = [&](bool on) {
    {
      std::lock_guard lock(attack_mu);
      attack = on;
    }
    attack_cv.notify_all();
  };
  std::atomic<uint64_t> requests{0}, unanswered{0}, wrong{0};
  std::vector<std::thread> clients;
  for (int c = 0; c < 4; ++c) {
    clients.emplace_back([&, c] {
      std::mt19937_64 rng(1000 + c);
      zmq::context_t ctx(1);
      ControlClient client(ctx, d.control_endpoint());
      zmq::socket_t raw(ctx, zmq::socket_type::dealer);
      raw.set(zmq::sockopt::linger, 0);
      raw.set(zmq::sockopt::rcvtimeo, 5000);
      raw.connect(d.control_endpoint());
      while (true) {
        {
          std::unique_lock lock(attack_mu);
          attack_cv.wait(lock, [&] { return attack || done.load(); });
        }
        if (done.load()) break;
        const RandomRequest rr = random_request(rng);
        requests.fetch_add(1);
        v1::Reply reply;
        if (rr.multipart) {
          raw.send(zmq::buffer(rr.bytes), zmq::send_flags::sndmore);
          raw.send(zmq::buffer(rr.bytes), zmq::send_flags::none);
          zmq::message_t m;
          if (!raw.recv(m) || !reply.ParseFromArray(m.data(), static_cast<int>(m.size()))) {
            unanswered.fetch_add(1);
            continue;
          }
        } else if (!client.request_bytes(rr.bytes, reply, 5000ms)) {
          unanswered.fetch_add(1);
          continue;
        }
        if (reply.has_error() == rr.valid) {
          if (wrong.fetch_add(1) < 5)
            std::printf("unexpected reply (valid request: %d): %s\n", rr.valid,
                        reply.DebugString().c_str());
        }
      }
    });
  }

  // The main thread: liveness, the phases and reloads, memory and the publish rate per phase.
  const auto t0 = std::chrono::steady_clock::now();
  const auto elapsed = [&] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  };
  int64_t rss_first = -1, rss_tenth = -1, rss_last = -1;
  int64_t held_tenth = -1, held_last = -1;
  // The smallest heap in use over the second tenth of the run and over its last tenth: the
  // messages queued for a subscriber that lags for a moment come and go, a leak stays.
  int64_t in_use_early = INT64_MAX, in_use_late = INT64_MAX;
  // Updates/s of each quiet phase and of each attack, and the updates received per left camera
  // frame; attack k lies between quiet k and k + 1.
  std::vector<double> quiet_rates, attack_rates, quiet_shares, attack_shares;
  uint64_t left_frames = 0, phase_start_frames = 0;
  uint64_t phase_start_count = received.load();
  double phase_start_s = 0;
  bool quiet = true;
  int reloads = 0;
  bool alive = true;
  while (true) {
    std::this_thread::sleep_for(1s);  // the soak's pace (what it waits for is its own length)
    if (!(alive = d.alive())) break;
    const double t = elapsed();
    v1::Reply r;
    v1::Request status;
    status.mutable_get_status();
    if (d.request(status, r, 5000ms)) {
      const int64_t rss = r.status().rss_kb();
      if (rss_first < 0) rss_first = rss;
      if (rss_tenth < 0 && t >= seconds / 10) rss_tenth = rss;
      rss_last = rss;
      const int64_t held = r.status().heap_held_kb(), in_use = r.status().heap_in_use_kb();
      if (held_tenth < 0 && t >= seconds / 10) held_tenth = held;
      held_last = held;
      if (t >= seconds / 10 && t < seconds / 5) in_use_early = std::min(in_use_early, in_use);
      if (t >= seconds * 0.9) in_use_late = std::min(in_use_late, in_use);
      for (const v1::CameraStatus& c : r.status().cameras())
        if (c.side() == "left") left_frames = c.frames();
    }
    if (quiet_at(t) != quiet) {
      const uint64_t n = received.load();
      (quiet ? quiet_rates : attack_rates)
          .push_back(static_cast<double>(n - phase_start_count) / (t - phase_start_s));
      (quiet ? quiet_shares : attack_shares)
          .push_back(static_cast<double>(n - phase_start_count) /
                     static_cast<double>(std::max<uint64_t>(left_frames - phase_start_frames, 1)));
      phase_start_frames = left_frames;
      phase_start_count = n;
      phase_start_s = t;
      // The end: the run's length has passed and the last attack has its quiet phase after it.
      if (quiet && t >= seconds) break;
      quiet = !quiet;
      set_attack(!quiet);
      if (quiet) continue;
      // The attack starts with a reload: good and broken files in turn; the daemon says which
      // it got.
      const bool broken = reloads % 2 == 1;
      std::ofstream(d.config_path()) << good << (broken ? "service: [unclosed\n" : "");
      d.signal(SIGHUP);
      ++reloads;
      EXPECT_TRUE(
          wait_for([&] { return !d.alive() || d.status().reload_error().empty() != broken; }, 10s))
          << "reload " << reloads;
    }
  }
  done = true;
  set_attack(false);
  for (auto& c : clients) c.join();
  counter.join();
  ASSERT_TRUE(alive) << "the daemon died after " << elapsed() << " s:\n" << d.log();
  const v1::Status end = d.status();

  // Each attack against the lower of its two quiet neighbours.
  double worst_ratio = std::numeric_limits<double>::infinity();
  size_t worst_attack = 0;
  for (size_t k = 0; k < attack_shares.size() && k + 1 < quiet_shares.size(); ++k) {
    const double ratio = attack_shares[k] / std::min(quiet_shares[k], quiet_shares[k + 1]);
    if (ratio < worst_ratio) {
      worst_ratio = ratio;
      worst_attack = k;
    }
  }
  const int64_t growth = rss_last - rss_tenth;
  std::printf(
      "chaos soak: %.0f s, %llu requests (%llu unanswered, %llu wrong), %d reloads, %llu updates "
      "received\n",
      elapsed(), static_cast<unsigned long long>(requests.load()),
      static_cast<unsigned long long>(unanswered.load()),
      static_cast<unsigned long long>(wrong.load()), reloads,
      static_cast<unsigned long long>(received.load()));
  std::printf("  publish rate (updates/s), quiet | attack:");
  for (size_t k = 0; k < quiet_rates.size(); ++k) {
    std::printf(" %.1f", quiet_rates[k]);
    if (k < attack_rates.size()) std::printf(" | %.1f |", attack_rates[k]);
  }
  std::printf("\n  updates per left camera frame, quiet | attack:");
  for (size_t k = 0; k < quiet_shares.size(); ++k) {
    std::printf(" %.3f", quiet_shares[k]);
    if (k < attack_shares.size()) std::printf(" | %.3f |", attack_shares[k]);
  }
  std::printf("\n  worst attack %zu: %.3f of the lower quiet neighbour's share (%zu attacks)\n",
              worst_attack, worst_ratio, attack_shares.size());
  std::printf(
      "  daemon: %llu pairs, publish drops %llu, control requests %llu (errors %llu), cpu %.1f "
      "%%\n",
      static_cast<unsigned long long>(end.pairs()),
      static_cast<unsigned long long>(end.publish_drops()),
      static_cast<unsigned long long>(end.control_requests()),
      static_cast<unsigned long long>(end.control_errors()), end.cpu_percent());
  std::printf("  RSS %lld kB at start, %lld kB after a tenth, %lld kB at the end (%+lld kB)\n",
              static_cast<long long>(rss_first), static_cast<long long>(rss_tenth),
              static_cast<long long>(rss_last), static_cast<long long>(growth));
  std::printf(
      "  heap in use (least of a tenth) %lld kB in the second tenth, %lld kB in the last (%+lld "
      "kB); "
      "held %lld kB after a tenth, %lld kB at the end (%+lld kB)\n",
      static_cast<long long>(in_use_early), static_cast<long long>(in_use_late),
      static_cast<long long>(in_use_late - in_use_early), static_cast<long long>(held_tenth),
      static_cast<long long>(held_last), static_cast<long long>(held_last - held_tenth));
  EXPECT_EQ(unanswered.load(), 0u);
  EXPECT_EQ(wrong.load(), 0u);
  ASSERT_GE(attack_rates.size(), 1u);
  ASSERT_EQ(quiet_rates.size(), attack_rates.size() + 1);
  EXPECT_GE(worst_ratio, 0.8) << "the publish rate fell during attack " << worst_attack;
  EXPECT_GT(left_frames, 0u);
  for (double q : quiet_rates) EXPECT_GT(q, 0);
  // No leak: what malloc has handed out does not grow, and it takes no more memory from the
  // kernel (2 MB or 2 %, the bar RSS had). RSS is not asserted: it grows in steps while both
  // stay put, as malloc touches pages it already holds (docs/benchmarks.md, "The chaos soak").
  ASSERT_GE(held_tenth, 0);
  ASSERT_LT(in_use_late, INT64_MAX);
  EXPECT_LE(in_use_late - in_use_early, 1024) << "malloc's bytes in use grew: a leak";
  EXPECT_LE(held_last - held_tenth, std::max<int64_t>(2048, held_tenth / 50))
      << "malloc took more memory";
  EXPECT_EQ(d.stop(), 0) << d.log();
}

}  // namespace
}  // namespace stereoflow

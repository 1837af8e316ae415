#include "daemon/service/service.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <mutex>
#include <thread>

#include <sys/resource.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include <zmq.hpp>

#include "daemon/capture/make_source.hpp"
#include "daemon/capture/source_config.hpp"
#include "daemon/capture/start_clock.hpp"
#include "daemon/capture/synthetic_source.hpp"
#include "daemon/core/input_error.hpp"
#include "daemon/core/opening_rim.hpp"
#include "daemon/io/calibration_io.hpp"
#include "daemon/io/tunables.hpp"
#include "daemon/service/camera_step.hpp"
#include "daemon/service/control_handler.hpp"
#include "daemon/service/curve_security.hpp"
#include "daemon/service/depth_flow_convert.hpp"
#include "daemon/service/fit_worker.hpp"
#include "daemon/service/foxglove_server.hpp"
#include "daemon/service/frame_queue.hpp"
#include "daemon/service/log.hpp"
#include "daemon/service/pair_queue.hpp"
#include "daemon/service/proto_convert.hpp"
#include "daemon/service/sd_notify.hpp"
#include "daemon/service/stats.hpp"
#include "daemon/sim/pouring_scene.hpp"
#include "stereoflow/v1/depth_flow.pb.h"
#include "stereoflow/v1/flow.pb.h"
#include "stereoflow/v1/status.pb.h"

namespace stereoflow {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

StereoCalibration rig_calibration(const DaemonConfig& config, const FrameSource* left,
                                  const FrameSource* right) {
  const CamerasConfig& c = config.cameras;
  if (!c.calibration.empty()) return load_calibration(c.calibration);
  if (c.left.kind == SourceKind::kReplay)
    return load_calibration(c.left.sequence_dir / "calib.yaml");
  if (c.right.kind == SourceKind::kReplay)
    return load_calibration(c.right.sequence_dir / "calib.yaml");
  // Synthetic: the scene knows its rig exactly.
  for (const FrameSource* src : {left, right}) {
    if (const auto* syn = dynamic_cast<const SyntheticSource*>(src)) return syn->calibration();
  }
  return synthetic_calibration(c.left.kind == SourceKind::kSynthetic ? c.left : c.right);
}

namespace {

constexpr int kSlots = 20;
constexpr int kControlRcvHwm = 16;  // messages the control socket queues per peer  // per camera; >
                                    // StereoPairer::kCapacity plus frames in flight
// A flow stage takes a streamed pose's falling direction when it turned by more than this.
constexpr double kFallingDirectionStepDeg = 1.0;

/// One flow image with what travels with it to the stereo thread.
struct FlowSlot {
  FlowImage image;
  cv::Mat rectified;  // the rectified frame, kept only while a snapshot is wanted
  bool has_rectified = false;
  int64_t arrival_ns = 0;
};

/// Health of one camera, written by its threads, read by the status.
struct CameraHealth {
  std::string name;
  std::atomic<int> state{static_cast<int>(SourceState::kStarting)};
  std::atomic<uint64_t> frames{0}, source_dropped{0}, flow_drops{0};
  std::atomic<int64_t> capture_heartbeat_ns{0}, flow_heartbeat_ns{0};
  uint64_t frames_at_last_status = 0;
  // Frames that are not what the calibration describes (capture thread writes, status reads).
  std::atomic<uint64_t> size_drops{0};
  std::atomic<bool> misconfigured{false};
  mutable std::mutex problem_mu;
  std::string problem;
  int64_t size_logged_ns = INT64_MIN;  // capture thread: the last such log line
  uint64_t size_drops_logged = 0;
  // Outages (capture thread writes, status reads): CLOCK_MONOTONIC ns; outage_since_ns is the
  // last frame before the current outage, 0 while streaming.
  std::atomic<uint64_t> outages{0}, corrupt{0};
  std::atomic<int64_t> last_frame_ns{0}, outage_since_ns{0}, outage_total_ns{0};
  std::atomic<bool> present{true};
  int64_t stall_ns = 1'000'000'000;  // the camera's stall timeout (fixed)
};

// At most one log line per camera in this period about frames of the wrong size.
constexpr int64_t kSizeLogPeriodNs = 10'000'000'000LL;

const char* state_name(SourceState s) {
  switch (s) {
    case SourceState::kStarting:
      return "starting";
    case SourceState::kStreaming:
      return "streaming";
    case SourceState::kDown:
      return "down";
    case SourceState::kEnded:
      return "ended";
  }
  return "starting";
}

// Capture time of a slot's frame. Source clocks that are not CLOCK_MONOTONIC (a replay with
// recorded timestamps) fall back to the arrival time.
int64_t capture_time(const FlowSlot& s) {
  const int64_t t = s.image.t_ns;
  return (t <= s.arrival_ns + 1'000'000 && t > s.arrival_ns - 5'000'000'000LL) ? t : s.arrival_ns;
}

bool send_message(zmq::socket_t& sock, const char* topic, const std::string& payload) {
  // Non-blocking: PUB never blocks anyway, but a future socket type must not stall the loop.
  const size_t tlen = std::char_traits<char>::length(topic);
  auto r1 = sock.send(zmq::const_buffer(topic, tlen),
                      zmq::send_flags::sndmore | zmq::send_flags::dontwait);
  if (!r1) return false;
  auto r2 = sock.send(zmq::const_buffer(payload.data(), payload.size()), zmq::send_flags::dontwait);
  return static_cast<bool>(r2);
}

// Status names of the depth-flow pipeline's stages (DepthFlowTimings, in its order).
constexpr const char* kDepthFlowStageNames[] = {"depth_flow.disparity",  "depth_flow.flow",
                                                "depth_flow.depth_flow", "depth_flow.ego_motion",
                                                "depth_flow.objects",    "depth_flow.avoidance"};
static_assert(std::size(kDepthFlowStageNames) == DepthFlowTimings::kStages);

void fill_latency(const char* name, const LatencySummary& s, v1::LatencyStat* out) {
  out->set_name(name);
  out->set_p50_ms(s.p50_ms);
  out->set_p99_ms(s.p99_ms);
  out->set_max_ms(s.max_ms);
  out->set_count(s.count);
}

void mat_to_image(const cv::Mat& m, v1::Image* out) {
  out->set_width(static_cast<uint32_t>(m.cols));
  out->set_height(static_cast<uint32_t>(m.rows));
  out->set_encoding("mono8");
  std::string* d = out->mutable_data();
  d->resize(static_cast<size_t>(m.cols) * static_cast<size_t>(m.rows));
  for (int r = 0; r < m.rows; ++r)
    std::copy(m.ptr<char>(r), m.ptr<char>(r) + m.cols, d->data() + static_cast<size_t>(r) * m.cols);
}

}  // namespace

struct Service::Impl {
  Impl(const DaemonConfig& cfg, ServiceState& st, SystemdNotifier* n)
      : config(cfg),
        state(st),
        notifier(n),
        ctx(1),
        pub(ctx, zmq::socket_type::pub),
        router(ctx, zmq::socket_type::router),
        handler(st),
        pouring(runs_pouring(cfg.service.pipeline)),
        depth(runs_depth_flow(cfg.service.pipeline)),
        df_queue(static_cast<size_t>(cfg.depth_flow.queue_depth)) {
    for (int s = 0; s < 2; ++s) {
      queue[s] = std::make_unique<FrameQueue>(static_cast<size_t>(cfg.service.queue_depth));
      free_slots[s].reserve(kSlots);
      for (int i = kSlots - 1; i >= 0; --i) free_slots[s].push_back(i);
    }
    // Every slot's images up front: a slot first used when a backlog deepens would allocate
    // in the flow thread, and RSS crept up in steps of one flow image (600 kB at 640x480)
    // far into the 10-minute soak.
    const cv::Size size = st.rectifier().size();
    for (auto& side : slots) {
      for (FlowSlot& f : side) {
        f.image.flow.create(size, CV_8UC1);
        f.image.recent.create(size, CV_8UC1);
        if (pouring) f.image.gray.create(size, CV_8UC1);
        if (depth) f.rectified.create(size, CV_8UC1);
      }
    }
  }

  // ---------------------------------------------------------------- capture ---------------
  void capture_loop(int side) {
    FrameSource& src = *sources[side];
    CameraHealth& h = health[side];
    CapturedFrame frame;
    SourceState last = SourceState::kStarting;
    while (!stopping.load(std::memory_order_acquire)) {
      h.capture_heartbeat_ns.store(monotonic_now_ns(), std::memory_order_relaxed);
      const bool got = src.next(frame, 100ms);
      const SourceState st = src.state();
      h.state.store(static_cast<int>(st), std::memory_order_relaxed);
      h.source_dropped.store(src.dropped(), std::memory_order_relaxed);
      h.corrupt.store(src.corrupt_frames(), std::memory_order_relaxed);
      h.present.store(src.present(), std::memory_order_relaxed);
      if (st != last) {
        logf(st == SourceState::kDown ? LogLevel::kWarning : LogLevel::kInfo, "camera %s (%s): %s",
             side == 0 ? "left" : "right", h.name.c_str(), state_name(st));
        if (last == SourceState::kStreaming) {
          // An outage starts at the last frame before it (a stall is noticed a timeout later).
          const int64_t since = h.last_frame_ns.load(std::memory_order_relaxed);
          h.outage_since_ns.store(since != 0 ? since : monotonic_now_ns(),
                                  std::memory_order_relaxed);
          h.outages.fetch_add(1, std::memory_order_relaxed);
        }
        last = st;
      }
      if (!got) {
        if (st == SourceState::kEnded) std::this_thread::sleep_for(50ms);
        continue;
      }
      const int64_t t_frame = monotonic_now_ns();
      if (const int64_t since = h.outage_since_ns.load(std::memory_order_relaxed); since != 0) {
        h.outage_total_ns.fetch_add(t_frame - since, std::memory_order_relaxed);
        h.outage_since_ns.store(0, std::memory_order_relaxed);
      }
      h.last_frame_ns.store(t_frame, std::memory_order_relaxed);
      h.frames.fetch_add(1, std::memory_order_relaxed);
      if (!fits_calibration(side, frame.gray)) continue;
      queue[side]->push(frame, monotonic_now_ns());
    }
  }

  // A frame the rectifier cannot take (another size or pixel type than the calibration's) is
  // dropped here, counted, and marks the camera misconfigured until a fitting frame comes.
  bool fits_calibration(int side, const cv::Mat& gray) {
    CameraHealth& h = health[side];
    const cv::Size want = state.rectifier().size();
    if (gray.type() == CV_8UC1 && gray.size() == want && gray.isContinuous()) {
      if (h.misconfigured.load(std::memory_order_relaxed)) {
        h.misconfigured.store(false, std::memory_order_relaxed);
        logf(LogLevel::kNotice, "camera %s (%s): frames match the calibration again",
             side == 0 ? "left" : "right", h.name.c_str());
      }
      return true;
    }
    const uint64_t n = h.size_drops.fetch_add(1, std::memory_order_relaxed) + 1;
    const bool was = h.misconfigured.exchange(true, std::memory_order_relaxed);
    const int64_t now = monotonic_now_ns();
    if (!was || now - h.size_logged_ns >= kSizeLogPeriodNs) {
      char what[160];
      std::snprintf(what, sizeof what,
                    "frames of %dx%d (type %d) but the calibration is for %dx%d mono8", gray.cols,
                    gray.rows, gray.type(), want.width, want.height);
      {
        std::lock_guard<std::mutex> lock(h.problem_mu);
        h.problem = what;
      }
      logf(LogLevel::kError,
           "camera %s (%s): %s: dropped (%llu so far, %llu since the last such line); "
           "set the camera's width/height to the calibration's or recalibrate",
           side == 0 ? "left" : "right", h.name.c_str(), what, static_cast<unsigned long long>(n),
           static_cast<unsigned long long>(n - h.size_drops_logged));
      h.size_logged_ns = now;
      h.size_drops_logged = n;
    }
    return false;
  }

  // ---------------------------------------------------------------- flow ------------------
  void flow_loop(int side) {
    const Side s = side == 0 ? Side::kLeft : Side::kRight;
    LiveParams p = state.params();
    uint64_t pv = state.params_version();
    int64_t max_skew_ns = p.pipeline.pairing.max_skew_ns;  // for the in-step take (camera_step.hpp)
    CameraFlowStage stage(state.rectifier_ptr(), s, p.pipeline.mask);
    CapturedFrame frame;
    FlowSlot spare;
    bool was_paused = false;
    bool restarted = false, params_changed = false, pose_changed = false;  // since the last frame
    uint64_t state_saved_for = 0;  // the recording this stage's state went to
    const auto stage_of = side == 0 ? ControlEntry::Stage::kLeft : ControlEntry::Stage::kRight;
    state.recorder().set_state_size(side, stage.state_bytes());
    CameraHealth& h = health[side];
    while (!stopping.load(std::memory_order_acquire)) {
      h.flow_heartbeat_ns.store(monotonic_now_ns(), std::memory_order_relaxed);
      int64_t arrival = 0;
      // In step with the other camera when both fall behind (camera_step.hpp).
      if (!step.take(side, *queue[side], frame, 100ms, max_skew_ns, &arrival)) continue;
      if (state.paused.load(std::memory_order_relaxed)) {
        was_paused = true;
        continue;
      }
      if (was_paused) {
        stage.reset();  // the temporal history has a hole
        was_paused = false;
        restarted = true;
      }
      if (pv != state.params_version()) {
        pv = state.params_version();
        p = state.params();
        stage.set_params(p.pipeline.mask);
        max_skew_ns = p.pipeline.pairing.max_skew_ns;
        state.recorder().set_state_size(side, stage.state_bytes());
        params_changed = true;
      }
      // A wrist camera: "down" in the image follows the streamed pose (the change cue's length
      // test and the hold's seeds measure along it), updated when it turned by over 1 degree.
      if (pouring && state.pose_streamed() &&
          stage.follow_camera_pose(state.pose_at(frame.t_ns), kFallingDirectionStepDeg))
        pose_changed = true;
      int slot = -1;
      {
        std::lock_guard<std::mutex> lock(mu);
        if (!free_slots[side].empty()) {
          slot = free_slots[side].back();
          free_slots[side].pop_back();
        }
      }
      FlowSlot& fs = slot >= 0 ? slots[side][slot] : spare;
      // Read once, before the frame: a recording that starts now gets this stage's state as it
      // is before its first recorded frame (one copy, once per recording), and then the frames.
      const uint64_t rec = state.recorder().recording();
      if (rec != 0 && pouring) {
        const bool first = rec != state_saved_for;
        if (first) {
          if (std::vector<uint8_t>* buf = state.recorder().state_buffer(side, rec)) {
            stage.save_state(*buf);  // into memory the recorder touched at its start
            state.recorder().state_ready(side, rec);
          }
        }
        // What the replay must do before this frame: restart this flow stage as it did after
        // a pause (the state saved above is already the restarted one), and use the
        // parameters it uses (at the recording's first frame: those in force).
        ControlEntry e;
        e.t_ns = frame.t_ns;
        e.stage = stage_of;
        if (restarted && !first) {
          e.kind = ControlEntry::Kind::kRestartFlow;
          state.recorder().add_control(e);
        }
        if (first || params_changed) {
          e.kind = ControlEntry::Kind::kSetParams;
          e.params = live_tunable_values(p);
          state.recorder().add_control(e);
        }
        if (first || pose_changed) {
          e.kind = ControlEntry::Kind::kSetCameraPose;
          e.T_world_camera = stage.camera_pose();
          state.recorder().add_control(e);
        }
      }
      state_saved_for = rec;
      restarted = params_changed = pose_changed = false;
      const int64_t t0 = monotonic_now_ns();
      try {
        if (pouring) {
          stage.process(frame.gray, frame.t_ns, static_cast<int64_t>(frame.sequence), fs.image);
        } else {
          // Depth flow alone needs the rectified frame only, not the flow detection.
          state.rectifier().rectify(s, frame.gray, fs.rectified);
          fs.image.t_ns = frame.t_ns;
          fs.image.sequence = static_cast<int64_t>(frame.sequence);
        }
      } catch (const InputError& e) {
        logf(LogLevel::kError, "flow %s: %s", side == 0 ? "left" : "right", e.what());
        if (slot >= 0) release_slot(side, slot);
        continue;
      }
      stage_ms[side].add(static_cast<double>(monotonic_now_ns() - t0) * 1e-6);
      fs.arrival_ns = arrival;
      // Recorded here, where every frame this camera's flow stage saw passes, in its order.
      if (rec != 0) state.recorder().add_frame(side, rec, frame.gray, frame.t_ns);
      // The depth-flow stage takes rectified pairs; otherwise they travel only for a snapshot.
      fs.has_rectified = depth || state.snapshot_wanted();
      if (fs.has_rectified && pouring) stage.rectified().copyTo(fs.rectified);
      if (slot < 0) {
        h.flow_drops.fetch_add(1, std::memory_order_relaxed);
        continue;
      }
      {
        std::lock_guard<std::mutex> lock(mu);
        events[(ev_head + ev_size) % events.size()] = {side, slot};
        ++ev_size;
      }
      cv.notify_one();
    }
  }

  void release_slot(int side, int slot) {
    std::lock_guard<std::mutex> lock(mu);
    free_slots[side].push_back(slot);
  }

  // ---------------------------------------------------------------- stereo ----------------
  void stereo_loop() {
    LiveParams p = state.params();
    uint64_t pv = state.params_version();
    StereoFlowStage stage(state.rectifier_ptr(), p.pipeline);
    StereoPairer pairer(p.pipeline.pairing);
    uint64_t roi_v = 0;
    Roi roi;
    uint64_t container_v = 0;
    std::shared_ptr<const SourceContainerModel> container;
    bool container_dirty_for_recording = false;
    std::array<int, kSlots> fifo[2];
    size_t fifo_head[2] = {0, 0}, fifo_size[2] = {0, 0};
    std::array<std::pair<int, int>, 2 * kSlots> local{};
    int64_t newest_t = INT64_MIN;
    const int64_t wait_ns = static_cast<int64_t>(config.service.pair_wait_ms * 1e6);
    int64_t next_status = monotonic_now_ns();  // a first status at once, so GetStatus has cameras
    int64_t last_status = monotonic_now_ns();
    uint64_t decided = 0;
    bool roi_dirty_for_recording = false, params_dirty_for_recording = false;
    bool ready_sent = false;
    int64_t last_watchdog = 0;
    uint64_t published_at_watchdog = 0;
    uint64_t published_at_status = 0;

    auto fifo_push = [&](int side, int slot) {
      fifo[side][(fifo_head[side] + fifo_size[side]) % kSlots] = slot;
      ++fifo_size[side];
    };
    auto fifo_pop = [&](int side) {
      const int s = fifo[side][fifo_head[side]];
      fifo_head[side] = (fifo_head[side] + 1) % kSlots;
      --fifo_size[side];
      return s;
    };

    while (!stopping.load(std::memory_order_acquire)) {
      size_t n = 0;
      {
        std::unique_lock<std::mutex> lock(mu);
        cv.wait_for(lock, 20ms, [&] { return ev_size > 0 || stopping.load(); });
        while (ev_size > 0) {
          local[n++] = events[ev_head];
          ev_head = (ev_head + 1) % events.size();
          --ev_size;
        }
      }
      for (size_t i = 0; i < n; ++i) {
        const auto [side, slot] = local[i];
        const FlowImage& img = slots[side][slot].image;
        const StereoPairer::Entry e{img.t_ns, slot};
        if (side == 0)
          pairer.push_left(e);
        else
          pairer.push_right(e);
        fifo_push(side, slot);
        newest_t = std::max(newest_t, img.t_ns);
        state.note_capture_time(img.t_ns);
      }
      // A right camera that is down must not hold the left frames forever.
      if (newest_t != INT64_MIN) pairer.expire(newest_t, wait_ns);
      // The right ring must never run dry while the pairer keeps old right frames for a left
      // camera that is down: give back what it no longer holds.
      if (pairer.oldest_right_in_use() < 0) {
        while (fifo_size[1] > 0) release_slot(1, fifo_pop(1));
      } else {
        while (fifo_size[1] > 0 && fifo[1][fifo_head[1]] != pairer.oldest_right_in_use())
          release_slot(1, fifo_pop(1));
      }

      StereoPairer::Pair pair;
      while (pairer.pop(pair)) {
        // Left frames the pairer dropped (its queue was full) come before this one.
        while (fifo_size[0] > 0 && fifo[0][fifo_head[0]] != pair.left.handle) {
          release_slot(0, fifo_pop(0));
          health[0].flow_drops.fetch_add(1, std::memory_order_relaxed);
        }
        if (pv != state.params_version()) {
          pv = state.params_version();
          p = state.params();
          stage.set_params(p.pipeline);
          params_dirty_for_recording = true;
        }
        if (state.roi_if_changed(roi_v, roi)) {
          stage.set_roi(roi);
          roi_v = roi.version;
          roi_dirty_for_recording = true;
        }
        if (state.source_container_if_changed(container_v, container, container_v)) {
          if (container)
            stage.set_source_container(*container);
          else
            stage.clear_source_container();
          container_dirty_for_recording = true;
        }
        FlowSlot& L = slots[0][pair.left.handle];
        FlowSlot* R = pair.paired() ? &slots[1][pair.right.handle] : nullptr;
        const int decim = std::max(1, p.pipeline.stereo_decimation);
        const bool run = (decided++ % static_cast<uint64_t>(decim)) == 0;

        // Read once: the recording gets the pose this pair is processed with (a sample that
        // arrives in between may change the interpolation at this time).
        const cv::Matx44d T = state.pose_at(L.image.t_ns);
        const cv::Matx44d T_container = state.container_pose_at(L.image.t_ns);
        stage.set_container_pose(T_container);
        const bool recording_starts =
            record(pair, L, roi, roi_dirty_for_recording, p, params_dirty_for_recording, T);
        record_container(L, container.get(), container_dirty_for_recording, T_container,
                         recording_starts);
        const bool paused = state.paused.load();
        if (pouring) {
          if (run && !paused) {
            process_and_publish(stage, pair, L, R, T);
          } else {
            pairs_skipped.fetch_add(1, std::memory_order_relaxed);
          }
        }
        // The depth-flow thread gets a copy of the pair and never holds a slot, so it cannot
        // stall this loop; its queue drops the oldest pair when it falls behind.
        if (depth && R && !paused && L.has_rectified && R->has_rectified) {
          RectifiedPair meta;
          meta.t_left_ns = L.image.t_ns;
          meta.t_right_ns = R->image.t_ns;
          meta.left_sequence = static_cast<uint64_t>(L.image.sequence);
          meta.right_sequence = static_cast<uint64_t>(R->image.sequence);
          meta.capture_ns = std::max(capture_time(L), capture_time(*R));
          df_queue.push(L.rectified, R->rectified, meta);
          // Without the pouring pipeline the Foxglove cameras get the rectified pair here.
          if (foxglove && !pouring)
            foxglove->offer_images(L.rectified, R->rectified, cv::Mat(), cv::Mat(), L.image.t_ns,
                                   R->image.t_ns, T);
        }
        if (fifo_size[0] > 0 && fifo[0][fifo_head[0]] == pair.left.handle)
          release_slot(0, fifo_pop(0));
        if (pairer.oldest_right_in_use() < 0) {
          while (fifo_size[1] > 0) release_slot(1, fifo_pop(1));
        } else {
          while (fifo_size[1] > 0 && fifo[1][fifo_head[1]] != pairer.oldest_right_in_use())
            release_slot(1, fifo_pop(1));
        }
      }

      const int64_t now = monotonic_now_ns();
      if (!ready_sent && progress() > 0) {
        ready_sent = true;
        log_line(LogLevel::kNotice, "first stereo update published: ready");
        if (notifier) notifier->ready();
      }
      if (now >= next_status) {
        publish_status(now, last_status, published_at_status);
        last_status = now;
        published_at_status = published.load(std::memory_order_relaxed);
        // Read here, not into `p`: that is what the stage uses, and a recording records it.
        next_status = now + static_cast<int64_t>(state.params().status_period_s * 1e9);
      }
      if (notifier && notifier->watchdog_interval().count() > 0) {
        const int64_t interval_ns = notifier->watchdog_interval().count() * 1000;
        if (now - last_watchdog >= interval_ns / 2 && healthy(now, published_at_watchdog)) {
          notifier->watchdog();
          last_watchdog = now;
          published_at_watchdog = progress();
        }
      }
    }
  }

  // Watchdog rule: every worker thread has looped recently, and frames progress (pairs are
  // published) unless there is nothing to process (paused, or no camera streaming).
  bool healthy(int64_t now, uint64_t published_before) const {
    if (state.threads().any_failed()) return false;
    bool any_streaming = false;
    for (const CameraHealth& h : health) {
      if (now - h.capture_heartbeat_ns.load() > 2'000'000'000LL) return false;
      if (now - h.flow_heartbeat_ns.load() > 2'000'000'000LL) return false;
      any_streaming = any_streaming || h.state.load() == static_cast<int>(SourceState::kStreaming);
    }
    if (depth && now - df_heartbeat_ns.load() > 5'000'000'000LL) return false;
    if (state.paused.load() || !any_streaming) return true;
    return progress() > published_before;
  }

  // Updates published by either pipeline.
  uint64_t progress() const { return published.load() + df_published.load(); }

  // The control entries of a recording: what the replay must apply to reproduce this run.
  // Returns whether this frame starts the recording.
  bool record(const StereoPairer::Pair& pair, const FlowSlot& L, const Roi& roi, bool& roi_dirty,
              const LiveParams& params, bool& params_dirty, const cv::Matx44d& T) {
    Recorder& rec = state.recorder();
    if (!rec.active()) {
      params_dirty = false;
      return false;
    }
    const int64_t t = L.image.t_ns;
    // How this left frame was paired: the replay pairs as the live run did, whatever the
    // arrival times were (the pairer's expiry depends on them).
    rec.add_pair({t, pair.paired() ? pair.right.t_ns : StereoPairer::kUnpaired});
    bool initial = false;
    if (rec.take_started())
      initial = roi_dirty = params_dirty = true;  // the replay starts from the state in force
    if (roi_dirty) {
      // The ROI in force, also when it is the configuration's after a ClearRoi (a SIGHUP may
      // have changed that since the recording's config.yaml was written).
      ControlEntry e;
      e.t_ns = initial ? 0 : t;  // initial: from the first recorded frame of either camera on
      e.kind = ControlEntry::Kind::kSetRoi;
      e.roi = roi;
      rec.add_control(e);
      roi_dirty = false;
    }
    if (params_dirty) {
      ControlEntry e;
      e.t_ns = initial ? 0 : t;
      e.kind = ControlEntry::Kind::kSetParams;
      e.stage = ControlEntry::Stage::kStereo;
      e.params = live_tunable_values(params);
      rec.add_control(e);
      params_dirty = false;
    }
    if (state.pose_streamed()) {
      // The pose this frame used, at its own time: a replay interpolating between such samples
      // gives every frame exactly the live pose.
      ControlEntry e;
      e.t_ns = t;
      e.kind = ControlEntry::Kind::kSetCameraPose;
      e.stage =
          ControlEntry::Stage::kStereo;  // the flow stages record their own (falling direction)
      e.T_world_camera = T;
      rec.add_control(e);
    }
    return initial;
  }

  // The container in force (when it changed, and at a recording's start) and the container
  // pose each frame used, as the camera pose's samples.
  void record_container(const FlowSlot& L, const SourceContainerModel* container, bool& dirty,
                        const cv::Matx44d& T, bool initial) {
    Recorder& rec = state.recorder();
    if (!rec.active()) return;
    if (initial) dirty = container != nullptr;  // a replay starts without a container
    const int64_t t = L.image.t_ns;
    if (dirty) {
      ControlEntry e;
      e.t_ns = initial ? 0 : t;
      e.kind = container ? ControlEntry::Kind::kSetSourceContainer
                         : ControlEntry::Kind::kClearSourceContainer;
      if (container) e.container = *container;
      rec.add_control(e);
      dirty = false;
    }
    if (state.container_pose_streamed()) {
      ControlEntry e;
      e.t_ns = t;
      e.kind = ControlEntry::Kind::kSetContainerPose;
      e.T_world_container = T;
      rec.add_control(e);
    }
  }

  void process_and_publish(StereoFlowStage& stage, const StereoPairer::Pair& pair,
                           const FlowSlot& L, const FlowSlot* R, const cv::Matx44d& T) {
    // The stream model predicts the landing on the fitted opening's rim plane when there is one.
    const std::shared_ptr<const ServiceState::Opening> opening = state.opening();
    if (opening)
      stage.set_landing_plane(opening_plane(opening->fit));
    else
      stage.clear_landing_plane();
    const int64_t t0 = monotonic_now_ns();
    try {
      if (R)
        stage.process(L.image, R->image, T, result);
      else
        stage.process_unpaired(L.image, T, result);
    } catch (const InputError& e) {
      logf(LogLevel::kError, "stereo: %s", e.what());
      return;
    }
    const int64_t t1 = monotonic_now_ns();
    stereo_ms.add(static_cast<double>(t1 - t0) * 1e-6);
    if (R) skew_ms.add(std::abs(static_cast<double>(pair.skew_ns)) * 1e-6);

    v1::Header* hdr = frame_msg.mutable_header();
    hdr->set_sequence(published.fetch_add(1, std::memory_order_relaxed) + 1);
    hdr->set_t_left_ns(result.t_left_ns);
    hdr->set_t_right_ns(R ? result.t_right_ns : 0);
    hdr->set_frame_id("world");
    hdr->set_camera_id(config.service.camera_id);
    hdr->set_roi_version(result.roi_version);
    hdr->set_left_sequence(static_cast<uint64_t>(result.left_sequence));
    hdr->set_right_sequence(R ? static_cast<uint64_t>(result.right_sequence) : 0);
    hdr->set_params_version(state.params_version());
    hdr->set_paired(R != nullptr);
    summary_to_proto(result.summary, *frame_msg.mutable_summary());
    opening_to_summary(result.summary, *frame_msg.mutable_summary());
    v1::FlowDynamics* dyn = frame_msg.mutable_summary()->mutable_flow_dynamics();
    dynamics_to_proto(result.dynamics, *dyn);
    if (result.dynamics.fit.landing_valid) {
      dyn->set_landing_plane(opening ? "opening" : "height");
      if (opening)
        dyn->set_landing_inside_opening(
            relate_to_opening(opening->shape, opening->fit, result.dynamics.fit.landing_point)
                .inside);
    }
    if (config.api.publish_points) {
      points_to_proto(result.points, *frame_msg.mutable_points());
    } else {
      frame_msg.mutable_points()->clear_data();
      frame_msg.mutable_points()->set_count(0);
    }
    const int64_t t_done = monotonic_now_ns();
    hdr->set_t_done_ns(t_done);
    frame_msg.SerializeToString(&frame_buf);
    if (!publish("flow", frame_buf)) publish_drops.fetch_add(1, std::memory_order_relaxed);
    *summary_msg.mutable_header() = *hdr;
    *summary_msg.mutable_summary() = frame_msg.summary();
    summary_msg.SerializeToString(&summary_buf);
    if (!publish("flow.summary", summary_buf))
      publish_drops.fetch_add(1, std::memory_order_relaxed);
    state.set_latest_flow(frame_buf);
    // Capture -> publish, from the later frame of the pair.
    int64_t t_cap = capture_time(L);
    if (R) t_cap = std::max(t_cap, capture_time(*R));
    latency_ms.add(static_cast<double>(t_done - t_cap) * 1e-6);
    // The Foxglove camera channels take a copy when one is due (after publishing: never in the
    // latency).
    if (foxglove && R)
      foxglove->offer_images(L.image.gray, R->image.gray, L.image.flow, R->image.flow, L.image.t_ns,
                             R->image.t_ns, T);

    if (R && state.snapshot_wanted() && L.has_rectified && R->has_rectified)
      deliver_snapshot(stage, L, *R, T);
  }

  // PUB is used by the stereo and the depth-flow thread: one at a time (ZeroMQ sockets are
  // not thread-safe). Sends never block, so the lock is held for microseconds.
  bool publish(const char* topic, const std::string& payload) {
    std::lock_guard<std::mutex> lock(pub_mu);
    return send_message(pub, topic, payload);
  }

  // ---------------------------------------------------------------- depth flow ------------
  void depth_flow_loop() {
    // Lower priority than capture, flow and stereo (Linux: nice is per thread).
    if (config.depth_flow.thread_nice > 0 &&
        setpriority(PRIO_PROCESS, static_cast<id_t>(gettid()), config.depth_flow.thread_nice) != 0)
      logf(LogLevel::kWarning, "depth flow: cannot lower the thread's priority: %s",
           std::strerror(errno));
    Odometry odometry(4096);
    std::vector<OdometryInput> incoming;
    incoming.reserve(ServiceState::kMaxPendingOdometry);
    auto take_odometry = [&] {
      state.take_odometry(incoming);
      for (const OdometryInput& o : incoming) {
        try {
          if (o.is_pose)
            odometry.add_pose(o.t_ns, o.T_odom_base);
          else
            odometry.add_twist(o.t_ns, o.v_mps, o.omega_radps);
        } catch (const InputError& e) {  // validated on arrival; kept for safety
          logf(LogLevel::kWarning, "odometry: %s", e.what());
        }
      }
    };
    RectifiedPair pair;
    bool was_paused = false;
    while (!stopping.load(std::memory_order_acquire)) {
      df_heartbeat_ns.store(monotonic_now_ns(), std::memory_order_relaxed);
      take_odometry();
      if (state.paused.load()) was_paused = true;
      if (!df_queue.pop(pair, 100ms)) continue;
      if (state.paused.load()) continue;
      // Odometry::pose_at needs a sample at or after the frame's capture time. Samples taken
      // before the pop (up to its 100 ms wait ago) end before a fresh frame, and even the
      // newest one may be up to a stream period older: a pipeline that keeps up would then
      // never use streamed odometry. So take what came during the wait, and while the stream
      // is live wait a bounded time for the sample that covers this frame.
      take_odometry();
      wait_for_odometry(pair.t_left_ns, take_odometry);
      if (was_paused) {
        depth_flow->reset();  // the motion history has a hole
        was_paused = false;
      }
      const int64_t t0 = monotonic_now_ns();
      try {
        depth_flow->process(pair.left, pair.right, pair.t_left_ns,
                            odometry.empty() ? nullptr : &odometry, df_frame);
      } catch (const InputError& e) {
        logf(LogLevel::kError, "depth flow: %s", e.what());
        continue;
      }
      df_ms.add(static_cast<double>(monotonic_now_ns() - t0) * 1e-6);
      // Per stage (the pipeline's own clocks, no allocation); the stages after disparity only
      // run on frames with flow.
      for (int k = 0; k < DepthFlowTimings::kStages; ++k)
        if (k == DepthFlowTimings::kDisparity || df_frame.has_flow)
          df_stage_ms[k].add(df_frame.timings.wall_ms[k]);
      publish_depth_flow(pair, df_frame);
    }
  }

  // Waits (polling, at most kOdometryWaitNs after the capture) until the streamed odometry
  // reaches t_ns. Not when no stream is live: its newest sample is more than the wait older
  // than the frame (none yet, or stopped), and the ego-motion is estimated without delay.
  template <class Take>
  void wait_for_odometry(int64_t t_ns, Take&& take) {
    constexpr int64_t kOdometryWaitNs = 100'000'000;
    const int64_t last = state.odometry_last_t_ns();
    if (last == 0 || last >= t_ns || t_ns - last > kOdometryWaitNs) return;
    const int64_t deadline = t_ns + kOdometryWaitNs;
    while (state.odometry_last_t_ns() < t_ns && monotonic_now_ns() < deadline &&
           !stopping.load(std::memory_order_acquire))
      std::this_thread::sleep_for(2ms);
    take();
  }

  // The ego-motion's share of the status (EgoMotionStatus): counts of the period and the
  // refinement's corrections.
  void record_ego_motion(const RelativeFlow& r) {
    df_ego.updates.fetch_add(1);
    if (r.has_odometry) df_ego.odometry.fetch_add(1);
    if (r.estimated) df_ego.estimated.fetch_add(1);
    if (r.refined) {
      df_ego.refined.fetch_add(1);
      df_ego.correction_m.add(r.correction_m);
      df_ego.correction_deg.add(r.correction_deg);
    }
    df_ego.last_m.store(r.refined ? r.correction_m : 0.0);
    df_ego.last_deg.store(r.refined ? r.correction_deg : 0.0);
  }

  void fill_ego_motion(v1::EgoMotionStatus* e) {
    e->set_updates(df_ego.updates.exchange(0));
    e->set_odometry_updates(df_ego.odometry.exchange(0));
    e->set_refined_updates(df_ego.refined.exchange(0));
    e->set_estimated_updates(df_ego.estimated.exchange(0));
    const LatencySummary m = df_ego.correction_m.take(), deg = df_ego.correction_deg.take();
    e->set_correction_m_p50(m.p50_ms);
    e->set_correction_m_p99(m.p99_ms);
    e->set_correction_m_max(m.max_ms);
    e->set_correction_deg_p50(deg.p50_ms);
    e->set_correction_deg_p99(deg.p99_ms);
    e->set_correction_deg_max(deg.max_ms);
    e->set_last_correction_m(df_ego.last_m.load());
    e->set_last_correction_deg(df_ego.last_deg.load());
  }

  void publish_depth_flow(const RectifiedPair& pair, const DepthFlowFrame& f) {
    const int64_t t0 = monotonic_now_ns();
    const DepthFlowConfig& dc = config.depth_flow;
    v1::Header hdr;
    hdr.set_sequence(df_published.load() + 1);
    hdr.set_t_left_ns(pair.t_left_ns);
    hdr.set_t_right_ns(pair.t_right_ns);
    hdr.set_frame_id(kRectifiedLeftFrame);
    hdr.set_camera_id(config.service.camera_id);
    hdr.set_left_sequence(pair.left_sequence);
    hdr.set_right_sequence(pair.right_sequence);
    hdr.set_params_version(state.params_version());
    hdr.set_paired(true);
    depth_flow_to_proto(f, dc.grid_step_px, depth_flow->params().ego_motion.T_base_rect, true,
                        df_msg);
    objects_to_proto(f, objects_msg);
    avoidance_to_proto(f.avoidance, depth_flow->params().avoidance.robot_position_m, avoidance_msg);
    const int64_t t_done = monotonic_now_ns();
    hdr.set_t_done_ns(t_done);
    *df_msg.mutable_header() = hdr;
    *objects_msg.mutable_header() = hdr;
    *avoidance_msg.mutable_header() = hdr;
    df_msg.SerializeToString(&df_buf);
    objects_msg.SerializeToString(&objects_buf);
    avoidance_msg.SerializeToString(&avoidance_buf);
    uint64_t drops = 0;
    drops += !publish("depth_flow", df_buf);
    drops += !publish("objects", objects_buf);
    drops += !publish("avoidance", avoidance_buf);
    if (drops) df_publish_drops.fetch_add(drops);
    state.set_latest_depth_flow(df_buf, objects_buf, avoidance_buf);
    df_published.fetch_add(1);
    df_objects.store(static_cast<uint32_t>(f.objects.size()));
    df_ego_source.store(!f.has_flow || !f.relative.has_motion ? 0 : f.relative.estimated ? 2 : 1);
    if (f.has_flow) record_ego_motion(f.relative);
    const int64_t t1 = monotonic_now_ns();
    df_publish_ms.add(static_cast<double>(t1 - t0) * 1e-6);
    df_latency_ms.add(static_cast<double>(t1 - pair.capture_ns) * 1e-6);
    // With the pouring pipeline running, its stage delivers snapshots (the control handler adds
    // the latest depth-flow result); alone, this stage does, for this very pair.
    if (!pouring && state.snapshot_wanted()) {
      v1::SnapshotReply snap;
      mat_to_image(pair.left, snap.mutable_left());
      mat_to_image(pair.right, snap.mutable_right());
      *snap.mutable_depth_flow() = df_msg;
      *snap.mutable_objects() = objects_msg;
      const Rectifier& rect = state.rectifier();
      for (int i = 0; i < 12; ++i) snap.add_p1(rect.P1().val[i]);
      for (int i = 0; i < 12; ++i) snap.add_p2(rect.P2().val[i]);
      const cv::Matx44d T = state.pose_at(pair.t_left_ns);
      matx_to_proto(rect.T_camera_rectified().inv() * T.inv(), *snap.mutable_t_rectified_world());
      *snap.mutable_frame()->mutable_header() = hdr;
      state.deliver_snapshot(std::move(snap));
    }
  }

  // The average flow position relative to the fitted opening (paper Fig. 15, 18).
  void opening_to_summary(const FlowSummary& sum, v1::FlowSummary& out) const {
    const std::shared_ptr<const ServiceState::Opening> op = state.opening();
    out.set_opening_fitted(op != nullptr);
    if (!op || sum.n_points_avg <= 0) return;
    const OpeningRelative r = relate_to_opening(op->shape, op->fit, sum.avg);
    v1::Vec3* v = out.mutable_avg_rel_opening();
    v->set_x(r.offset_m[0]);
    v->set_y(r.offset_m[1]);
    v->set_z(r.offset_m[2]);
    out.set_inside_opening(r.inside);
    out.set_avg_height_above_opening_m(r.height_m);
  }

  void deliver_snapshot(StereoFlowStage& stage, const FlowSlot& L, const FlowSlot& R,
                        const cv::Matx44d& T) {
    v1::SnapshotReply s;
    mat_to_image(L.rectified, s.mutable_left());
    mat_to_image(R.rectified, s.mutable_right());
    mat_to_image(L.image.flow, s.mutable_flow_left());
    mat_to_image(R.image.flow, s.mutable_flow_right());
    *s.mutable_frame() = frame_msg;
    if (!config.api.publish_points)
      points_to_proto(result.points, *s.mutable_frame()->mutable_points());
    const Rectifier& rect = stage.rectifier();
    for (int i = 0; i < 12; ++i) s.add_p1(rect.P1().val[i]);
    for (int i = 0; i < 12; ++i) s.add_p2(rect.P2().val[i]);
    // X_rect = R1 * X_camera = R1 * inv(T_world_camera) * X_world.
    const cv::Matx44d T_rect_world = rect.T_camera_rectified().inv() * T.inv();
    matx_to_proto(T_rect_world, *s.mutable_t_rectified_world());
    roi_to_proto(stage.roi(), *s.mutable_roi());
    if (const auto op = state.opening()) {  // the fitted rim, for the snapshot PNG
      for (const cv::Point3d& w : opening_rim_world(op->shape, op->fit)) {
        s.add_opening(w.x);
        s.add_opening(w.y);
        s.add_opening(w.z);
      }
    }
    state.deliver_snapshot(std::move(s));
  }

  // The counters of a status, as they are now (any thread: atomics and the queues' counts).
  void fill_counters(v1::Status& s) const {
    const int64_t now = monotonic_now_ns();
    while (s.cameras_size() < 2) s.add_cameras();
    for (int side = 0; side < 2; ++side) {
      const CameraHealth& h = health[side];
      v1::CameraStatus* c = s.mutable_cameras(side);
      c->set_side(side == 0 ? "left" : "right");
      c->set_name(h.name);
      const auto st = static_cast<SourceState>(h.state.load());
      c->set_state(state_name(st));
      // Stalled (present, silent past the stall timeout) is known here before the capture thread
      // gives up on its read: such a camera is not up, whatever state that thread still shows.
      const int64_t last_frame = h.last_frame_ns.load();
      const bool stalled = st != SourceState::kEnded && h.present.load() && last_frame != 0 &&
                           now - last_frame > h.stall_ns;
      c->set_up(st == SourceState::kStreaming && !stalled);
      c->set_frames(h.frames.load());
      c->set_source_drops(h.source_dropped.load());
      c->set_queue_drops(queue[side]->dropped());
      c->set_flow_drops(h.flow_drops.load());
      c->set_size_drops(h.size_drops.load());
      c->set_corrupt_drops(h.corrupt.load());
      const int64_t since = h.outage_since_ns.load();
      c->set_outages(h.outages.load());
      c->set_outage_total_s(
          static_cast<double>(h.outage_total_ns.load() + (since != 0 ? now - since : 0)) * 1e-9);
      c->set_stalled(stalled);
      c->set_misconfigured(h.misconfigured.load());
      if (c->misconfigured()) {
        std::lock_guard<std::mutex> lock(h.problem_mu);
        c->set_problem(h.problem);
      }
    }
    s.set_pairs(published.load());
    s.set_pairs_skipped(pairs_skipped.load());
    s.set_publish_drops(publish_drops.load() + df_publish_drops.load());
    if (depth) {
      s.set_depth_flow_updates(df_published.load());
      s.set_depth_flow_drops(df_queue.dropped());
      static const char* const kEgo[] = {"none", "odometry", "estimated"};
      s.set_ego_motion_source(kEgo[df_ego_source.load()]);
      s.set_objects(df_objects.load());
    }
  }

  void publish_status(int64_t now, int64_t last, uint64_t published_before) {
    v1::Status s;
    const double dt = std::max(1e-9, static_cast<double>(now - last) * 1e-9);
    s.set_sequence(++status_sequence);
    s.set_t_ns(now);
    s.set_uptime_s(static_cast<double>(now - state.start_ns()) * 1e-9);
    fill_counters(s);
    double fps[2] = {0, 0};
    for (int side = 0; side < 2; ++side) {
      CameraHealth& h = health[side];
      const uint64_t frames = s.cameras(side).frames();
      fps[side] = static_cast<double>(frames - h.frames_at_last_status) / dt;
      s.mutable_cameras(side)->set_fps(fps[side]);
      h.frames_at_last_status = frames;
    }
    fill_latency("pair_skew", skew_ms.take(), s.mutable_pair_skew());
    fill_latency("flow_left", stage_ms[0].take(), s.add_stages());
    fill_latency("flow_right", stage_ms[1].take(), s.add_stages());
    const LatencySummary stereo = stereo_ms.take();
    fill_latency("stereo", stereo, s.add_stages());
    s.set_pipeline(pipeline_mode_name(config.service.pipeline));
    if (depth) {
      fill_latency("depth_flow", df_ms.take(), s.add_stages());
      for (int k = 0; k < DepthFlowTimings::kStages; ++k)
        fill_latency(kDepthFlowStageNames[k], df_stage_ms[k].take(), s.add_stages());
      fill_latency("depth_flow_publish", df_publish_ms.take(), s.add_stages());
      fill_latency("depth_flow_capture_to_publish", df_latency_ms.take(),
                   s.mutable_depth_flow_capture_to_publish());
      const uint64_t n = s.depth_flow_updates();
      s.set_depth_flow_per_s(static_cast<double>(n - df_published_at_status) / dt);
      df_published_at_status = n;
      s.set_odometry_samples(state.odometry_total());
      fill_ego_motion(s.mutable_ego_motion());
    }
    const LatencySummary lat = latency_ms.take();
    fill_latency("capture_to_publish", lat, s.mutable_capture_to_publish());
    const double pps = static_cast<double>(s.pairs() - published_before) / dt;
    s.set_pairs_per_s(pps);
    s.set_cpu_percent(cpu.take());
    s.set_rss_kb(rss_kb());
    const HeapKb heap = heap_kb();
    s.set_heap_in_use_kb(heap.in_use);
    s.set_heap_held_kb(heap.held);
    s.set_paused(state.paused.load());
    state.fill_recording(s);
    s.set_roi_version(state.roi_version());
    s.set_params_version(state.params_version());
    s.set_control_requests(state.control_requests.load());
    s.set_control_errors(state.control_errors.load());
    s.set_version(STEREOFLOW_VERSION);
    state.fill_faults(s);
    s.SerializeToString(&status_buf);
    if (!publish("status", status_buf)) publish_drops.fetch_add(1, std::memory_order_relaxed);
    state.set_status(status_buf);
    if (notifier) {
      char text[256];
      std::snprintf(text, sizeof text,
                    "%.1f pairs/s, cameras %.1f/%.1f fps, capture->publish p99 %.1f ms%s%s", pps,
                    fps[0], fps[1], lat.p99_ms, state.paused.load() ? ", paused" : "",
                    s.recording() ? ", recording" : "");
      notifier->status(text);
    }
  }

  // ---------------------------------------------------------------- control ---------------
  void control_loop() {
    std::string reply;
    std::vector<zmq::message_t> frames;
    std::vector<std::string> route;
    v1::Request request;
    v1::Reply decoded_reply;
    zmq::socket_t& fit_replies = fit_worker->replies();
    zmq::socket_t& snapshot_replies = snapshot_worker->replies();
    while (!stopping.load(std::memory_order_acquire)) {
      zmq::pollitem_t items[3] = {{static_cast<void*>(router), 0, ZMQ_POLLIN, 0},
                                  {static_cast<void*>(fit_replies), 0, ZMQ_POLLIN, 0},
                                  {static_cast<void*>(snapshot_replies), 0, ZMQ_POLLIN, 0}};
      try {
        zmq::poll(items, 3, 100ms);
      } catch (const zmq::error_t& e) {
        if (e.num() == EINTR) continue;
        throw;
      }
      if (items[1].revents & ZMQ_POLLIN) forward_worker_reply(fit_replies);
      if (items[2].revents & ZMQ_POLLIN) forward_worker_reply(snapshot_replies);
      if (!(items[0].revents & ZMQ_POLLIN)) continue;
      // One request per iteration: [identity, (empty delimiter from REQ), payload]. Frames
      // beyond those are read and dropped as they come (a multipart flood holds no memory).
      frames.clear();
      size_t extra = 0;
      for (;;) {
        zmq::message_t m;
        if (!router.recv(m, zmq::recv_flags::dontwait)) break;
        const bool more = m.more();
        if (frames.size() < kMaxRequestFrames)
          frames.push_back(std::move(m));
        else
          ++extra;
        if (!more) break;
      }
      if (frames.size() < 2) continue;  // no identity + payload: nothing to answer
      // REQ puts an empty delimiter before the payload; a DEALER's lone empty frame is an
      // (empty, hence invalid) request that still gets its answer.
      size_t first = 1;
      if (frames.size() >= 3 && frames[1].size() == 0) first = 2;
      const size_t n_payload = frames.size() - first + extra;
      if (n_payload != 1) {
        v1::Reply r;
        v1::Error* e = r.mutable_error();
        e->set_code(v1::Error::DECODE);
        e->set_message("expected one frame holding a Request, got " + std::to_string(n_payload));
        state.control_requests.fetch_add(1);
        state.control_errors.fetch_add(1);
        r.SerializeToString(&reply);
      } else if (frames[first].size() > ControlHandler::kMaxRequestBytes ||
                 !request.ParseFromArray(frames[first].data(),
                                         static_cast<int>(frames[first].size()))) {
        handler.handle(frames[first].data(), frames[first].size(),
                       reply);  // answers the decode error
      } else if (!request.has_fit_opening() && !request.has_get_snapshot()) {
        handler.handle(request, decoded_reply);
        decoded_reply.SerializeToString(&reply);
      } else {
        // Off this thread (fit_worker.hpp): they wait for the next pair.
        const bool fit = request.has_fit_opening();
        route.clear();
        for (size_t i = 0; i < first; ++i)
          route.emplace_back(frames[i].data<char>(), frames[i].size());
        if ((fit ? fit_worker : snapshot_worker)->submit(route, request)) continue;
        decoded_reply.Clear();
        decoded_reply.set_request_id(request.request_id());
        v1::Error* e = decoded_reply.mutable_error();
        e->set_code(v1::Error::UNAVAILABLE);
        e->set_field(fit ? "fit_opening" : "get_snapshot");
        e->set_message(
            fit ? "fit_opening: another FitOpening is running; send it again when that one is "
                  "answered"
                : "get_snapshot: " + std::to_string(kSnapshotQueue) +
                      " GetSnapshot requests are waiting; send it again when one is answered");
        state.control_requests.fetch_add(1);
        state.control_errors.fetch_add(1);
        decoded_reply.SerializeToString(&reply);
      }
      for (size_t i = 0; i < first; ++i)
        router.send(zmq::buffer(frames[i].data(), frames[i].size()),
                    zmq::send_flags::sndmore | zmq::send_flags::dontwait);
      router.send(zmq::buffer(reply), zmq::send_flags::dontwait);
    }
  }

  // [route..., reply] from a worker (fit, snapshot), to the ROUTER peer it names.
  void forward_worker_reply(zmq::socket_t& from) {
    for (;;) {
      zmq::message_t m;
      if (!from.recv(m, zmq::recv_flags::dontwait)) return;
      const bool more = m.more();
      router.send(
          m, (more ? zmq::send_flags::sndmore : zmq::send_flags::none) | zmq::send_flags::dontwait);
      if (!more) return;
    }
  }

  DaemonConfig config;
  ServiceState& state;
  SystemdNotifier* notifier;
  std::unique_ptr<FrameSource> sources[2];
  std::unique_ptr<FrameQueue> queue[2];
  CameraStep step;  // the two flow threads' takes from their queues
  CameraHealth health[2];
  FlowSlot slots[2][kSlots];

  std::mutex mu;  // free slots and events
  std::condition_variable cv;
  std::vector<int> free_slots[2];
  std::array<std::pair<int, int>, 2 * kSlots> events{};
  size_t ev_head = 0, ev_size = 0;

  std::atomic<bool> stopping{false};
  std::vector<std::thread> threads;

  zmq::context_t ctx;
  zmq::socket_t pub;
  zmq::socket_t router;
  std::unique_ptr<ZapHandler> zap;  // with api.security: admits the authorised client keys
  ControlHandler handler;
  std::unique_ptr<FitWorker> fit_worker;       // made by start(), stopped by stop()
  std::unique_ptr<FitWorker> snapshot_worker;  // the same, for GetSnapshot
  static constexpr size_t kSnapshotQueue = 4;  // GetSnapshot requests held at once
  std::unique_ptr<FoxgloveServer> foxglove;    // foxglove.enabled: started by start()
  // Identity + REQ delimiter + payload: more frames make a request invalid.
  static constexpr size_t kMaxRequestFrames = 3;

  const bool pouring, depth;  // which pipelines run (service.pipeline)

  // Depth-flow thread (the pipeline is built by the Service constructor, so bad parameters
  // fail the start).
  PairQueue df_queue;
  std::unique_ptr<DepthFlowPipeline> depth_flow;
  DepthFlowFrame df_frame;
  v1::DepthFlowFrame df_msg;
  v1::ObjectsFrame objects_msg;
  v1::AvoidanceMsg avoidance_msg;
  std::string df_buf, objects_buf, avoidance_buf;
  std::atomic<uint64_t> df_published{0}, df_publish_drops{0};
  std::atomic<uint32_t> df_objects{0};
  std::atomic<int> df_ego_source{0};  // 0 none, 1 odometry, 2 estimated
  struct EgoMotionHealth {
    std::atomic<uint64_t> updates{0}, odometry{0}, refined{0}, estimated{0};  // this period
    LatencyWindow correction_m, correction_deg;  // of the refined updates (m, deg; not ms)
    std::atomic<double> last_m{0.0}, last_deg{0.0};
  } df_ego;
  std::atomic<int64_t> df_heartbeat_ns{0};
  LatencyWindow df_ms, df_publish_ms, df_latency_ms;
  LatencyWindow df_stage_ms[DepthFlowTimings::kStages];  // DepthFlowFrame::timings.wall_ms
  std::mutex pub_mu;

  // Stereo thread only.
  uint64_t df_published_at_status = 0;
  PouringResult result;
  v1::FlowFrame frame_msg;
  v1::FlowSummaryMsg summary_msg;
  std::string frame_buf, summary_buf, status_buf;
  uint64_t status_sequence = 0;
  // Written by the stereo thread, read by the status (fill_counters, any thread).
  std::atomic<uint64_t> published{0}, publish_drops{0}, pairs_skipped{0};
  CpuMeter cpu;
  LatencyWindow stage_ms[2], stereo_ms, skew_ms, latency_ms;
};

Service::Service(const DaemonConfig& config, SystemdNotifier* notifier)
    : Service(
          config, notifier,
          make_stereo_sources(config.cameras.left, config.cameras.right, service_capture_log())) {}

Service::Service(const DaemonConfig& config, SystemdNotifier* notifier,
                 std::array<std::unique_ptr<FrameSource>, 2> sources) {
  auto rect = std::make_shared<const Rectifier>(
      rig_calibration(config, sources[0].get(), sources[1].get()), config.pipeline.rectify);
  // A V4L2 camera set to another size than the calibration's would deliver frames that are
  // all dropped (fits_calibration): refuse to start and say why.
  for (const SourceConfig* c : {&config.cameras.left, &config.cameras.right}) {
    if (c->kind == SourceKind::kV4l2 && cv::Size(c->width, c->height) != rect->size())
      throw InputError(
          config.file,
          "cameras." + std::string(c == &config.cameras.left ? "left" : "right") +
              ": width x height " + std::to_string(c->width) + "x" + std::to_string(c->height) +
              " differs from the calibration's " + std::to_string(rect->size().width) + "x" +
              std::to_string(rect->size().height) + " (" + config.cameras.calibration + ")");
  }
  state_ = std::make_unique<ServiceState>(config, rect);
  // The live parameters must be usable with this rig before anything starts.
  const std::string err = validate_live_params(state_->params(), *rect);
  if (!err.empty()) throw InputError(config.file, err);
  impl_ = std::make_unique<Impl>(config, *state_, notifier);
  if (impl_->depth) {
    DepthFlowPipeline::Params p = config.depth_flow.pipeline;
    p.ego_motion.T_base_rect = base_from_rectified(*rect);
    try {
      impl_->depth_flow = std::make_unique<DepthFlowPipeline>(geometry_of(*rect), p);
    } catch (const InputError& e) {
      throw InputError(config.file, std::string("depth_flow: ") + e.what());
    }
    const Disparity::Params& d = impl_->depth_flow->params().disparity;  // the range resolved
    if (rect->size().width <= d.num_disparities + d.min_disparity)
      throw InputError(config.file, "depth_flow.disparity.num_disparities: the images (" +
                                        std::to_string(rect->size().width) +
                                        " px wide) are narrower than the disparity range");
  }
  for (int s = 0; s < 2; ++s) {
    impl_->sources[s] = std::move(sources[s]);
    impl_->health[s].name = impl_->sources[s]->name();
    const SourceConfig& c = s == 0 ? config.cameras.left : config.cameras.right;
    impl_->health[s].stall_ns = static_cast<int64_t>(c.stall_timeout_s * 1e9);
  }
  Impl& m = *impl_;
  state_->set_live_counters([&m](v1::Status& s) { m.fill_counters(s); });
  m.pub.set(zmq::sockopt::sndhwm, config.api.pub_hwm);
  m.pub.set(zmq::sockopt::linger, 0);
  m.router.set(zmq::sockopt::linger, 0);
  // Requests are answered one at a time: a client that floods is held back by ZeroMQ (its
  // sends block or fail) instead of queueing its requests in this process.
  m.router.set(zmq::sockopt::rcvhwm, kControlRcvHwm);
  m.router.set(zmq::sockopt::maxmsgsize,
               static_cast<int64_t>(ControlHandler::kMaxRequestBytes + 1024));
  if (const ApiConfig::Security& sec = config.api.security; sec.enabled()) {
    const std::string secret = read_curve_key_file(sec.server_secret_key_file);
    const size_t n_keys = read_authorized_keys(sec.authorized_keys_dir).size();
    m.zap = std::make_unique<ZapHandler>(m.ctx, sec.authorized_keys_dir, state_->threads());
    make_curve_server(m.pub, secret);
    make_curve_server(m.router, secret);
    logf(LogLevel::kInfo, "CURVE on both sockets; %zu authorised client keys in %s", n_keys,
         sec.authorized_keys_dir.c_str());
  }
  m.pub.bind(config.api.pub_endpoint);
  m.router.bind(config.api.control_endpoint);
  if (config.foxglove.enabled) {
    // The Foxglove server reads what is published through its own subscriber (inproc).
    static constexpr const char* kFoxgloveFeed = "inproc://stereoflow.foxglove";
    m.pub.bind(kFoxgloveFeed);
    m.foxglove = std::make_unique<FoxgloveServer>(m.ctx, kFoxgloveFeed, config.foxglove, *state_);
  }
  logf(LogLevel::kInfo, "publishing on %s, control on %s", config.api.pub_endpoint.c_str(),
       config.api.control_endpoint.c_str());
}

Service::~Service() { stop(); }

void Service::start() {
  Impl& m = *impl_;
  if (!m.threads.empty()) return;
  // Every thread's top catches what its loop let through (thread_guard.hpp).
  ThreadGuard& guard = state_->threads();
  const auto spawn = [&](std::string name, std::function<void()> body) {
    m.threads.emplace_back(
        [&guard, name = std::move(name), body = std::move(body)] { guard.run(name, body); });
  };
  for (int s = 0; s < 2; ++s) {
    const std::string side = s == 0 ? "left" : "right";
    spawn("capture " + side, [&m, s] { m.capture_loop(s); });
    spawn("flow " + side, [&m, s] { m.flow_loop(s); });
  }
  spawn("stereo", [&m] { m.stereo_loop(); });
  if (m.depth) {
    m.df_heartbeat_ns.store(monotonic_now_ns());
    spawn("depth_flow", [&m] { m.depth_flow_loop(); });
  }
  m.fit_worker = std::make_unique<FitWorker>(m.ctx, "inproc://fit-replies", m.handler, guard);
  m.snapshot_worker = std::make_unique<FitWorker>(m.ctx, "inproc://snapshot-replies", m.handler,
                                                  guard, "snapshot", Impl::kSnapshotQueue);
  spawn("control", [&m] { m.control_loop(); });
  if (m.foxglove) {
    m.foxglove->start();
    logf(LogLevel::kNotice, "foxglove: ws://%s:%d (%s)", m.config.foxglove.address.c_str(),
         m.foxglove->port(), "foxglove.websocket.v1");
  }
}

void Service::stop() {
  if (!impl_) return;
  Impl& m = *impl_;
  if (m.stopping.exchange(true)) return;
  for (auto& q : m.queue) q->close();
  m.df_queue.close();
  m.cv.notify_all();
  for (auto& t : m.threads) t.join();
  m.threads.clear();
  if (m.fit_worker) m.fit_worker->stop();
  if (m.snapshot_worker) m.snapshot_worker->stop();
  if (m.foxglove) m.foxglove->stop();
  if (const Recorder::Stats s = state_->recorder().stop(500ms); !s.dir.empty()) {
    logf(LogLevel::kInfo, "recording stopped at shutdown: %s, %llu pairs (%llu dropped)",
         s.dir.c_str(), static_cast<unsigned long long>(s.written),
         static_cast<unsigned long long>(s.dropped));
  }
}

void Service::reload(const DaemonConfig& fresh) {
  set_log_level(fresh.service.log_level);
  LiveParams p = state_->params();
  const LiveParams file{fresh.pipeline, fresh.service.status_period_s};
  for (const Tunable& t : tunables()) {
    if (t.live) {
      t.set(p, t.get(file));
    } else if (t.get(file) != t.get(p)) {
      logf(LogLevel::kWarning, "reload: %s changed; it takes effect after a restart", t.name);
    }
  }
  // FlowMask parameters are live as a whole (the flow threads pick them up).
  p.pipeline.mask = fresh.pipeline.mask;
  const std::string err = validate_live_params(p, state_->rectifier());
  if (!err.empty()) {
    logf(LogLevel::kError, "reload: %s: %s; keeping the running parameters", fresh.file.c_str(),
         err.c_str());
    state_->set_reload_error(fresh.file + ": " + err);
    return;
  }
  state_->set_params(p);
  state_->set_config_text(fresh.text);
  state_->set_reload_error("");
  // The file's ROI replaces the planner's only when the file's ROI itself changed.
  const auto roi_yaml = [](const Roi& r) {
    YAML::Emitter e;
    emit_roi(e, r);
    return std::string(e.c_str());
  };
  state_->set_base_roi(fresh.roi);
  if (roi_yaml(fresh.roi) != roi_yaml(impl_->config.roi)) {
    const uint64_t v = state_->set_roi(fresh.roi);
    logf(LogLevel::kInfo, "reload: ROI from the file (version %llu)",
         static_cast<unsigned long long>(v));
  }
  DaemonConfig applied = impl_->config;
  applied.pipeline = fresh.pipeline;
  applied.service.status_period_s = fresh.service.status_period_s;
  applied.service.log_level = fresh.service.log_level;
  applied.roi = fresh.roi;
  if (daemon_config_yaml(applied) != daemon_config_yaml(fresh))
    log_line(LogLevel::kWarning,
             "reload: camera, api, service or depth_flow settings changed; they take effect after "
             "a restart");
  impl_->config.roi = fresh.roi;
  logf(LogLevel::kInfo, "reload: parameters applied (params version %llu)",
       static_cast<unsigned long long>(state_->params_version()));
}

}  // namespace stereoflow

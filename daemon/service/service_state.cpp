#include "daemon/service/service_state.hpp"

#include <chrono>

#include "daemon/capture/start_clock.hpp"
#include "daemon/service/stats.hpp"

namespace stereoflow {

ServiceState::ServiceState(const DaemonConfig& config, std::shared_ptr<const Rectifier> rectifier)
    : config_(config),
      rect_(std::move(rectifier)),
      start_ns_(monotonic_now_ns()),
      poses_(rect_->calibration().T_world_camera),
      recorder_(static_cast<size_t>(config.service.recorder_queue)) {
  params_.pipeline = config.pipeline;
  params_.status_period_s = config.service.status_period_s;
  base_roi_ = config.roi;
  config_text_ = config.text;
  if (!config.roi.empty()) set_roi(config.roi);
}

uint64_t ServiceState::clear_roi() {
  Roi base;
  {
    std::lock_guard<std::mutex> lock(roi_mu_);
    base = base_roi_;
  }
  return set_roi(std::move(base));
}

void ServiceState::set_base_roi(const Roi& roi) {
  std::lock_guard<std::mutex> lock(roi_mu_);
  base_roi_ = roi;
}

uint64_t ServiceState::set_roi(Roi roi) {
  std::lock_guard<std::mutex> lock(roi_mu_);
  roi.version = roi_version_.load() + 1;
  roi_ = std::move(roi);
  roi_version_.store(roi_.version, std::memory_order_release);
  return roi_.version;
}

bool ServiceState::roi_if_changed(uint64_t have, Roi& out) const {
  if (roi_version_.load(std::memory_order_acquire) == have) return false;
  std::lock_guard<std::mutex> lock(roi_mu_);
  out = roi_;
  return true;
}

Roi ServiceState::roi() const {
  std::lock_guard<std::mutex> lock(roi_mu_);
  return roi_;
}

void ServiceState::note_capture_time(int64_t t_ns) {
  int64_t cur = newest_capture_ns_.load(std::memory_order_relaxed);
  while (t_ns > cur && !newest_capture_ns_.compare_exchange_weak(cur, t_ns)) {
  }
}

int64_t ServiceState::resolve_now(int64_t t_ns) const {
  if (t_ns != 0) return t_ns;
  t_ns = newest_capture_ns_.load();
  return t_ns != 0 ? t_ns : monotonic_now_ns();
}

size_t ServiceState::add_pose(int64_t t_ns, const cv::Matx44d& T) {
  t_ns = resolve_now(t_ns);
  std::lock_guard<std::mutex> lock(pose_mu_);
  poses_.add(t_ns, T);
  pose_streamed_.store(true);
  return poses_.size();
}

cv::Matx44d ServiceState::pose_at(int64_t t_ns) const {
  std::lock_guard<std::mutex> lock(pose_mu_);
  return poses_.at(t_ns);
}

uint64_t ServiceState::set_source_container(std::shared_ptr<const SourceContainerModel> c) {
  std::lock_guard<std::mutex> lock(container_mu_);
  container_ = std::move(c);
  const uint64_t v = container_version_.load() + 1;
  container_version_.store(v, std::memory_order_release);
  return v;
}

bool ServiceState::source_container_if_changed(uint64_t have,
                                               std::shared_ptr<const SourceContainerModel>& out,
                                               uint64_t& version) const {
  if (container_version_.load(std::memory_order_acquire) == have) return false;
  std::lock_guard<std::mutex> lock(container_mu_);
  out = container_;
  version = container_version_.load();
  return true;
}

size_t ServiceState::add_container_pose(int64_t t_ns, const cv::Matx44d& T) {
  t_ns = resolve_now(t_ns);
  std::lock_guard<std::mutex> lock(container_mu_);
  container_poses_.add(t_ns, T);
  container_pose_streamed_.store(true);
  return container_poses_.size();
}

cv::Matx44d ServiceState::container_pose_at(int64_t t_ns) const {
  std::lock_guard<std::mutex> lock(container_mu_);
  return container_poses_.at(t_ns);
}

LiveParams ServiceState::params() const {
  std::lock_guard<std::mutex> lock(params_mu_);
  return params_;
}

void ServiceState::set_params(const LiveParams& p) {
  std::lock_guard<std::mutex> lock(params_mu_);
  params_ = p;
  params_version_.fetch_add(1, std::memory_order_acq_rel);
}

void ServiceState::set_latest_flow(const std::string& bytes) {
  std::lock_guard<std::mutex> lock(latest_mu_);
  latest_flow_.assign(bytes);  // reuses the capacity: no allocation once warm
}

bool ServiceState::latest_flow(std::string& bytes) const {
  std::lock_guard<std::mutex> lock(latest_mu_);
  if (latest_flow_.empty()) return false;
  bytes = latest_flow_;
  return true;
}

int64_t ServiceState::odometry_last_t_ns() const {
  std::lock_guard<std::mutex> lock(odom_mu_);
  return odom_last_t_ns_;
}

uint64_t ServiceState::add_odometry(const std::vector<OdometryInput>& samples) {
  std::lock_guard<std::mutex> lock(odom_mu_);
  if (odom_ring_.empty()) odom_ring_.resize(kMaxPendingOdometry);
  for (const OdometryInput& s : samples) {
    // A depth-flow thread that stopped taking them must not grow this without bound: the
    // ring overwrites the oldest.
    if (odom_size_ == kMaxPendingOdometry) {
      odom_head_ = (odom_head_ + 1) % kMaxPendingOdometry;
      --odom_size_;
    }
    odom_ring_[(odom_head_ + odom_size_) % kMaxPendingOdometry] = s;
    ++odom_size_;
    odom_last_t_ns_ = s.t_ns;
  }
  odom_total_ += samples.size();
  return odom_total_;
}

void ServiceState::take_odometry(std::vector<OdometryInput>& out) {
  out.clear();
  std::lock_guard<std::mutex> lock(odom_mu_);
  for (size_t i = 0; i < odom_size_; ++i)
    out.push_back(odom_ring_[(odom_head_ + i) % kMaxPendingOdometry]);
  odom_head_ = odom_size_ = 0;
}

uint64_t ServiceState::odometry_total() const {
  std::lock_guard<std::mutex> lock(odom_mu_);
  return odom_total_;
}

void ServiceState::set_latest_depth_flow(const std::string& depth_flow, const std::string& objects,
                                         const std::string& avoidance) {
  std::lock_guard<std::mutex> lock(latest_df_mu_);
  latest_df_.assign(depth_flow);
  latest_objects_.assign(objects);
  latest_avoidance_.assign(avoidance);
}

bool ServiceState::latest_depth_flow(std::string& depth_flow, std::string& objects,
                                     std::string& avoidance) const {
  std::lock_guard<std::mutex> lock(latest_df_mu_);
  if (latest_df_.empty()) return false;
  depth_flow = latest_df_;
  objects = latest_objects_;
  avoidance = latest_avoidance_;
  return true;
}

void ServiceState::set_status(const std::string& bytes) {
  std::lock_guard<std::mutex> lock(latest_mu_);
  status_.assign(bytes);
}

void ServiceState::status(v1::Status& out) const {
  {
    std::lock_guard<std::mutex> lock(latest_mu_);
    if (status_.empty() || !out.ParseFromString(status_)) out.Clear();
  }
  // The rates and percentiles are those of the last period; the counters are current.
  if (live_counters_) live_counters_(out);
  const int64_t now = monotonic_now_ns();
  out.set_uptime_s(static_cast<double>(now - start_ns_) * 1e-9);
  out.set_paused(paused.load());
  fill_recording(out);
  out.set_roi_version(roi_version());
  out.set_params_version(params_version());
  out.set_control_requests(control_requests.load());
  out.set_control_errors(control_errors.load());
  out.set_version(STEREOFLOW_VERSION);
  out.set_pipeline(pipeline_mode_name(config_.service.pipeline));
  if (runs_depth_flow(config_.service.pipeline)) out.set_odometry_samples(odometry_total());
  fill_faults(out);
}

void ServiceState::fill_recording(v1::Status& out) const {
  const Recorder::Stats r = recorder_.stats();
  out.set_recording(r.active);
  if (r.active) out.set_recording_dir(r.dir.string());
  out.set_recording_bytes(r.bytes);
  out.set_recording_error(r.error);
  out.set_recording_stopped(r.stopped);
}

void ServiceState::fill_faults(v1::Status& out) const {
  out.clear_failed_threads();
  for (const std::string& f : threads_.failures()) out.add_failed_threads(f);
  std::lock_guard<std::mutex> lock(params_mu_);
  out.set_reload_error(reload_error_);
}

void ServiceState::set_reload_error(const std::string& why) {
  std::lock_guard<std::mutex> lock(params_mu_);
  reload_error_ = why;
}

bool ServiceState::request_snapshot(v1::SnapshotReply& out, double timeout_s) {
  std::unique_lock<std::mutex> lock(snap_mu_);
  const uint64_t gen = snap_generation_;
  snapshot_wanted_.store(true, std::memory_order_release);
  const bool got = snap_cv_.wait_for(lock, std::chrono::duration<double>(timeout_s),
                                     [&] { return snap_generation_ != gen; });
  if (!got) {
    snapshot_wanted_.store(false, std::memory_order_release);
    return false;
  }
  out = snapshot_;
  return true;
}

void ServiceState::deliver_snapshot(v1::SnapshotReply&& s) {
  {
    std::lock_guard<std::mutex> lock(snap_mu_);
    snapshot_ = std::move(s);
    ++snap_generation_;
    snapshot_wanted_.store(false, std::memory_order_release);
  }
  snap_cv_.notify_all();
}

// Opening fit: a shared_ptr swap, so the stereo thread never waits on a fit.
void ServiceState::set_opening(std::shared_ptr<const Opening> opening) {
  std::lock_guard<std::mutex> lock(opening_mu_);
  opening_ = std::move(opening);
}

std::shared_ptr<const ServiceState::Opening> ServiceState::opening() const {
  std::lock_guard<std::mutex> lock(opening_mu_);
  return opening_;
}

std::string ServiceState::config_text() const {
  std::lock_guard<std::mutex> lock(params_mu_);
  return config_text_;
}

void ServiceState::set_config_text(const std::string& text) {
  std::lock_guard<std::mutex> lock(params_mu_);
  config_text_ = text;
}

}  // namespace stereoflow

#include "daemon/service/recorder.hpp"

#include <sys/mman.h>
#include <sys/statvfs.h>

#include <algorithm>
#include <fstream>
#include <memory>
#include <utility>

#include "daemon/core/input_error.hpp"
#include "daemon/io/pair_log.hpp"
#include "daemon/io/sequence.hpp"
#include "daemon/service/log.hpp"

namespace stereoflow {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

namespace {

// Free space for an unprivileged writer on the file system holding `p` (or its nearest
// existing ancestor); UINT64_MAX when none can be examined.
uint64_t free_bytes(fs::path p) {
  for (;;) {
    struct statvfs v {};
    if (::statvfs(p.c_str(), &v) == 0) return static_cast<uint64_t>(v.f_bavail) * v.f_frsize;
    if (!p.has_parent_path() || p.parent_path() == p) return UINT64_MAX;
    p = p.parent_path();
  }
}

std::string megabytes(uint64_t b) { return std::to_string(b >> 20) + " MB"; }

}  // namespace

Recorder::Recorder(size_t queue_depth) : depth_(std::max<size_t>(queue_depth, 2)) {}

Recorder::~Recorder() { stop(); }

void Recorder::start(const fs::path& dir, const StereoCalibration& calib, const std::string& ext,
                     const std::string& config_text, const Limits& limits) {
  std::lock_guard<std::mutex> lock(mu_);
  if (active_.load()) throw InputError(dir.string(), "already recording to " + dir_.string());
  if (ext != "png" && ext != "jpg")
    throw InputError(dir.string(), "image format must be png or jpg, got '" + ext + "'");
  std::error_code ec;
  if (fs::exists(dir, ec)) throw InputError(dir.string(), "already exists");
  if (const uint64_t free = free_bytes(dir);
      limits.min_free_bytes > 0 && free < limits.min_free_bytes)
    throw NoSpace(dir.string(), megabytes(free) + " free, at least " +
                                    megabytes(limits.min_free_bytes) +
                                    " needed (service.recording_min_free_bytes)");
  if (thread_.joinable()) thread_.join();  // a recording that stopped by itself
  stopped_by_itself_ = false;
  for (int k = 0; k < 2; ++k) {
    slots_[k].resize(depth_);
    head_[k] = size_[k] = 0;
    // Allocated and touched here (the requesting thread), not by the flow thread's copy:
    // the flow state here, the ring's frames below.
    if (!state_busy_[k]) state_[k].assign(state_size_[k], 0);
    state_pending_[k] = false;
  }
  // The ring: per camera `depth_` slots and the writer's spare, W x H bytes each, made once
  // (for the first recording, or a new image size) and kept. Each start() hands the frames out
  // again in order (the last recording's swaps left them mixed); a frame of another size than
  // the calibration's still reallocates in add_frame.
  const cv::Size size = calib.image_size;
  const size_t frame_bytes = static_cast<size_t>(std::max(size.area(), 0));
  if (frame_bytes > 0 && (size != ring_size_ || ring_.bytes != 2 * (depth_ + 1) * frame_bytes)) {
    ring_size_ = {};
    if (!ring_.map(2 * (depth_ + 1) * frame_bytes))
      throw InputError(dir.string(), "cannot allocate the recording's frame ring (" +
                                         std::to_string(2 * (depth_ + 1) * frame_bytes >> 20) +
                                         " MB)");
    ring_size_ = size;
  }
  for (int k = 0; k < 2 && ring_size_ == size && frame_bytes > 0; ++k) {
    uint8_t* base = static_cast<uint8_t*>(ring_.data) + k * (depth_ + 1) * frame_bytes;
    for (size_t i = 0; i < depth_; ++i)
      slots_[k][i].gray = cv::Mat(size, CV_8UC1, base + i * frame_bytes);
    spare_[k] = cv::Mat(size, CV_8UC1, base + depth_ * frame_bytes);
  }
  written_ = dropped_ = bytes_ = 0;
  error_.clear();
  stopped_.clear();
  finished_ = false;
  limits_ = limits;
  started_at_ = std::chrono::steady_clock::now();
  control_.clear();
  pairs_.clear();
  pairs_.reserve(4096);  // a minute at 60 FPS before the first reallocation
  dir_ = dir;
  ext_ = ext;
  calib_ = calib;
  // The writer creates the directory and calib.yaml synchronously here so that a bad path is
  // reported to the requester, not only in the log.
  fs::create_directories(dir, ec);
  if (ec) throw InputError(dir.string(), "cannot create directory: " + ec.message());
  if (!config_text.empty()) {
    // The parameters that are not runtime tunables come only from here (stereoflow-run reads it).
    std::ofstream f(dir / "config.yaml");
    f << "# stereoflowd's configuration file when this recording started (stereoflow-run uses it)\n"
      << config_text;
    if (!config_text.empty() && config_text.back() != '\n') f << "\n";
    if (!f) throw InputError((dir / "config.yaml").string(), "cannot write");
  }
  stopping_ = false;
  writer_done_ = false;
  discard_.store(false);
  generation_.fetch_add(1);
  active_.store(true, std::memory_order_release);
  started_.store(true);
  thread_ = std::thread([this] { run(); });
}

void Recorder::run() {
  std::unique_ptr<SequenceWriter> writer;
  try {
    writer = std::make_unique<SequenceWriter>(dir_, calib_, ext_);
  } catch (const std::exception& e) {
    std::lock_guard<std::mutex> lock(mu_);
    error_ = e.what();
    stop_by_itself(std::string("write error: ") + e.what());
    cv_.notify_all();
    return;
  }
  // The frame the writer encodes is swapped out of its slot, and the spare goes back in, so
  // every slot keeps a frame of the ring.
  Slot work[2];
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (int k = 0; k < 2; ++k) work[k].gray = spare_[k];
  }
  std::vector<uint8_t> state[2];
  for (;;) {
    bool row = false, done = false;
    // Outside the lock (a slow file system must not hold up add_frame); limits_ and dir_ are
    // fixed while this thread runs.
    const uint64_t free = limits_.min_free_bytes > 0 ? free_bytes(dir_) : UINT64_MAX;
    {
      std::unique_lock<std::mutex> lock(mu_);
      // Woken at least every 200 ms: the time limit holds while no frame comes.
      cv_.wait_for(lock, 200ms, [&] {
        return (size_[0] > 0 && size_[1] > 0) || stopping_ || state_pending_[0] ||
               state_pending_[1];
      });
      if (!stopping_) {
        const std::string why = limit_reached(free);
        if (!why.empty()) {
          stop_by_itself(why);
          break;
        }
      }
      for (int k = 0; k < 2; ++k) {
        if (!state_pending_[k]) continue;
        std::swap(state[k], state_[k]);
        state_pending_[k] = false;
      }
      if (discard_.load()) {
        dropped_ += size_[0] + size_[1];
        size_[0] = size_[1] = 0;
      }
      row = size_[0] > 0 && size_[1] > 0;
      done = !row && stopping_;  // stopping, and no complete row is left
      for (int k = 0; row && k < 2; ++k) {
        Slot& s = slots_[k][head_[k]];
        std::swap(work[k].gray, s.gray);
        work[k].t_ns = s.t_ns;
        head_[k] = (head_[k] + 1) % slots_[k].size();
        --size_[k];
      }
    }
    for (int k = 0; k < 2; ++k) {
      if (state[k].empty()) continue;
      try {
        write_bytes(flow_state_path(dir_, k), state[k]);
      } catch (const InputError& e) {
        std::lock_guard<std::mutex> lock(mu_);
        error_ = e.what();
        logf(LogLevel::kError, "recorder: %s", e.what());
      }
      state[k].clear();
      state[k].shrink_to_fit();
    }
    if (done) {
      std::lock_guard<std::mutex> lock(mu_);
      writer_done_ = true;
      break;
    }
    if (!row) continue;
    try {
      writer->add(work[0].gray, work[1].gray, work[0].t_ns, work[1].t_ns);
      std::lock_guard<std::mutex> lock(mu_);
      ++written_;
      bytes_ = writer->bytes_written();
      if (stopping_) cv_.notify_all();
    } catch (const std::exception& e) {  // InputError (disk full), cv::Exception (encoder)
      std::lock_guard<std::mutex> lock(mu_);
      error_ = e.what();
      logf(LogLevel::kError, "recorder: %s", e.what());
      if (stopping_) {
        dropped_ += size_[0] + size_[1];
        size_[0] = size_[1] = 0;
        writer_done_ = true;
      } else {
        stop_by_itself(std::string("write error: ") + e.what());
      }
      break;
    }
  }
  cv_.notify_all();  // stop() waits for writer_done_
}

std::string Recorder::limit_reached(uint64_t free) const {
  if (limits_.max_seconds > 0 &&
      std::chrono::duration<double>(std::chrono::steady_clock::now() - started_at_).count() >=
          limits_.max_seconds)
    return "max_seconds reached (" + std::to_string(limits_.max_seconds) + " s)";
  if (limits_.max_bytes > 0 && bytes_ >= limits_.max_bytes)
    return "max_bytes reached (" + std::to_string(bytes_) + " of " +
           std::to_string(limits_.max_bytes) + " bytes)";
  if (limits_.min_free_bytes > 0 && free < limits_.min_free_bytes)
    return "free space below min_free_bytes (" + megabytes(free) + " < " +
           megabytes(limits_.min_free_bytes) + ")";
  return "";
}

void Recorder::stop_by_itself(const std::string& why) {
  stopped_ = why;
  stopped_by_itself_ = true;
  stopping_ = true;
  active_.store(false, std::memory_order_release);
  dropped_ += size_[0] + size_[1];
  size_[0] = size_[1] = 0;
  finish();
  writer_done_ = true;
  logf(LogLevel::kWarning, "recorder: %s stopped by itself: %s (%llu pairs, %llu bytes)",
       dir_.c_str(), why.c_str(), static_cast<unsigned long long>(written_),
       static_cast<unsigned long long>(bytes_));
}

void Recorder::finish() {
  if (finished_) return;
  finished_ = true;
  try {
    // The flow threads and the stereo loop add entries each at its own frames: in time order
    // for control.yaml (stable, so one thread's entries of one time keep their order).
    std::stable_sort(control_.begin(), control_.end(),
                     [](const ControlEntry& a, const ControlEntry& b) { return a.t_ns < b.t_ns; });
    save_control_script(dir_ / "control.yaml", control_);
    save_pair_log(dir_ / "pairs.csv", pairs_);
  } catch (const InputError& e) {
    if (error_.empty()) error_ = e.what();
    logf(LogLevel::kError, "recorder: %s", e.what());
  }
}

Recorder::Stats Recorder::stop(std::chrono::milliseconds max_wait) {
  {
    std::unique_lock<std::mutex> lock(mu_);
    if (!active_.load() && !stopped_by_itself_) {
      lock.unlock();
      if (thread_.joinable()) thread_.join();
      return Stats{};
    }
    if (active_.load()) {
      stopping_ = true;
      active_.store(false, std::memory_order_release);
      cv_.notify_all();
      if (!cv_.wait_for(lock, max_wait, [&] { return writer_done_; })) discard_.store(true);
    }
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
  Stats s;
  std::lock_guard<std::mutex> lock(mu_);
  finish();
  stopped_by_itself_ = false;
  s.active = false;
  s.dir = dir_;
  s.written = written_;
  s.dropped = dropped_;
  s.bytes = bytes_;
  s.error = error_;
  s.stopped = stopped_;
  control_.clear();
  control_.shrink_to_fit();
  pairs_.clear();
  pairs_.shrink_to_fit();
  return s;
}

Recorder::RingMemory::~RingMemory() {
  if (data) munmap(data, bytes);
}

bool Recorder::RingMemory::map(size_t n) {
  if (data) munmap(data, bytes);
  data =
      mmap(nullptr, n, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS | MAP_POPULATE, -1, 0);
  if (data == MAP_FAILED) {
    data = nullptr;
    bytes = 0;
    return false;
  }
  bytes = n;
  return true;
}

void Recorder::set_state_size(int side, size_t bytes) {
  std::lock_guard<std::mutex> lock(mu_);
  state_size_[side == 0 ? 0 : 1] = bytes;
}

std::vector<uint8_t>* Recorder::state_buffer(int side, uint64_t rec) {
  std::lock_guard<std::mutex> lock(mu_);
  const int k = side == 0 ? 0 : 1;
  if (!active_.load() || stopping_ || rec != generation_.load() || state_busy_[k]) return nullptr;
  state_busy_[k] = true;
  return &state_[k];
}

void Recorder::state_ready(int side, uint64_t rec) {
  const int k = side == 0 ? 0 : 1;
  {
    std::lock_guard<std::mutex> lock(mu_);
    state_busy_[k] = false;
    if (!active_.load() || stopping_ || rec != generation_.load()) return;
    state_pending_[k] = true;
  }
  cv_.notify_one();
}

void Recorder::add_frame(int side, uint64_t rec, const cv::Mat& gray, int64_t t_ns) {
  const int k = side == 0 ? 0 : 1;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (!active_.load() || stopping_ || rec != generation_.load()) return;
    if (size_[k] == slots_[k].size()) {
      ++dropped_;
      return;
    }
    Slot& s = slots_[k][(head_[k] + size_[k]) % slots_[k].size()];
    gray.copyTo(s.gray);
    s.t_ns = t_ns;
    ++size_[k];
  }
  cv_.notify_one();
}

void Recorder::add_control(const ControlEntry& e) {
  std::lock_guard<std::mutex> lock(mu_);
  if (active_.load()) control_.push_back(e);
}

void Recorder::add_pair(const StereoPairer::Decision& d) {
  std::lock_guard<std::mutex> lock(mu_);
  if (active_.load()) pairs_.push_back(d);
}

Recorder::Stats Recorder::stats() const {
  std::lock_guard<std::mutex> lock(mu_);
  Stats s;
  s.active = active_.load();
  s.dir = dir_;
  s.written = written_;
  s.dropped = dropped_;
  s.bytes = bytes_;
  s.error = error_;
  s.stopped = stopped_;
  return s;
}

}  // namespace stereoflow

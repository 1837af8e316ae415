#include "daemon/service/frame_queue.hpp"

#include <algorithm>
#include <utility>

namespace stereoflow {

FrameQueue::FrameQueue(size_t depth)
    : slots_(std::max<size_t>(depth, 1)), arrival_(slots_.size(), 0) {}

bool FrameQueue::push(const CapturedFrame& frame, int64_t arrival_ns) {
  bool dropped = false;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (size_ == slots_.size()) {
      head_ = (head_ + 1) % slots_.size();
      --size_;
      ++dropped_;
      dropped = true;
    }
    const size_t i = (head_ + size_) % slots_.size();
    CapturedFrame& slot = slots_[i];
    arrival_[i] = arrival_ns;
    frame.gray.copyTo(slot.gray);  // reuses the slot's buffer when the size matches
    slot.t_ns = frame.t_ns;
    slot.sequence = frame.sequence;
    ++size_;
  }
  cv_.notify_one();
  return !dropped;
}

bool FrameQueue::pop(CapturedFrame& out, std::chrono::milliseconds timeout, int64_t* arrival_ns) {
  std::unique_lock<std::mutex> lock(mu_);
  if (!cv_.wait_for(lock, timeout, [&] { return size_ > 0 || closed_; })) return false;
  if (size_ == 0) return false;
  take_head(out, arrival_ns);
  return true;
}

void FrameQueue::take_head(CapturedFrame& out, int64_t* arrival_ns) {
  CapturedFrame& slot = slots_[head_];
  std::swap(slot.gray, out.gray);
  out.t_ns = slot.t_ns;
  out.sequence = slot.sequence;
  if (arrival_ns) *arrival_ns = arrival_[head_];
  head_ = (head_ + 1) % slots_.size();
  --size_;
}

bool FrameQueue::front_time(int64_t& t_ns) const {
  std::lock_guard<std::mutex> lock(mu_);
  if (size_ == 0) return false;
  t_ns = slots_[head_].t_ns;
  return true;
}

size_t FrameQueue::pending() const {
  std::lock_guard<std::mutex> lock(mu_);
  return size_;
}

void FrameQueue::close() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    closed_ = true;
  }
  cv_.notify_all();
}

uint64_t FrameQueue::dropped() const {
  std::lock_guard<std::mutex> lock(mu_);
  return dropped_;
}

}  // namespace stereoflow

#include "daemon/service/pair_queue.hpp"

#include <algorithm>
#include <utility>

namespace stereoflow {

PairQueue::PairQueue(size_t depth) : slots_(std::max<size_t>(depth, 1)) {}

bool PairQueue::push(const cv::Mat& left, const cv::Mat& right, const RectifiedPair& meta) {
  bool dropped = false;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (closed_) return true;
    if (size_ == slots_.size()) {
      head_ = (head_ + 1) % slots_.size();
      --size_;
      ++dropped_;
      dropped = true;
    }
    RectifiedPair& slot = slots_[(head_ + size_) % slots_.size()];
    left.copyTo(slot.left);  // reuses the slot's buffers when the size matches
    right.copyTo(slot.right);
    slot.t_left_ns = meta.t_left_ns;
    slot.t_right_ns = meta.t_right_ns;
    slot.left_sequence = meta.left_sequence;
    slot.right_sequence = meta.right_sequence;
    slot.capture_ns = meta.capture_ns;
    ++size_;
  }
  cv_.notify_one();
  return !dropped;
}

bool PairQueue::pop(RectifiedPair& out, std::chrono::milliseconds timeout) {
  std::unique_lock<std::mutex> lock(mu_);
  if (!cv_.wait_for(lock, timeout, [&] { return size_ > 0 || closed_; })) return false;
  if (closed_ || size_ == 0) return false;
  RectifiedPair& slot = slots_[head_];
  std::swap(slot.left, out.left);
  std::swap(slot.right, out.right);
  out.t_left_ns = slot.t_left_ns;
  out.t_right_ns = slot.t_right_ns;
  out.left_sequence = slot.left_sequence;
  out.right_sequence = slot.right_sequence;
  out.capture_ns = slot.capture_ns;
  head_ = (head_ + 1) % slots_.size();
  --size_;
  return true;
}

void PairQueue::close() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    closed_ = true;
  }
  cv_.notify_all();
}

uint64_t PairQueue::dropped() const {
  std::lock_guard<std::mutex> lock(mu_);
  return dropped_;
}

}  // namespace stereoflow

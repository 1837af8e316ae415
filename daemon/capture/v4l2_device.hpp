// The kernel boundary of the V4L2 camera: device node, ioctls, poll, mmap and the monotonic
// clock. V4l2Camera does everything else (negotiation, controls, streaming, sequence gaps,
// reconnects) through this interface, so tests drive it with a fake device and fake time.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>

namespace stereoflow {

/// One V4L2 device node plus the clock the camera's timeouts use. All calls return 0 (or a
/// documented positive value) on success and -errno on failure, as the kernel reports it.
class V4l2Device {
 public:
  virtual ~V4l2Device() = default;
  /// Resolves a configured path (/dev/videoN or a /dev/v4l/by-id|by-path symlink) to the
  /// character device node. Returns "" when it does not exist (camera unplugged).
  virtual std::string resolve(const std::string& path) = 0;
  /// Opens the node, non-blocking. 0 or -errno.
  virtual int open(const std::string& node) = 0;
  /// Closes the node (no-op when closed).
  virtual void close() = 0;
  /// ioctl(2), retried on EINTR. 0 or -errno.
  virtual int ioctl(unsigned long request, void* arg) = 0;
  /// Waits until a buffer can be dequeued: 1 ready, 0 timeout, -errno on error.
  virtual int wait_readable(std::chrono::milliseconds timeout) = 0;
  /// Maps a driver buffer (offset from VIDIOC_QUERYBUF). nullptr on failure.
  virtual void* mmap(size_t length, int64_t offset) = 0;
  virtual void munmap(void* address, size_t length) = 0;
  /// CLOCK_MONOTONIC, ns (the clock of V4L2 buffer timestamps).
  virtual int64_t now_ns() = 0;
  /// Sleeps until `t_ns` on the now_ns() clock.
  virtual void sleep_until(int64_t t_ns) = 0;
};

/// The real device: open(2), ioctl(2), poll(2), mmap(2), clock_nanosleep(2).
std::unique_ptr<V4l2Device> make_linux_v4l2_device();

}  // namespace stereoflow

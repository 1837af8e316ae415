#include "daemon/capture/v4l2_device.hpp"

#include "daemon/capture/start_clock.hpp"

#include <fcntl.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <filesystem>

namespace stereoflow {
namespace {

class LinuxV4l2Device final : public V4l2Device {
 public:
  ~LinuxV4l2Device() override { close(); }

  std::string resolve(const std::string& path) override {
    std::error_code ec;
    const auto node = std::filesystem::canonical(path, ec);
    if (ec) return {};
    struct stat st {};
    if (::stat(node.c_str(), &st) != 0 || !S_ISCHR(st.st_mode)) return {};
    return node.string();
  }

  int open(const std::string& node) override {
    close();
    fd_ = ::open(node.c_str(), O_RDWR | O_NONBLOCK | O_CLOEXEC);
    return fd_ < 0 ? -errno : 0;
  }

  void close() override {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }

  int ioctl(unsigned long request, void* arg) override {
    if (fd_ < 0) return -EBADF;
    int r;
    do {
      r = ::ioctl(fd_, request, arg);
    } while (r == -1 && errno == EINTR);
    return r == -1 ? -errno : 0;
  }

  int wait_readable(std::chrono::milliseconds timeout) override {
    if (fd_ < 0) return -EBADF;
    pollfd p{fd_, POLLIN, 0};
    const int r = ::poll(&p, 1, static_cast<int>(timeout.count()));
    if (r < 0) return errno == EINTR ? 0 : -errno;
    if (r == 0) return 0;
    if (p.revents & POLLIN) return 1;
    // uvcvideo reports POLLERR once the device is gone or the stream has stopped.
    return -EIO;
  }

  void* mmap(size_t length, int64_t offset) override {
    void* p = ::mmap(nullptr, length, PROT_READ | PROT_WRITE, MAP_SHARED, fd_,
                     static_cast<off_t>(offset));
    return p == MAP_FAILED ? nullptr : p;
  }

  void munmap(void* address, size_t length) override { ::munmap(address, length); }

  int64_t now_ns() override { return monotonic_now_ns(); }
  void sleep_until(int64_t t_ns) override { sleep_until_monotonic_ns(t_ns); }

 private:
  int fd_ = -1;
};

}  // namespace

std::unique_ptr<V4l2Device> make_linux_v4l2_device() { return std::make_unique<LinuxV4l2Device>(); }

}  // namespace stereoflow

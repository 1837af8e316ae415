// SystemdNotifier against a real AF_UNIX datagram socket that the test binds in a temporary
// directory and names in NOTIFY_SOCKET, as systemd does for a Type=notify service.
#include "daemon/service/sd_notify.hpp"

#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <cstddef>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <optional>
#include <string>

#include <gtest/gtest.h>

namespace stereoflow {
namespace {

class NotifySocket {
 public:
  // `abstract`: a Linux abstract socket ("@name"), which systemd also may hand out.
  explicit NotifySocket(bool abstract = false) {
    fd_ = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    const std::string tag =
        "sf_notify_" + std::to_string(::getpid()) + "_" + std::to_string(counter_++);
    socklen_t len;
    if (abstract) {
      env_ = "@" + tag;
      std::memcpy(addr.sun_path + 1, tag.data(), tag.size());
      len = static_cast<socklen_t>(offsetof(sockaddr_un, sun_path) + 1 + tag.size());
    } else {
      dir_ = std::filesystem::temp_directory_path() / tag;
      std::filesystem::create_directories(dir_);
      env_ = (dir_ / "notify").string();
      std::strncpy(addr.sun_path, env_.c_str(), sizeof addr.sun_path - 1);
      len = sizeof addr;
    }
    bound_ = ::bind(fd_, reinterpret_cast<sockaddr*>(&addr), len) == 0;
    timeval tv{2, 0};  // a lost datagram fails the test instead of hanging it
    ::setsockopt(fd_, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  }
  ~NotifySocket() {
    ::close(fd_);
    if (!dir_.empty()) std::filesystem::remove_all(dir_);
  }
  bool bound() const { return bound_; }
  const std::string& env() const { return env_; }
  std::optional<std::string> receive(int flags = 0) {
    char buf[4096];
    const ssize_t n = ::recv(fd_, buf, sizeof buf, flags);
    if (n < 0) return std::nullopt;
    return std::string(buf, static_cast<size_t>(n));
  }

 private:
  static inline int counter_ = 0;
  int fd_ = -1;
  bool bound_ = false;
  std::filesystem::path dir_;
  std::string env_;
};

class SdNotify : public ::testing::Test {
 protected:
  void SetUp() override {
    ::unsetenv("NOTIFY_SOCKET");
    ::unsetenv("WATCHDOG_USEC");
    ::unsetenv("WATCHDOG_PID");
  }
  void TearDown() override { SetUp(); }
};

TEST_F(SdNotify, SendsTheExactProtocolDatagrams) {
  NotifySocket sock;
  ASSERT_TRUE(sock.bound());
  ::setenv("NOTIFY_SOCKET", sock.env().c_str(), 1);
  SystemdNotifier n;
  EXPECT_TRUE(n.enabled());
  EXPECT_TRUE(n.ready());
  EXPECT_EQ(sock.receive(), "READY=1");
  EXPECT_TRUE(n.status("left 60.0 fps, right 59.9 fps\npairs 59.9/s"));
  EXPECT_EQ(sock.receive(), "STATUS=left 60.0 fps, right 59.9 fps pairs 59.9/s");
  EXPECT_TRUE(n.watchdog());
  EXPECT_EQ(sock.receive(), "WATCHDOG=1");
  EXPECT_TRUE(n.reloading());
  EXPECT_EQ(sock.receive(), "RELOADING=1");
  EXPECT_TRUE(n.stopping());
  EXPECT_EQ(sock.receive(), "STOPPING=1");
  // The environment is kept: later notifications still reach systemd.
  EXPECT_NE(std::getenv("NOTIFY_SOCKET"), nullptr);
}

TEST_F(SdNotify, AbstractSocketNamesWork) {
  NotifySocket sock(/*abstract=*/true);
  ASSERT_TRUE(sock.bound());
  ::setenv("NOTIFY_SOCKET", sock.env().c_str(), 1);
  SystemdNotifier n;
  EXPECT_TRUE(n.watchdog());
  EXPECT_EQ(sock.receive(), "WATCHDOG=1");
}

TEST_F(SdNotify, WithoutNotifySocketEverythingIsANoOp) {
  NotifySocket sock;
  SystemdNotifier n;
  EXPECT_FALSE(n.enabled());
  EXPECT_FALSE(n.ready());
  EXPECT_FALSE(n.watchdog());
  EXPECT_EQ(n.watchdog_interval().count(), 0);
  EXPECT_EQ(sock.receive(MSG_DONTWAIT), std::nullopt);
}

TEST_F(SdNotify, WatchdogIntervalComesFromWatchdogUsecForThisProcessOnly) {
  ::setenv("WATCHDOG_USEC", "5000000", 1);
  ::setenv("WATCHDOG_PID", std::to_string(::getpid()).c_str(), 1);
  EXPECT_EQ(SystemdNotifier().watchdog_interval(), std::chrono::seconds(5));
  // Meant for another process (e.g. inherited by a child): not ours to feed.
  ::setenv("WATCHDOG_PID", std::to_string(::getpid() + 1).c_str(), 1);
  EXPECT_EQ(SystemdNotifier().watchdog_interval().count(), 0);
  ::unsetenv("WATCHDOG_PID");
  ::setenv("WATCHDOG_USEC", "250000", 1);
  EXPECT_EQ(SystemdNotifier().watchdog_interval(), std::chrono::milliseconds(250));
}

}  // namespace
}  // namespace stereoflow

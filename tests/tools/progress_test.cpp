#include "daemon/tools/progress.hpp"

#include <fcntl.h>
#include <stdlib.h>
#include <unistd.h>

#include <cstdio>
#include <string>

#include <gtest/gtest.h>

namespace stereoflow {
namespace {

std::string read_all(std::FILE* f) {
  std::rewind(f);
  std::string s;
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) s.append(buf, n);
  return s;
}

// Into a file (a log, a pipe): plain lines, one per tenth of the run, no carriage return.
TEST(Progress, WritesPlainLinesWhenNotATerminal) {
  std::FILE* f = std::tmpfile();
  ASSERT_NE(f, nullptr);
  {
    Progress p("stereoflow-run", "frames", f);
    EXPECT_FALSE(p.terminal());
    for (int i = 1; i <= 200; ++i) p.update(i, 200);
  }
  const std::string s = read_all(f);
  std::fclose(f);
  EXPECT_EQ(s.find('\r'), std::string::npos) << s;
  size_t lines = 0;
  for (char c : s) lines += c == '\n';
  EXPECT_EQ(lines, 10u) << s;
  EXPECT_NE(s.find("stereoflow-run: 20/200 frames\n"), std::string::npos) << s;
  EXPECT_NE(s.find("stereoflow-run: 200/200 frames\n"), std::string::npos) << s;
}

// On a terminal (a pseudo-terminal here): one line rewritten in place, ended once.
TEST(Progress, RewritesOneLineOnATerminal) {
  const int master = ::posix_openpt(O_RDWR | O_NOCTTY);
  ASSERT_GE(master, 0);
  ASSERT_EQ(::grantpt(master), 0);
  ASSERT_EQ(::unlockpt(master), 0);
  const int slave = ::open(::ptsname(master), O_RDWR | O_NOCTTY);
  ASSERT_GE(slave, 0);
  std::FILE* f = ::fdopen(slave, "w");
  ASSERT_NE(f, nullptr);
  {
    Progress p("sim", "frames", f);
    EXPECT_TRUE(p.terminal());
    for (int i = 1; i <= 3; ++i) p.update(i, 3);
  }
  std::fclose(f);
  std::string s;
  char buf[1024];
  ssize_t n;
  ::fcntl(master, F_SETFL, O_NONBLOCK);
  while ((n = ::read(master, buf, sizeof buf)) > 0) s.append(buf, static_cast<size_t>(n));
  ::close(master);
  EXPECT_NE(s.find("\rsim: 1/3 frames\rsim: 2/3 frames\rsim: 3/3 frames"), std::string::npos) << s;
  size_t lines = 0;
  for (char c : s) lines += c == '\n';
  EXPECT_EQ(lines, 1u) << s;
}

}  // namespace
}  // namespace stereoflow

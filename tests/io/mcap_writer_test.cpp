// The MCAP writer's file, read back by the layout of the MCAP specification (docs/formats.md,
// "MCAP export"): magic at both ends, header first, chunks whose CRC and message indexes hold,
// a data end whose CRC covers the data section, a summary reached from the footer whose
// offsets, statistics and CRC agree with the records. Independent readers check the same files
// in tests/tools/mcap_export_test.cpp.
#include "daemon/io/mcap_writer.hpp"

#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include <gtest/gtest.h>

namespace stereoflow {
namespace {
namespace fs = std::filesystem;

uint64_t le(const std::string& b, size_t at, int n) {
  uint64_t v = 0;
  for (int i = 0; i < n; ++i) v |= uint64_t(static_cast<unsigned char>(b[at + i])) << (8 * i);
  return v;
}

struct Record {
  uint8_t op;
  size_t at;       // offset of the opcode
  size_t content;  // offset of the content
  uint64_t length;
};

std::vector<Record> walk(const std::string& b, size_t from, size_t to) {
  std::vector<Record> out;
  for (size_t at = from; at < to;) {
    const uint64_t len = le(b, at + 1, 8);
    out.push_back({static_cast<uint8_t>(b[at]), at, at + 9, len});
    at += 9 + len;
    EXPECT_LE(at, to) << "a record runs past its section";
  }
  return out;
}

TEST(Crc32, MatchesTheStandardCheckValueAndContinues) {
  EXPECT_EQ(crc32_update(0, "123456789"), 0xCBF43926u);
  EXPECT_EQ(crc32_update(crc32_update(0, "1234"), "56789"), 0xCBF43926u);
  EXPECT_EQ(crc32_update(0, ""), 0u);
}

class McapWriterTest : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = fs::temp_directory_path() /
            ("sf_mcap_" + std::to_string(::getpid()) + "_" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name() + ".mcap");
  }
  void TearDown() override { fs::remove(path_); }
  std::string read() const {
    std::ifstream in(path_, std::ios::binary);
    std::ostringstream s;
    s << in.rdbuf();
    return s.str();
  }
  fs::path path_;
};

TEST_F(McapWriterTest, FileHasTheSpecifiedLayout) {
  McapWriter::Options o;
  o.chunk_bytes = 2000;  // many chunks
  std::map<uint16_t, int> sent;
  {
    McapWriter w(path_, o);
    const uint16_t s1 = w.add_schema("a.A", "protobuf", "descriptor bytes");
    const uint16_t s2 = w.add_schema("b.B", "jsonschema", "{}");
    EXPECT_EQ(s1, 1);
    EXPECT_EQ(s2, 2);
    const uint16_t c0 = w.add_channel(s1, "/a", "protobuf", {{"k", "v"}});
    const uint16_t c1 = w.add_channel(s2, "/b", "json");
    for (int i = 0; i < 300; ++i) {
      const uint16_t c = i % 3 == 0 ? c1 : c0;
      const std::string data(static_cast<size_t>(10 + i % 50), static_cast<char>('a' + i % 26));
      w.write(c, static_cast<uint32_t>(i), 1000 + 10 * static_cast<uint64_t>(i), 5, data);
      ++sent[c];
    }
    w.close();
    EXPECT_EQ(w.message_count(), 300u);
    EXPECT_GT(w.chunk_count(), 5u);
  }
  const std::string b = read();
  const char magic[] = "\x89MCAP0\r\n";
  ASSERT_GT(b.size(), 16u);
  EXPECT_EQ(b.compare(0, 8, magic, 8), 0);
  EXPECT_EQ(b.compare(b.size() - 8, 8, magic, 8), 0);

  // Footer: the last record before the magic, 20 bytes of content.
  const size_t footer = b.size() - 8 - 9 - 20;
  ASSERT_EQ(static_cast<uint8_t>(b[footer]), 0x02);
  const uint64_t summary_start = le(b, footer + 9, 8);
  const uint64_t summary_offset_start = le(b, footer + 17, 8);
  const uint32_t summary_crc = static_cast<uint32_t>(le(b, footer + 25, 4));
  EXPECT_EQ(crc32_update(0, std::string_view(b).substr(summary_start, footer + 25 - summary_start)),
            summary_crc);

  // The data section: header first, data end last, with the CRC of everything before it.
  const auto data = walk(b, 8, summary_start);
  ASSERT_GE(data.size(), 3u);
  EXPECT_EQ(data.front().op, 0x01);
  ASSERT_EQ(data.back().op, 0x0F);
  EXPECT_EQ(le(b, data.back().content, 4),
            crc32_update(0, std::string_view(b).substr(0, data.back().at)));

  // Every chunk: its CRC, then one message index per channel in it, each entry pointing at a
  // message record of that channel and log time.
  int messages = 0, chunks = 0;
  std::map<size_t, size_t> chunk_at;  // chunk offset -> index in `data`
  for (size_t k = 0; k < data.size(); ++k) {
    if (data[k].op != 0x06) continue;
    ++chunks;
    chunk_at[data[k].at] = k;
    const size_t c = data[k].content;
    const uint64_t size = le(b, c + 16, 8);
    const uint32_t crc = static_cast<uint32_t>(le(b, c + 24, 4));
    const uint64_t comp_len = le(b, c + 28, 4);
    EXPECT_EQ(comp_len, 0u) << "uncompressed chunks";
    const size_t rec = c + 32 + 8;
    EXPECT_EQ(le(b, c + 32, 8), size);
    EXPECT_EQ(crc32_update(0, std::string_view(b).substr(rec, size)), crc);
    const std::string records = b.substr(rec, size);
    for (size_t j = k + 1; j < data.size() && data[j].op == 0x07; ++j) {
      const size_t m = data[j].content;
      const uint16_t channel = static_cast<uint16_t>(le(b, m, 2));
      const uint64_t n = le(b, m + 2, 4) / 16;
      for (uint64_t e = 0; e < n; ++e) {
        const uint64_t t = le(b, m + 6 + 16 * e, 8);
        const uint64_t off = le(b, m + 14 + 16 * e, 8);
        ASSERT_LT(off, records.size());
        EXPECT_EQ(static_cast<uint8_t>(records[off]), 0x05);
        EXPECT_EQ(le(records, off + 9, 2), channel);
        EXPECT_EQ(le(records, off + 15, 8), t);
        ++messages;
      }
    }
  }
  EXPECT_EQ(messages, 300);

  // The summary: groups by opcode, as the summary offsets say; statistics; chunk indexes.
  const auto summary = walk(b, summary_start, summary_offset_start);
  const auto offsets = walk(b, summary_offset_start, footer);
  ASSERT_EQ(offsets.size(), 4u);  // schemas, channels, statistics, chunk indexes
  for (const auto& o : offsets) {
    ASSERT_EQ(o.op, 0x0E);
    const uint8_t group = static_cast<uint8_t>(b[o.content]);
    const uint64_t start = le(b, o.content + 1, 8), length = le(b, o.content + 9, 8);
    for (const auto& r : walk(b, start, start + length)) EXPECT_EQ(r.op, group);
  }
  int chunk_indexes = 0;
  for (const auto& r : summary) {
    if (r.op == 0x0B) {
      EXPECT_EQ(le(b, r.content, 8), 300u);     // messages
      EXPECT_EQ(le(b, r.content + 8, 2), 2u);   // schemas
      EXPECT_EQ(le(b, r.content + 10, 4), 2u);  // channels
      EXPECT_EQ(le(b, r.content + 22, 4), static_cast<uint64_t>(chunks));
      EXPECT_EQ(le(b, r.content + 26, 8), 1000u);
      EXPECT_EQ(le(b, r.content + 34, 8), 1000u + 10 * 299);
      const size_t map = r.content + 42;
      ASSERT_EQ(le(b, map, 4), 20u);
      for (int e = 0; e < 2; ++e) {
        const uint16_t ch = static_cast<uint16_t>(le(b, map + 4 + 10 * e, 2));
        EXPECT_EQ(le(b, map + 6 + 10 * e, 8), static_cast<uint64_t>(sent[ch]));
      }
    } else if (r.op == 0x08) {
      ++chunk_indexes;
      const uint64_t at = le(b, r.content + 16, 8);
      ASSERT_TRUE(chunk_at.count(at)) << "a chunk index points at no chunk";
      EXPECT_EQ(le(b, r.content + 24, 8), 9 + data[chunk_at[at]].length);
    }
  }
  EXPECT_EQ(chunk_indexes, chunks);
}

TEST_F(McapWriterTest, RefusesMessagesOnUnknownChannelsAndUnwritablePaths) {
  McapWriter w(path_);
  EXPECT_THROW(w.write(0, 0, 0, 0, "x"), std::runtime_error);
  EXPECT_THROW(w.add_channel(3, "/x", "json"), std::runtime_error);
  w.close();
  EXPECT_THROW(McapWriter(fs::path("/nonexistent-dir/x.mcap")), std::runtime_error);
}

}  // namespace
}  // namespace stereoflow

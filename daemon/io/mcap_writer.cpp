#include "daemon/io/mcap_writer.hpp"

#include <algorithm>
#include <array>
#include <limits>
#include <stdexcept>
#include <tuple>

namespace stereoflow {
namespace {

constexpr char kMagic[] = {'\x89', 'M', 'C', 'A', 'P', '0', '\r', '\n'};
enum Op : uint8_t {
  kHeader = 0x01,
  kFooter = 0x02,
  kSchema = 0x03,
  kChannel = 0x04,
  kMessage = 0x05,
  kChunk = 0x06,
  kMessageIndex = 0x07,
  kChunkIndex = 0x08,
  kStatistics = 0x0B,
  kSummaryOffset = 0x0E,
  kDataEnd = 0x0F,
};

// Little-endian serialisation of the MCAP field types into a byte string.
class Bytes {
 public:
  explicit Bytes(std::string& out) : out_(out) {}
  Bytes& u8(uint8_t v) {
    out_.push_back(static_cast<char>(v));
    return *this;
  }
  Bytes& u16(uint16_t v) { return le(v, 2); }
  Bytes& u32(uint32_t v) { return le(v, 4); }
  Bytes& u64(uint64_t v) { return le(v, 8); }
  Bytes& str(std::string_view s) {
    u32(static_cast<uint32_t>(s.size()));
    out_.append(s);
    return *this;
  }
  Bytes& raw(std::string_view s) {
    out_.append(s);
    return *this;
  }
  Bytes& string_map(const std::map<std::string, std::string>& m) {
    size_t len = 0;
    for (const auto& [k, v] : m) len += 8 + k.size() + v.size();
    u32(static_cast<uint32_t>(len));
    for (const auto& [k, v] : m) str(k).str(v);
    return *this;
  }
  Bytes& u16_u64_map(const std::map<uint16_t, uint64_t>& m) {
    u32(static_cast<uint32_t>(m.size() * 10));
    for (const auto& [k, v] : m) u16(k).u64(v);
    return *this;
  }

 private:
  Bytes& le(uint64_t v, int n) {
    for (int i = 0; i < n; ++i) out_.push_back(static_cast<char>((v >> (8 * i)) & 0xFF));
    return *this;
  }
  std::string& out_;
};

// <opcode><uint64 length><content>
std::string record(uint8_t op, const std::string& content) {
  std::string r;
  Bytes(r).u8(op).u64(content.size()).raw(content);
  return r;
}

const std::array<uint32_t, 256>& crc_table() {
  static const std::array<uint32_t, 256> table = [] {
    std::array<uint32_t, 256> t{};
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[i] = c;
    }
    return t;
  }();
  return table;
}

}  // namespace

uint32_t crc32_update(uint32_t crc, std::string_view data) {
  const auto& t = crc_table();
  uint32_t c = crc ^ 0xFFFFFFFFu;
  for (unsigned char b : data) c = t[(c ^ b) & 0xFF] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

McapWriter::McapWriter(const std::filesystem::path& path, Options options)
    : path_(path), options_(std::move(options)) {
  out_.open(path_, std::ios::binary | std::ios::trunc);
  if (!out_) throw std::runtime_error(path_.string() + ": cannot open for writing");
  put(std::string(kMagic, sizeof(kMagic)));
  std::string header;
  Bytes(header).str(options_.profile).str(options_.library);
  put(record(kHeader, header));
}

McapWriter::~McapWriter() {
  if (!closed_) {
    try {
      close();
    } catch (...) {
    }
  }
}

void McapWriter::put(const std::string& bytes) {
  out_.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!out_) throw std::runtime_error(path_.string() + ": write failed");
  offset_ += bytes.size();
  data_crc_ = crc32_update(data_crc_, bytes);
}

std::string McapWriter::schema_record(const Schema& s) {
  std::string c;
  Bytes(c).u16(s.id).str(s.name).str(s.encoding).str(s.data);
  return record(kSchema, c);
}

std::string McapWriter::channel_record(const Channel& ch) {
  std::string c;
  Bytes(c).u16(ch.id).u16(ch.schema_id).str(ch.topic).str(ch.encoding).string_map(ch.metadata);
  return record(kChannel, c);
}

uint16_t McapWriter::add_schema(std::string_view name, std::string_view encoding,
                                std::string_view data) {
  if (schemas_.size() >= std::numeric_limits<uint16_t>::max())
    throw std::runtime_error(path_.string() + ": too many schemas");
  Schema s{static_cast<uint16_t>(schemas_.size() + 1), std::string(name), std::string(encoding),
           std::string(data)};
  put(schema_record(s));
  schemas_.push_back(std::move(s));
  return schemas_.back().id;
}

uint16_t McapWriter::add_channel(uint16_t schema_id, std::string_view topic,
                                 std::string_view message_encoding,
                                 const std::map<std::string, std::string>& metadata) {
  if (schema_id > schemas_.size())
    throw std::runtime_error(path_.string() + ": channel " + std::string(topic) +
                             " refers to an unknown schema");
  if (channels_.size() > std::numeric_limits<uint16_t>::max())
    throw std::runtime_error(path_.string() + ": too many channels");
  Channel ch{static_cast<uint16_t>(channels_.size()), schema_id, std::string(topic),
             std::string(message_encoding), metadata};
  put(channel_record(ch));
  channels_.push_back(std::move(ch));
  return channels_.back().id;
}

void McapWriter::write(uint16_t channel_id, uint32_t sequence, uint64_t log_time_ns,
                       uint64_t publish_time_ns, std::string_view data) {
  if (closed_) throw std::runtime_error(path_.string() + ": write after close");
  if (channel_id >= channels_.size())
    throw std::runtime_error(path_.string() + ": message on unknown channel " +
                             std::to_string(channel_id));
  if (chunk_messages_.empty()) {
    chunk_start_ns_ = chunk_end_ns_ = log_time_ns;
  } else {
    chunk_start_ns_ = std::min(chunk_start_ns_, log_time_ns);
    chunk_end_ns_ = std::max(chunk_end_ns_, log_time_ns);
  }
  if (message_count_ == 0) {
    first_ns_ = last_ns_ = log_time_ns;
  } else {
    first_ns_ = std::min(first_ns_, log_time_ns);
    last_ns_ = std::max(last_ns_, log_time_ns);
  }
  chunk_messages_[channel_id].emplace_back(log_time_ns, chunk_.size());
  Bytes(chunk_).u8(kMessage).u64(2 + 4 + 8 + 8 + data.size());
  Bytes(chunk_).u16(channel_id).u32(sequence).u64(log_time_ns).u64(publish_time_ns).raw(data);
  ++message_count_;
  ++channel_counts_[channel_id];
  if (chunk_.size() >= options_.chunk_bytes) flush_chunk();
}

void McapWriter::flush_chunk() {
  if (chunk_messages_.empty()) return;
  ChunkIndex index{chunk_start_ns_, chunk_end_ns_, offset_, 0, {}, 0, chunk_.size()};
  std::string content;
  Bytes(content)
      .u64(chunk_start_ns_)
      .u64(chunk_end_ns_)
      .u64(chunk_.size())
      .u32(crc32_update(0, chunk_))
      .str("")
      .u64(chunk_.size())
      .raw(chunk_);
  const std::string chunk = record(kChunk, content);
  put(chunk);
  index.length = chunk.size();
  const uint64_t index_start = offset_;
  for (const auto& [channel, entries] : chunk_messages_) {
    std::string c;
    Bytes b(c);
    b.u16(channel).u32(static_cast<uint32_t>(entries.size() * 16));
    for (const auto& [t, pos] : entries) b.u64(t).u64(pos);
    index.index_offsets[channel] = offset_;
    put(record(kMessageIndex, c));
  }
  index.index_length = offset_ - index_start;
  chunk_index_.push_back(std::move(index));
  chunk_.clear();
  chunk_messages_.clear();
}

void McapWriter::close() {
  if (closed_) return;
  flush_chunk();
  {
    std::string c;
    Bytes(c).u32(data_crc_);
    const std::string data_end = record(kDataEnd, c);
    out_.write(data_end.data(), static_cast<std::streamsize>(data_end.size()));
    offset_ += data_end.size();
  }
  // The summary, grouped by opcode, and one summary offset per group.
  const uint64_t summary_start = offset_;
  std::string summary;
  std::vector<std::tuple<uint8_t, uint64_t, uint64_t>> groups;
  auto group = [&](uint8_t op, const std::string& records) {
    if (records.empty()) return;
    groups.emplace_back(op, summary_start + summary.size(), records.size());
    summary += records;
  };
  std::string schemas, channels, chunks, stats;
  for (const auto& s : schemas_) schemas += schema_record(s);
  for (const auto& ch : channels_) channels += channel_record(ch);
  {
    std::string c;
    Bytes(c)
        .u64(message_count_)
        .u16(static_cast<uint16_t>(schemas_.size()))
        .u32(static_cast<uint32_t>(channels_.size()))
        .u32(0)
        .u32(0)
        .u32(chunk_count())
        .u64(first_ns_)
        .u64(last_ns_)
        .u16_u64_map(channel_counts_);
    stats = record(kStatistics, c);
  }
  for (const auto& ci : chunk_index_) {
    std::string c;
    Bytes(c)
        .u64(ci.start_ns)
        .u64(ci.end_ns)
        .u64(ci.offset)
        .u64(ci.length)
        .u16_u64_map(ci.index_offsets)
        .u64(ci.index_length)
        .str("")
        .u64(ci.size)
        .u64(ci.size);
    chunks += record(kChunkIndex, c);
  }
  group(kSchema, schemas);
  group(kChannel, channels);
  group(kStatistics, stats);
  group(kChunkIndex, chunks);
  const uint64_t summary_offset_start = summary_start + summary.size();
  for (const auto& [op, start, length] : groups) {
    std::string c;
    Bytes(c).u8(op).u64(start).u64(length);
    summary += record(kSummaryOffset, c);
  }
  std::string footer;
  Bytes(footer).u8(kFooter).u64(20).u64(summary_start).u64(summary_offset_start);
  const uint32_t summary_crc = crc32_update(crc32_update(0, summary), footer);
  Bytes(footer).u32(summary_crc);
  summary += footer;
  summary.append(kMagic, sizeof(kMagic));
  out_.write(summary.data(), static_cast<std::streamsize>(summary.size()));
  out_.close();
  closed_ = true;
  if (!out_) throw std::runtime_error(path_.string() + ": write failed");
}

}  // namespace stereoflow

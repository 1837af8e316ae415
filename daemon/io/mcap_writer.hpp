// An MCAP file writer (docs/formats.md, "MCAP export"): schemas, channels and messages in
// chunks with message indexes, and a summary (schemas, channels, statistics, chunk indexes,
// summary offsets) so that indexed readers open a large file without scanning it. Chunks are
// stored uncompressed. Errors (a file that cannot be written, a message on an unknown channel,
// more than 65535 schemas or channels) throw std::runtime_error naming the file.
#pragma once

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <string_view>
#include <vector>

namespace stereoflow {

class McapWriter {
 public:
  struct Options {
    std::string profile;                 // "" or a well-known profile
    std::string library = "stereoflow";  // the writer's name, for debugging
    size_t chunk_bytes = 4 << 20;        // a chunk is closed once its records reach this size
  };
  McapWriter(const std::filesystem::path& path, Options options);
  McapWriter(const std::filesystem::path& path) : McapWriter(path, Options{}) {}
  ~McapWriter();  // closes the file if close() was not called (errors are then swallowed)
  McapWriter(const McapWriter&) = delete;
  McapWriter& operator=(const McapWriter&) = delete;

  /// A schema: name (e.g. "foxglove.RawImage"), encoding ("protobuf", "jsonschema"), its data
  /// (a serialized FileDescriptorSet for protobuf). Returns its id (1, 2, ...).
  uint16_t add_schema(std::string_view name, std::string_view encoding, std::string_view data);
  /// A channel on `topic` with messages in `message_encoding` ("protobuf", "json"); schema 0:
  /// none. Returns its id (0, 1, ...).
  uint16_t add_channel(uint16_t schema_id, std::string_view topic,
                       std::string_view message_encoding,
                       const std::map<std::string, std::string>& metadata = {});
  /// One message; times in ns of the recording's clock.
  void write(uint16_t channel_id, uint32_t sequence, uint64_t log_time_ns, uint64_t publish_time_ns,
             std::string_view data);
  /// Writes the last chunk, the data end, the summary and the footer; the file is complete.
  void close();

  uint64_t message_count() const { return message_count_; }
  uint32_t chunk_count() const { return static_cast<uint32_t>(chunk_index_.size()); }

 private:
  struct Schema {
    uint16_t id;
    std::string name, encoding, data;
  };
  struct Channel {
    uint16_t id, schema_id;
    std::string topic, encoding;
    std::map<std::string, std::string> metadata;
  };
  struct ChunkIndex {
    uint64_t start_ns, end_ns, offset, length;
    std::map<uint16_t, uint64_t> index_offsets;
    uint64_t index_length, size;
  };

  void put(const std::string& bytes);  // to the file, counting the offset and the data CRC
  void flush_chunk();
  static std::string schema_record(const Schema& s);
  static std::string channel_record(const Channel& c);

  std::filesystem::path path_;
  Options options_;
  std::ofstream out_;
  uint64_t offset_ = 0;
  uint32_t data_crc_ = 0;  // running CRC32 state of the data section
  bool closed_ = false;

  std::vector<Schema> schemas_;
  std::vector<Channel> channels_;
  std::string chunk_;  // the open chunk's records
  uint64_t chunk_start_ns_ = 0, chunk_end_ns_ = 0;
  std::map<uint16_t, std::vector<std::pair<uint64_t, uint64_t>>> chunk_messages_;
  std::vector<ChunkIndex> chunk_index_;
  std::map<uint16_t, uint64_t> channel_counts_;
  uint64_t message_count_ = 0, first_ns_ = 0, last_ns_ = 0;
};

/// CRC-32 (ISO-HDLC, as zlib's crc32): `crc32_update(0, data)` is the checksum of `data`;
/// feeding a previous result continues it.
uint32_t crc32_update(uint32_t crc, std::string_view data);

}  // namespace stereoflow

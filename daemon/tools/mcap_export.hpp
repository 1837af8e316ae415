// A sequence directory (and optionally a results directory) as one MCAP file for Foxglove and
// other MCAP tools (docs/formats.md, "MCAP export"): both cameras' frames, their calibrations,
// the camera transforms, the control requests, and the flow results, with log times from the
// capture clock.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <string>

namespace stereoflow {

struct McapExportOptions {
  std::filesystem::path results_dir;  ///< a stereoflow-run OUT directory; empty: none
  bool raw_images = false;            ///< foxglove.RawImage (mono8) instead of the files as
                                      ///< foxglove.CompressedImage (png/jpeg, not re-encoded)
  size_t chunk_bytes = 4 << 20;
};

struct McapExportStats {
  uint64_t messages = 0;
  uint32_t chunks = 0;
  std::map<std::string, uint64_t> per_topic;
};

/// Writes `out` from the sequence `seq`. `progress(done, total)` is called per frame pair when
/// given. Throws InputError for a bad sequence or results directory, std::runtime_error when
/// the file cannot be written.
McapExportStats export_mcap(const std::filesystem::path& seq, const std::filesystem::path& out,
                            const McapExportOptions& options,
                            const std::function<void(int64_t, int64_t)>& progress = {});

/// A YAML node as JSON text (maps, sequences, scalars; numbers and booleans unquoted).
std::string yaml_to_json(const std::string& yaml_text);

}  // namespace stereoflow

// The pouring pipeline's part of the YAML config (the file the daemon reads and
// stereoflow-run --config takes): sections `pipeline`, `summary` and `roi`. Every key is
// documented in docs/configuration.md; unknown keys are errors, missing keys keep defaults.
#pragma once

#include <filesystem>
#include <string>

#include <yaml-cpp/yaml.h>

#include "daemon/core/pouring_pipeline.hpp"
#include "daemon/core/roi.hpp"

namespace stereoflow {

/// What the pipeline sections of a config file hold.
struct PipelineConfig {
  PouringParams pouring;
  Roi roi;  ///< static ROI (world frame); planners' SetRoi replaces it, ClearRoi returns to it
};

/// Top-level keys the daemon owns (cameras, api, service, ...): parsed by the daemon and
/// accepted here without inspection so one file serves both.
extern const char* const kDaemonConfigSections[];

/// Parses `pipeline`, `summary` and `roi` from a config root. `pipeline.preset` (default |
/// paper) selects the base values that the other keys override. Other top-level keys must be
/// daemon sections. Throws InputError naming file, line and key path.
PipelineConfig parse_pipeline_config(const YAML::Node& root, const std::string& file);

/// Loads a config file and parses its pipeline part.
PipelineConfig load_pipeline_config(const std::filesystem::path& path);

/// Loads a YAML file with parse errors reported as InputError (file:line).
YAML::Node load_yaml(const std::filesystem::path& path);

/// Sets one tunable by its dotted key path, e.g. "pipeline.stereo.match_threshold" = "20",
/// with the same checks as the file (runtime SetParams). Throws InputError naming the key.
void set_pipeline_param(PipelineConfig& cfg, const std::string& key, const std::string& value);

}  // namespace stereoflow

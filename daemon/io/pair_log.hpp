// SEQ/pairs.csv: the stereo pairs the daemon formed while it recorded (which right frame each
// left frame went with). Its pairing depends on arrival times under load (StereoPairer::expire),
// which the frames alone do not tell; `stereoflow-run` follows this file to pair as it did.
#pragma once

#include <filesystem>
#include <vector>

#include "daemon/core/stereo_pairer.hpp"

namespace stereoflow {

/// Reads pairs.csv (t_left_ns,t_right_ns; t_right_ns empty when unpaired). t_left_ns must
/// increase. Throws InputError naming file and line.
std::vector<StereoPairer::Decision> load_pair_log(const std::filesystem::path& path);

/// Writes `pairs` in the same format. Throws InputError when the file cannot be written.
void save_pair_log(const std::filesystem::path& path,
                   const std::vector<StereoPairer::Decision>& pairs);

}  // namespace stereoflow

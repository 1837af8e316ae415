// libFuzzer target: any bytes as the configuration file. The loader must either return a
// configuration or throw ConfigError with at least one message; nothing else may escape.
#include <cstdint>
#include <cstdlib>
#include <string>

#include "daemon/service/daemon_config.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const stereoflow::DaemonConfig c = stereoflow::parse_daemon_config(text, "fuzz.yaml");
    // What parsed must survive the round trip through the effective YAML.
    stereoflow::parse_daemon_config(stereoflow::daemon_config_yaml(c), "effective.yaml");
  } catch (const stereoflow::ConfigError& e) {
    if (e.errors().empty()) std::abort();
  }
  return 0;
}

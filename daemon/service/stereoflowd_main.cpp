// stereoflowd: the stereo perception daemon. Owns the two cameras, runs the pouring pipeline
// and serves results and control over ZeroMQ (docs/protocol.md).
#include <signal.h>

#include <cstdio>
#include <filesystem>
#include <string>

#include <CLI/CLI.hpp>
#include <zmq.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/service/daemon_config.hpp"
#include "daemon/service/log.hpp"
#include "daemon/service/sd_notify.hpp"
#include "daemon/service/service.hpp"

namespace {

constexpr const char* kDefaultConfig = "/etc/stereoflow/stereoflowd.yaml";

int check_config(const std::string& path) {
  try {
    stereoflow::load_daemon_config(path);
  } catch (const stereoflow::ConfigError& e) {
    for (const auto& line : e.errors()) std::fprintf(stdout, "%s\n", line.c_str());
    std::fprintf(stdout, "%zu error%s\n", e.errors().size(), e.errors().size() == 1 ? "" : "s");
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stdout, "%s: %s\n1 error\n", path.c_str(), e.what());
    return 2;
  }
  std::fprintf(stdout, "%s: OK\n", path.c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace stereoflow;
  CLI::App app{
      "stereoflowd: real-time stereo perception of pouring flows.\n"
      "Captures two cameras (V4L2, a recorded sequence or the synthetic pouring scene), detects\n"
      "the flow in each, matches it in stereo and publishes 3D flow points and a flow summary\n"
      "over ZeroMQ (PUB topics flow, flow.summary, status), with a control socket for the ROI,\n"
      "the camera pose, parameters, pause and recording (see docs/protocol.md).\n"
      "Without a configuration file it runs the synthetic scene on tcp://127.0.0.1:5555/5556.\n"
      "Signals: SIGHUP reloads the tunables from the configuration file, SIGTERM/SIGINT stop.\n"
      "Exit status: 0 after a clean stop, 1 on a runtime failure, 2 on a bad configuration."};
  std::string config_path;
  std::string check_path;
  std::string level;
  app.add_option(
      "-c,--config", config_path,
      std::string("configuration file (YAML; default ") + kDefaultConfig + " when it exists)");
  app.add_option(
      "--check-config", check_path,
      "validate FILE, print OK or every error (file:line: key.path: message), exit 0 or 2");
  app.add_option("--log-level", level,
                 "error|warning|notice|info|debug; overrides service.log_level");
  app.set_version_flag("--version", STEREOFLOW_VERSION);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }

  if (!check_path.empty()) return check_config(check_path);

  // Signals are taken synchronously by this thread; every thread started later inherits the mask.
  sigset_t sigs;
  sigemptyset(&sigs);
  sigaddset(&sigs, SIGHUP);
  sigaddset(&sigs, SIGTERM);
  sigaddset(&sigs, SIGINT);
  pthread_sigmask(SIG_BLOCK, &sigs, nullptr);
  signal(SIGPIPE, SIG_IGN);
  // A file-size limit (LimitFSIZE=, ulimit -f) fails the write with EFBIG, which the recorder
  // reports, instead of killing the daemon.
  signal(SIGXFSZ, SIG_IGN);

  std::error_code ec;
  if (config_path.empty() && std::filesystem::exists(kDefaultConfig, ec))
    config_path = kDefaultConfig;
  DaemonConfig config;
  try {
    config = config_path.empty() ? parse_daemon_config("", "(defaults)")
                                 : load_daemon_config(config_path);
  } catch (const ConfigError& e) {
    for (const auto& line : e.errors()) log_line(LogLevel::kError, line);
    return 2;
  } catch (const std::exception& e) {
    log_line(LogLevel::kError, config_path + ": " + e.what());
    return 2;
  }
  if (!level.empty() && !parse_log_level(level, config.service.log_level)) {
    log_line(LogLevel::kError,
             "--log-level: expected error, warning, notice, info or debug, got '" + level + "'");
    return 2;
  }
  set_log_level(config.service.log_level);

  SystemdNotifier notifier;
  std::unique_ptr<Service> service;
  try {
    service = std::make_unique<Service>(config, &notifier);
    service->start();
  } catch (const InputError& e) {
    log_line(LogLevel::kError, e.what());
    return 1;
  } catch (const zmq::error_t& e) {
    log_line(LogLevel::kError, std::string("cannot open the sockets: ") + e.what());
    return 1;
  } catch (const std::exception& e) {
    log_line(LogLevel::kError, e.what());
    return 1;
  }
  logf(LogLevel::kInfo, "stereoflowd %s running (config %s)", STEREOFLOW_VERSION,
       config_path.empty() ? "defaults" : config_path.c_str());

  for (;;) {
    int sig = 0;
    if (sigwait(&sigs, &sig) != 0) continue;
    if (sig == SIGHUP) {
      if (config_path.empty()) {
        log_line(LogLevel::kWarning, "SIGHUP: no configuration file to reload");
        continue;
      }
      notifier.reloading();
      // A file that cannot be loaded leaves the running configuration in force; the status
      // says why (Status.reload_error).
      try {
        service->reload(load_daemon_config(config_path));
      } catch (const ConfigError& e) {
        for (const auto& line : e.errors()) log_line(LogLevel::kError, "reload: " + line);
        log_line(LogLevel::kError, "reload: the configuration has errors; keeping the running one");
        service->state().set_reload_error(e.what());
      } catch (const std::exception& e) {
        log_line(LogLevel::kError,
                 std::string("reload: ") + e.what() + "; keeping the running configuration");
        service->state().set_reload_error(e.what());
      }
      notifier.ready();
      continue;
    }
    log_line(LogLevel::kInfo, sig == SIGTERM ? "SIGTERM: stopping" : "SIGINT: stopping");
    break;
  }
  notifier.stopping();
  service->stop();
  service.reset();
  log_line(LogLevel::kInfo, "stopped");
  return 0;
}

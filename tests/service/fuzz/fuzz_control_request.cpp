// libFuzzer target: any bytes on the control socket. The handler must answer every input with
// a decodable Reply, never crash, and keep the shared state usable.
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>

#include "daemon/service/control_handler.hpp"
#include "daemon/service/log.hpp"
#include "daemon/service/service.hpp"

namespace {

struct Fixture {
  Fixture() {
    root =
        std::filesystem::temp_directory_path() / ("sf_fuzz_control_" + std::to_string(::getpid()));
    std::filesystem::create_directories(root);
    stereoflow::DaemonConfig c;
    c.service.recordings_dir = root.string();
    c.service.snapshot_timeout_s = 0;  // nothing processes pairs here
    c.service.recorder_queue = 2;
    stereoflow::set_log_level(stereoflow::LogLevel::kError);
    state = std::make_unique<stereoflow::ServiceState>(
        c, std::make_shared<const stereoflow::Rectifier>(stereoflow::rig_calibration(c)));
    handler = std::make_unique<stereoflow::ControlHandler>(*state);
  }
  ~Fixture() {
    state->recorder().stop();
    std::error_code ec;
    std::filesystem::remove_all(root, ec);
  }
  std::filesystem::path root;
  std::unique_ptr<stereoflow::ServiceState> state;
  std::unique_ptr<stereoflow::ControlHandler> handler;
};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static Fixture f;
  std::string reply;
  f.handler->handle(data, size, reply);
  stereoflow::v1::Reply r;
  if (!r.ParseFromString(reply)) std::abort();
  if (r.result_case() == stereoflow::v1::Reply::RESULT_NOT_SET)
    std::abort();  // every input is answered
  // Do not pile up recordings across inputs.
  if (f.state->recorder().active()) f.state->recorder().stop();
  return 0;
}

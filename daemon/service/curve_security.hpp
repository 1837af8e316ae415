// ZeroMQ CURVE on the API sockets (docs/service.md, "Who may talk to the daemon"): the key
// files, which endpoints count as local, and the ZAP handler that admits the authorised
// clients' public keys on both the PUB and the control socket.
#pragma once

#include <atomic>
#include <string>
#include <thread>
#include <vector>

#include <zmq.hpp>

#include "daemon/service/thread_guard.hpp"

namespace stereoflow {

/// The Z85 key (40 characters) a key file holds: its first line that is neither empty nor a
/// '#' comment, surrounding blanks removed. Throws InputError naming the file when it cannot be
/// read or that line is not a Z85 CURVE key.
std::string read_curve_key_file(const std::string& path);
/// The public keys of the *.pub files directly in `dir` (at most 4096 files); throws InputError
/// naming the directory or the file at fault.
std::vector<std::string> read_authorized_keys(const std::string& dir);
/// ipc://, and tcp:// on 127.0.0.0/8, [::1] or localhost: endpoints no other host reaches.
bool is_local_endpoint(const std::string& endpoint);
/// Makes `sock` a CURVE server with the Z85 secret key (call before bind).
void make_curve_server(zmq::socket_t& sock, const std::string& secret_z85);

/// Answers ZeroMQ's authentication requests (ZAP, RFC 27) for the CURVE sockets of `ctx`: a
/// client whose public key is in `authorized_keys_dir` is admitted, any other refused (its
/// connection closes before a message passes). The directory is read at each handshake, so a
/// key added or removed counts from that client's next connection. Construct it before binding
/// the CURVE sockets; its thread (guarded as "zap") runs until destruction.
class ZapHandler {
 public:
  ZapHandler(zmq::context_t& ctx, std::string authorized_keys_dir, ThreadGuard& guard);
  ~ZapHandler();
  ZapHandler(const ZapHandler&) = delete;
  ZapHandler& operator=(const ZapHandler&) = delete;
  /// Handshakes admitted / refused so far.
  uint64_t admitted() const { return admitted_.load(); }
  uint64_t refused() const { return refused_.load(); }

 private:
  void run();

  std::string dir_;
  zmq::socket_t sock_;
  std::atomic<bool> stopping_{false};
  std::atomic<uint64_t> admitted_{0}, refused_{0};
  std::thread thread_;
};

}  // namespace stereoflow

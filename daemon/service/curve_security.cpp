#include "daemon/service/curve_security.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "daemon/core/input_error.hpp"
#include "daemon/io/path_check.hpp"
#include "daemon/service/log.hpp"

namespace stereoflow {

namespace fs = std::filesystem;

namespace {

constexpr size_t kZ85KeyChars = 40;
constexpr size_t kMaxAuthorizedKeys = 4096;

bool is_z85_key(const std::string& k) {
  std::array<uint8_t, 32> bin{};
  return k.size() == kZ85KeyChars && zmq_z85_decode(bin.data(), k.c_str()) != nullptr;
}

std::string trimmed(const std::string& s) {
  const size_t a = s.find_first_not_of(" \t\r");
  if (a == std::string::npos) return {};
  return s.substr(a, s.find_last_not_of(" \t\r") - a + 1);
}

}  // namespace

std::string read_curve_key_file(const std::string& path) {
  if (const std::string why = file_problem(path); !why.empty()) throw InputError(path, why);
  std::ifstream in(path);
  if (!in) throw InputError(path, "cannot read the key file");
  std::string line;
  for (int n = 0; n < 64 && std::getline(in, line); ++n) {
    line = trimmed(line);
    if (line.empty() || line[0] == '#') continue;
    if (!is_z85_key(line))
      throw InputError(path,
                       "expected a 40-character Z85 CURVE key (stereoflowctl keygen writes them)");
    return line;
  }
  throw InputError(path, "holds no key (stereoflowctl keygen writes them)");
}

std::vector<std::string> read_authorized_keys(const std::string& dir) {
  if (const std::string why = directory_problem(dir); !why.empty()) throw InputError(dir, why);
  std::vector<std::string> keys;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    if (it->path().extension() != ".pub") continue;
    if (keys.size() == kMaxAuthorizedKeys) throw InputError(dir, "more than 4096 *.pub files");
    keys.push_back(read_curve_key_file(it->path().string()));
  }
  if (ec) throw InputError(dir, "cannot list it: " + ec.message());
  return keys;
}

bool is_local_endpoint(const std::string& e) {
  if (e.rfind("ipc://", 0) == 0 || e.rfind("inproc://", 0) == 0) return true;
  if (e.rfind("tcp://", 0) != 0) return false;
  std::string host = e.substr(6);
  if (!host.empty() && host[0] == '[') {
    const size_t close = host.find(']');
    return close != std::string::npos && host.substr(1, close - 1) == "::1";
  }
  host = host.substr(0, host.rfind(':'));
  if (host == "localhost") return true;
  // 127.0.0.0/8 in dotted decimal; anything else (*, 0.0.0.0, an interface or host name, another
  // address) may be reachable from elsewhere.
  unsigned a = 0, b = 0, c = 0, d = 0;
  char tail = 0;
  return std::sscanf(host.c_str(), "%u.%u.%u.%u%c", &a, &b, &c, &d, &tail) == 4 && a == 127 &&
         b < 256 && c < 256 && d < 256;
}

void make_curve_server(zmq::socket_t& sock, const std::string& secret_z85) {
  sock.set(zmq::sockopt::curve_server, true);
  sock.set(zmq::sockopt::curve_secretkey, secret_z85);
  sock.set(zmq::sockopt::zap_domain, "stereoflow");
}

ZapHandler::ZapHandler(zmq::context_t& ctx, std::string authorized_keys_dir, ThreadGuard& guard)
    : dir_(std::move(authorized_keys_dir)), sock_(ctx, zmq::socket_type::rep) {
  sock_.set(zmq::sockopt::linger, 0);
  sock_.bind("inproc://zeromq.zap.01");
  // The socket moves to the thread; thread creation is the full barrier ZeroMQ requires.
  thread_ = std::thread([this, &guard] { guard.run("zap", [this] { run(); }); });
}

ZapHandler::~ZapHandler() {
  stopping_.store(true);
  if (thread_.joinable()) thread_.join();
}

void ZapHandler::run() {
  using namespace std::chrono_literals;
  std::vector<zmq::message_t> req;
  auto last_log = std::chrono::steady_clock::now() - 1h;
  while (!stopping_.load()) {
    zmq::pollitem_t item{static_cast<void*>(sock_), 0, ZMQ_POLLIN, 0};
    try {
      zmq::poll(&item, 1, 100ms);
    } catch (const zmq::error_t& e) {
      if (e.num() == EINTR) continue;
      throw;
    }
    if (!(item.revents & ZMQ_POLLIN)) continue;
    // [version, request id, domain, address, identity, mechanism, credentials...]
    req.clear();
    for (;;) {
      zmq::message_t m;
      if (!sock_.recv(m, zmq::recv_flags::dontwait)) break;
      const bool more = m.more();
      if (req.size() < 8) req.push_back(std::move(m));
      if (!more) break;
    }
    const auto text = [&](size_t i) { return i < req.size() ? req[i].to_string() : std::string(); };
    bool ok = false;
    std::string why = "no CURVE key";
    if (text(0) == "1.0" && text(5) == "CURVE" && req.size() >= 7 && req[6].size() == 32) {
      std::array<char, kZ85KeyChars + 1> z85{};
      zmq_z85_encode(z85.data(), req[6].data<uint8_t>(), 32);
      const std::string key(z85.data());
      try {
        const std::vector<std::string> keys = read_authorized_keys(dir_);
        ok = std::find(keys.begin(), keys.end(), key) != keys.end();
        why = ok ? "" : "client key " + key + " is not authorised";
      } catch (const InputError& e) {
        why = e.what();  // a broken directory admits no one
      }
    }
    if (ok) {
      admitted_.fetch_add(1);
    } else {
      refused_.fetch_add(1);
      // At most one line a second: a client retrying in a loop does not flood the journal.
      const auto now = std::chrono::steady_clock::now();
      if (now - last_log >= 1s) {
        logf(LogLevel::kNotice, "refused a connection from %s: %s (%llu refused in all)",
             text(3).c_str(), why.c_str(), static_cast<unsigned long long>(refused_.load()));
        last_log = now;
      }
    }
    const std::string code = ok ? "200" : "400";
    sock_.send(zmq::buffer(std::string("1.0")), zmq::send_flags::sndmore);
    sock_.send(zmq::buffer(text(1)), zmq::send_flags::sndmore);
    sock_.send(zmq::buffer(code), zmq::send_flags::sndmore);
    sock_.send(zmq::buffer(std::string(ok ? "OK" : "not authorised")), zmq::send_flags::sndmore);
    sock_.send(zmq::buffer(std::string(ok ? "client" : "")), zmq::send_flags::sndmore);
    sock_.send(zmq::const_buffer("", 0), zmq::send_flags::none);
  }
  sock_.close();
}

}  // namespace stereoflow

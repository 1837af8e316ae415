// A WebSocket server endpoint (websocketpp on asio) behind a small interface, so that the rest
// of the daemon does not compile websocketpp's headers (they are C++17; this file's .cpp is
// built as C++17, see daemon/service/CMakeLists.txt). Single-threaded: every call and callback
// happens on the thread that calls poll().
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace stereoflow {

class WsTransport {
 public:
  using ClientId = uint64_t;
  struct Handlers {
    /// May the connection open? `subprotocols` are those the client offered; set `chosen` to
    /// accept one. Return an HTTP status to refuse (e.g. 400, 503), 0 to accept.
    std::function<int(const std::vector<std::string>& subprotocols, std::string& chosen)> validate;
    std::function<void(ClientId)> open;
    std::function<void(ClientId)> close;
    std::function<void(ClientId, bool binary, const std::string& payload)> message;
  };

  WsTransport();
  ~WsTransport();
  WsTransport(const WsTransport&) = delete;
  WsTransport& operator=(const WsTransport&) = delete;

  /// Listens on address:port (port 0: any). Throws std::runtime_error with the reason.
  void listen(const std::string& address, int port, Handlers handlers);
  int port() const;
  /// Runs the handlers that are ready; returns at once.
  void poll();
  /// Waits until a handler is ready or `fd` turns readable (edge: the caller drains what `fd`
  /// signals before calling again), at most `limit_ms`; runs the ready handlers and returns.
  void wait(int fd, int limit_ms);
  bool send(ClientId id, const void* data, size_t size, bool binary);
  /// Bytes queued for the client and not yet written to its socket (0 for an unknown id).
  size_t buffered(ClientId id) const;
  /// Stops listening and closes every connection ("going away").
  void close_all(const std::string& reason);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace stereoflow

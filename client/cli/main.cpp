// stereoflowctl: diagnostics and control of stereoflowd from a shell.
// Exit codes: 0 success, 1 the daemon failed or could not be reached, 2 bad usage.
#include <chrono>
#include <functional>
#include <optional>
#include <vector>

#include <CLI/CLI.hpp>

#include "commands.hpp"
#include "subcommands.hpp"

using namespace stereoflow;

int main(int argc, char** argv) {
  CLI::App app{
      "stereoflowctl: inspect and steer a running stereoflowd (3D flow of a pouring stream).\n"
      "Endpoints default to the daemon's defaults and can also be set with STEREOFLOW_PUB and\n"
      "STEREOFLOW_CONTROL. Exit codes: 0 success, 1 the daemon failed or did not answer, 2 bad "
      "usage.",
      "stereoflowctl"};
  app.require_subcommand(1);
  app.fallthrough();  // global options may also follow the subcommand

  client::ClientOptions opts;
  int timeout_ms = 1000;
  app.add_option("-p,--pub,--pub-endpoint", opts.pub_endpoint, "the daemon's PUB endpoint")
      ->envname("STEREOFLOW_PUB")
      ->capture_default_str();
  app.add_option("-c,--control,--control-endpoint", opts.control_endpoint,
                 "the daemon's control endpoint")
      ->envname("STEREOFLOW_CONTROL")
      ->capture_default_str();
  app.add_option("-t,--timeout-ms", timeout_ms, "reply timeout per request attempt")
      ->check(CLI::Range(1, 600000))
      ->capture_default_str();
  app.add_option("--server-key", opts.server_public_key_file,
                 "CURVE: the daemon's public key file (its api.security; SERVER.pub of keygen)")
      ->envname("STEREOFLOW_SERVER_KEY");
  app.add_option("--client-key", opts.client_secret_key_file,
                 "CURVE: this client's secret key file (CLIENT.secret of keygen; CLIENT.pub "
                 "authorised by the daemon)")
      ->envname("STEREOFLOW_CLIENT_KEY");

  const std::vector<ctl::Subcommand> subcommands = ctl::add_subcommands(app);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int rc = app.exit(e);
    return rc == 0 ? ctl::kExitOk : ctl::kExitUsage;
  }

  opts.request_timeout = std::chrono::milliseconds(timeout_ms);
  // The connection is made only for a command that talks to the daemon (not keygen).
  std::optional<client::Client> c;
  const std::function<client::Client&()> connection = [&]() -> client::Client& {
    if (!c) c.emplace(opts);
    return *c;
  };
  for (const ctl::Subcommand& sub : subcommands)
    if (*sub.app) return sub.run(connection);
  return ctl::kExitUsage;
}

// stereoflowctl's subcommands: each adds its options to the command line and runs once parsed.
#pragma once

#include <functional>
#include <vector>

#include <CLI/CLI.hpp>

#include "stereoflow/client.hpp"

namespace stereoflow::ctl {

/// One subcommand (or one leaf of a subcommand group): `app` is set when the command line
/// chose it; `run` then does the work and returns the exit code (commands.hpp). `client`
/// gives the connection, made only for the commands that talk to the daemon.
struct Subcommand {
  CLI::App* app = nullptr;
  std::function<int(const std::function<client::Client&()>& client)> run;
};

/// Adds every subcommand of stereoflowctl to `app`, in the order --help lists them.
std::vector<Subcommand> add_subcommands(CLI::App& app);

}  // namespace stereoflow::ctl

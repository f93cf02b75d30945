// Configuration of the `locd` executable: command-line flags > LOCD_* environment variables
// > an optional YAML or JSON file (--config FILE / LOCD_CONFIG). Every flag --some-flag can
// be given as LOCD_SOME_FLAG and as the file key "some-flag" (or some_flag; nested maps are
// joined with '-', so {tls: {cert: x}} is --tls-cert). docs/operations.md lists them all.
//
// Thread safety: pure functions.
#pragma once

#include <map>
#include <string>

#include "server/demo.h"
#include "server/server.h"

namespace locd::server {

struct LocdConfig {
  ServerOptions server;
  bool demo = false;
  bool ephemeral = false;  // no data dir: --ephemeral, or --demo without --data-dir
  DemoOptions demo_options;
  std::string log_format = "text";  // text | json
  std::string log_level = "info";   // trace debug info warn error critical off
  std::string config_file;
};

// Parses argv with `env` (name -> value; pass the process environment). Returns -1 to go on,
// or an exit code (0 after --help/--version, 2 for a configuration error; the message is in
// *message, to be printed).
int ParseConfig(int argc, const char* const* argv, const std::map<std::string, std::string>& env,
                LocdConfig* cfg, std::string* message);

// The process environment as a map.
std::map<std::string, std::string> ProcessEnvironment();

// Configures spdlog's default logger: "text" (human) or "json" (one JSON object per line).
void SetupLogging(const std::string& format, const std::string& level);

}  // namespace locd::server

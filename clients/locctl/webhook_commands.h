// locctl webhook create|list|get|delete: a site's zone webhooks (docs/clients.md "Webhooks").
#pragma once

#include <functional>

#include "clients/locctl/commands.h"

namespace CLI {
class App;
}

namespace locd::locctl {

// Adds the `webhook` verb and its sub-verbs to `app`. The returned function, called after
// parsing, runs the chosen sub-verb and returns its exit code, or -1 if `webhook` was not given.
std::function<int()> AddWebhookCommands(CLI::App* app, const GlobalFlags* g);

}  // namespace locd::locctl

// The web map's static files (server/web/index.html, app.js, app.css), embedded in the binary
// at build time: server/web/embed_assets.cmake turns them into a generated .cc (no xxd, no
// npm, no CDN). LocdServer registers each one as an exact-path route of its HttpServer next
// to /metrics (docs/architecture.md "Embedded web map").
//
// Thread safety: immutable static data.
#pragma once

#include <span>
#include <string_view>

namespace locd::server::web {

struct WebAsset {
  std::string_view path;          // URL path, e.g. "/" or "/app.js"
  std::string_view content_type;  // e.g. "text/javascript; charset=utf-8"
  std::string_view body;          // the file's bytes
};

// Every embedded asset, in the order of server/web/CMakeLists.txt.
std::span<const WebAsset> WebAssets();

}  // namespace locd::server::web

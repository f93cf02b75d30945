// The web map's embedded assets (server/web/, embedded by server/web/embed_assets.cmake): the real
// `locd` serves "/", "/app.js" and "/app.css" on --http-listen with their content types and the
// bytes of the source files, fetched with curl; and the --demo banner's map URL. The page itself
// is tested in a real browser by web_map_browser_test (tests/web/map_test.js).
#include <gtest/gtest.h>

#include <fstream>
#include <map>
#include <sstream>
#include <string>

#include "server/demo.h"
#include "server/web/web_assets.h"
#include "tests/clients/locd_harness.h"

namespace locd::testing {
namespace {

std::string ReadSource(const std::string& rel) {
  std::ifstream in(std::string(LOCD_SOURCE_DIR) + "/" + rel, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

struct Fetched {
  int code = 0;
  std::string content_type;
  std::string headers;  // the response header block
  std::string body;
};

std::string Slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  std::remove(path.c_str());
  return ss.str();
}

// GET (or HEAD) url with curl (bounded: 10 s).
Fetched CurlGet(const std::string& url, bool head = false) {
  const std::string out = TempPath("web_assets.body");
  const std::string hdr = TempPath("web_assets.headers");
  std::string meta;
  std::vector<std::string> argv = {"/usr/bin/curl", "-sS", "--max-time", "10", "-o", out, "-D", hdr, "-w",
                                   "%{http_code} %{content_type}", url};
  if (head) argv.insert(argv.begin() + 1, "-I");
  Fetched f;
  const int rc = RunProgram(argv, TempPath("web_assets_curl.log"), &meta, 20);
  if (rc != 0) {
    f.code = -rc;
    return f;
  }
  const size_t sp = meta.find(' ');
  f.code = std::atoi(meta.substr(0, sp).c_str());
  if (sp != std::string::npos) f.content_type = meta.substr(sp + 1);
  f.headers = Slurp(hdr);
  f.body = Slurp(out);
  return f;
}

TEST(WebAssetsTest, EmbeddedBytesAreTheSourceFiles) {
  const std::map<std::string, std::string> files = {{"/", "server/web/index.html"},
                                                    {"/app.js", "server/web/app.js"},
                                                    {"/app.css", "server/web/app.css"}};
  ASSERT_EQ(server::web::WebAssets().size(), files.size());
  for (const auto& a : server::web::WebAssets()) {
    ASSERT_TRUE(files.count(std::string(a.path))) << a.path;
    const std::string src = ReadSource(files.at(std::string(a.path)));
    ASSERT_FALSE(src.empty()) << a.path;
    EXPECT_EQ(std::string(a.body), src) << a.path << ": rebuild embeds the current file";
  }
}

TEST(WebAssetsTest, LocdServesTheMapWithContentTypes) {
  const int http_port = FreePort();
  LocdProcess locd({"--insecure-dev", "--ephemeral", "--http-listen", "127.0.0.1:" + std::to_string(http_port)},
                   "web_assets_locd");
  ASSERT_TRUE(locd.WaitReady()) << locd.Output();
  const std::string base = "http://127.0.0.1:" + std::to_string(http_port);
  struct Want {
    const char* path;
    const char* file;
    const char* type;
  };
  for (const Want& w : {Want{"/", "server/web/index.html", "text/html; charset=utf-8"},
                        Want{"/app.js", "server/web/app.js", "text/javascript; charset=utf-8"},
                        Want{"/app.css", "server/web/app.css", "text/css; charset=utf-8"}}) {
    const Fetched f = CurlGet(base + w.path);
    EXPECT_EQ(f.code, 200) << w.path;
    EXPECT_EQ(f.content_type, w.type) << w.path;
    EXPECT_EQ(f.body, ReadSource(w.file)) << w.path;
    // Same-origin only, not framable, no sniffing.
    EXPECT_NE(f.headers.find("Content-Security-Policy: default-src 'none'; script-src 'self'"), std::string::npos)
        << f.headers;
    EXPECT_NE(f.headers.find("frame-ancestors 'none'"), std::string::npos) << f.headers;
    EXPECT_NE(f.headers.find("X-Content-Type-Options: nosniff"), std::string::npos) << f.headers;
  }
  // The page references exactly the assets that are served (no CDN, nothing else to fetch).
  const std::string html = ReadSource("server/web/index.html");
  EXPECT_NE(html.find("src=\"/app.js\""), std::string::npos);
  EXPECT_NE(html.find("href=\"/app.css\""), std::string::npos);
  EXPECT_EQ(html.find("http://"), std::string::npos);
  EXPECT_EQ(html.find("https://"), std::string::npos);
  const Fetched head = CurlGet(base + "/app.js", true);
  EXPECT_EQ(head.code, 200);
  EXPECT_EQ(CurlGet(base + "/app.jsx").code, 404);
  EXPECT_EQ(CurlGet(base + "/index.html/").code, 404);
}

TEST(WebAssetsTest, DemoMapUrlCarriesTheKeyInTheFragment) {
  server::DemoSetup s;
  s.site = "warehouse";
  s.key = "locd_demo_0123abcd";
  EXPECT_EQ(server::DemoMapUrl(s), "");  // no --http-listen, no map
  EXPECT_NE(server::DemoBanner(s).find("--http-listen"), std::string::npos);
  s.http_address = "127.0.0.1:9464";
  EXPECT_EQ(server::DemoMapUrl(s), "http://127.0.0.1:9464/#key=locd_demo_0123abcd&site=warehouse");
  EXPECT_NE(server::DemoBanner(s).find("map:     http://127.0.0.1:9464/#key=locd_demo_0123abcd&site=warehouse"),
            std::string::npos)
      << server::DemoBanner(s);
  s.key = "a+b&c d#e%";  // --demo-key is free text: percent-encoded
  EXPECT_EQ(server::DemoMapUrl(s), "http://127.0.0.1:9464/#key=a%2Bb%26c%20d%23e%25&site=warehouse");
}

}  // namespace
}  // namespace locd::testing

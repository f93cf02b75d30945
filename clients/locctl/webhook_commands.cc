// locctl webhook create|list|get|delete.
#include "clients/locctl/webhook_commands.h"

#include <CLI/CLI.hpp>

#include <cstdio>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "clients/client/convert.h"
#include "clients/locctl/cli_util.h"

namespace locd::locctl {
namespace {

namespace v1 = locd::v1;
using client::Connection;

struct WebhookFlags {
  std::string site, id, name, url, secret, display_name;
  std::vector<std::string> events, zones, devices;
};

std::string Events(const v1::Webhook& w) {
  if (w.event_types_size() == 0) return "enter,exit";
  std::string out;
  for (int i = 0; i < w.event_types_size(); ++i)
    out += std::string(i ? "," : "") + (w.event_types(i) == v1::WEBHOOK_EVENT_TYPE_ZONE_ENTER ? "enter" : "exit");
  return out;
}

std::string Join(const google::protobuf::RepeatedPtrField<std::string>& v) {
  std::string out;
  for (const auto& s : v) out += (out.empty() ? "" : ",") + s;
  return out.empty() ? "*" : out;
}

void PrintRow(const v1::Webhook& w) {
  const auto& s = w.status();
  char buf[1024];
  std::snprintf(buf, sizeof buf, "%-20s %-40s %-10s %10llu %8llu %8llu %7llu  %s\n",
                Short(w.name()).c_str(), w.url().c_str(), Events(w).c_str(),
                static_cast<unsigned long long>(s.delivered()), static_cast<unsigned long long>(s.failed_attempts()),
                static_cast<unsigned long long>(s.dropped()), static_cast<unsigned long long>(s.queued()),
                s.last_error().empty() ? "-" : s.last_error().c_str());
  std::cout << buf;
}

void PrintDetail(const v1::Webhook& w) {
  const auto& s = w.status();
  std::cout << "name:              " << w.name() << "\n"
            << "url:               " << w.url() << "\n"
            << "events:            " << Events(w) << "\n"
            << "zones:             " << Join(w.zones()) << "\n"
            << "devices:           " << Join(w.devices()) << "\n"
            << "secret:            ..." << w.secret_hint() << "\n"
            << "created:           " << client::FormatTimestamp(w.create_time()) << "\n"
            << "delivered:         " << s.delivered() << "\n"
            << "failed attempts:   " << s.failed_attempts() << " (" << s.consecutive_failures() << " in a row)\n"
            << "dropped:           " << s.dropped() << "\n"
            << "queued:            " << s.queued() << "\n"
            << "last success:      "
            << (s.has_last_success_time() ? client::FormatTimestamp(s.last_success_time()) : "-") << "\n"
            << "last error:        " << (s.last_error().empty() ? "-" : s.last_error())
            << (s.has_last_error_time() ? " (" + client::FormatTimestamp(s.last_error_time()) + ")" : "") << "\n";
}

int Create(const GlobalFlags& g, const WebhookFlags& f) {
  auto cc = Connect(g);
  if (!cc.ok()) return Report(cc.status());
  v1::CreateWebhookRequest req;
  req.set_parent(f.site);
  req.set_webhook_id(f.id);
  v1::Webhook* w = req.mutable_webhook();
  w->set_url(f.url);
  w->set_secret(f.secret);
  w->set_display_name(f.display_name);
  for (const auto& e : f.events) {
    if (e == "enter") w->add_event_types(v1::WEBHOOK_EVENT_TYPE_ZONE_ENTER);
    else if (e == "exit") w->add_event_types(v1::WEBHOOK_EVENT_TYPE_ZONE_EXIT);
    else return Report(Status::InvalidArgument("--event: '" + e + "' is not enter or exit"));
  }
  for (const auto& z : f.zones) w->add_zones(z);
  for (const auto& d : f.devices) w->add_devices(d);
  v1::Webhook resp;
  auto ctx = (*cc)->NewContext(f.site, g.timeout_s);
  Status st = Rpc("CreateWebhook " + f.site + "/webhooks/" + f.id, (*cc)->admin().CreateWebhook(ctx.get(), req, &resp));
  if (!st.ok()) return Report(st);
  if (g.json) {
    std::cout << client::ToJson(resp) << "\n";
  } else {
    std::cout << "created " << resp.name() << "\n"
              << "secret: " << resp.secret() << "\n"
              << "(shown once: the receiver checks X-Locd-Signature = sha256=HMAC-SHA256(secret, body))\n";
  }
  return 0;
}

int List(const GlobalFlags& g, const WebhookFlags& f) {
  auto cc = Connect(g);
  if (!cc.ok()) return Report(cc.status());
  std::vector<v1::Webhook> all;
  v1::ListWebhooksRequest req;
  req.set_parent(f.site);
  req.set_page_size(1000);
  Status st = Rpc("ListWebhooks " + f.site, client::ForEachPage<v1::ListWebhooksResponse>(
                                                req,
                                                [&](const v1::ListWebhooksRequest& r, v1::ListWebhooksResponse* resp) {
                                                  auto ctx = (*cc)->NewContext(f.site, g.timeout_s);
                                                  return (*cc)->admin().ListWebhooks(ctx.get(), r, resp);
                                                },
                                                [&](const v1::ListWebhooksResponse& resp) {
                                                  for (const auto& w : resp.webhooks()) all.push_back(w);
                                                }));
  if (!st.ok()) return Report(st);
  if (g.json) {
    nlohmann::json arr = nlohmann::json::array();
    for (const auto& w : all) arr.push_back(nlohmann::json::parse(client::ToJson(w)));
    std::cout << nlohmann::json{{"webhooks", arr}}.dump() << "\n";
    return 0;
  }
  char buf[256];
  std::snprintf(buf, sizeof buf, "%-20s %-40s %-10s %10s %8s %8s %7s  %s\n", "WEBHOOK", "URL", "EVENTS", "DELIVERED",
                "FAILED", "DROPPED", "QUEUED", "LAST ERROR");
  std::cout << buf;
  for (const auto& w : all) PrintRow(w);
  return 0;
}

int Get(const GlobalFlags& g, const WebhookFlags& f) {
  auto cc = Connect(g);
  if (!cc.ok()) return Report(cc.status());
  v1::GetWebhookRequest req;
  req.set_name(f.name);
  v1::Webhook resp;
  auto ctx = (*cc)->NewContext(f.name, g.timeout_s);
  Status st = Rpc("GetWebhook " + f.name, (*cc)->admin().GetWebhook(ctx.get(), req, &resp));
  if (!st.ok()) return Report(st);
  if (g.json)
    std::cout << client::ToJson(resp) << "\n";
  else
    PrintDetail(resp);
  return 0;
}

int Delete(const GlobalFlags& g, const WebhookFlags& f) {
  auto cc = Connect(g);
  if (!cc.ok()) return Report(cc.status());
  v1::DeleteWebhookRequest req;
  req.set_name(f.name);
  v1::DeleteResponse resp;
  auto ctx = (*cc)->NewContext(f.name, g.timeout_s);
  Status st = Rpc("DeleteWebhook " + f.name, (*cc)->admin().DeleteWebhook(ctx.get(), req, &resp));
  if (!st.ok()) return Report(st);
  if (g.json)
    std::cout << client::ToJson(resp) << "\n";
  else
    std::cout << "deleted " << f.name << "\n";
  return 0;
}

}  // namespace

std::function<int()> AddWebhookCommands(CLI::App* app, const GlobalFlags* g) {
  auto f = std::make_shared<WebhookFlags>();
  auto* wh = app->add_subcommand("webhook", "zone webhooks of a site: create, list, get, delete");
  wh->require_subcommand(1);
  auto* create = wh->add_subcommand("create", "POST a site's zone enter/exit events to a URL (signed JSON)");
  create->add_option("site", f->site, "tenants/t/sites/s")->required();
  create->add_option("id", f->id, "the webhook's id, e.g. wms")->required();
  create->add_option("--url", f->url, "http:// or https:// URL; its host must be in the server's --webhook-allow")
      ->required();
  create->add_option("--secret", f->secret, "HMAC key, 16..256 characters (default: generated and printed once)");
  create->add_option("--event", f->events, "enter or exit (repeatable; default both)");
  create->add_option("--zone", f->zones, "only this zone id (repeatable)");
  create->add_option("--device", f->devices, "only this device id (repeatable)");
  create->add_option("--display-name", f->display_name, "description");
  auto* list = wh->add_subcommand("list", "the site's webhooks with their delivery counters");
  list->add_option("site", f->site, "tenants/t/sites/s")->required();
  auto* get = wh->add_subcommand("get", "one webhook: filters and delivery status (never the secret)");
  get->add_option("name", f->name, "tenants/t/sites/s/webhooks/w")->required();
  auto* del = wh->add_subcommand("delete", "stop and delete a webhook (its queued events are dropped)");
  del->add_option("name", f->name, "tenants/t/sites/s/webhooks/w")->required();
  return [=]() -> int {
    if (!wh->parsed()) return -1;
    if (create->parsed()) return Create(*g, *f);
    if (list->parsed()) return List(*g, *f);
    if (get->parsed()) return Get(*g, *f);
    if (del->parsed()) return Delete(*g, *f);
    return 2;
  };
}

}  // namespace locd::locctl

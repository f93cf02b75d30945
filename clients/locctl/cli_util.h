// Small helpers shared by the locctl verbs (commands.cc, manage.cc, simulate.cc, ...).
#pragma once

#include <grpcpp/grpcpp.h>

#include <memory>
#include <string>

#include "clients/client/connection.h"
#include "clients/client/convert.h"
#include "clients/locctl/commands.h"
#include "core/common/status.h"
#include "locd/v1/resources.pb.h"

namespace locd::locctl {

inline StatusOr<std::unique_ptr<client::Connection>> Connect(const GlobalFlags& g) {
  return client::Connection::Create(g.conn);
}

// A gRPC status as a locd Status prefixed with `what` (the call and its resource); a refused
// connection says where locd was expected.
inline Status Rpc(const std::string& what, const grpc::Status& s) {
  if (s.ok()) return Status::Ok();
  Status st = client::FromGrpc(s);
  if (s.error_code() == grpc::UNAVAILABLE && s.error_message().find("connect") != std::string::npos)
    return Status(st.code(), what + ": " + st.message() + " (is locd running at the --server address?)");
  return Status(st.code(), what + ": " + st.message());
}

// The last segment of a resource name: "tenants/t/sites/s/devices/agv-1" -> "agv-1".
inline std::string Short(const std::string& name) {
  const size_t p = name.rfind('/');
  return p == std::string::npos ? name : name.substr(p + 1);
}

// Counts the '/'-separated segments of a resource name.
inline int Segments(const std::string& name) {
  if (name.empty()) return 0;
  int n = 1;
  for (char c : name) n += c == '/';
  return n;
}

// The zones of a pose, comma-separated ("-" if none).
inline std::string Zones(const locd::v1::Pose& p) {
  std::string z;
  for (const auto& s : p.zones()) z += (z.empty() ? "" : ",") + s;
  return z.empty() ? "-" : z;
}

}  // namespace locd::locctl

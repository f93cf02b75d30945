// Conversions between locd.v1 protobuf messages and server types, and Status ->
// grpc::Status. Only the gRPC edge (services) includes this header. The conversions of core
// types (events, maps, device configuration, timestamps) are in proto/convert/convert.h
// (namespace locd::convert), shared with the clients.
//
// Thread safety: free functions over values; thread-safe.
#pragma once

#include <grpcpp/support/byte_buffer.h>
#include <grpcpp/support/proto_buffer_reader.h>
#include <grpcpp/support/status.h>

#include <cstdint>
#include <memory>
#include <string>

#include "core/common/status.h"
#include "core/events/events.h"
#include "core/map/site_map.h"
#include "locd/v1/admin.pb.h"
#include "locd/v1/events.pb.h"
#include "locd/v1/query.pb.h"
#include "locd/v1/resources.pb.h"
#include "locd/v1/watch.pb.h"
#include "proto/convert/convert.h"
#include "server/auth.h"
#include "server/catalog.h"
#include "server/device.h"
#include "server/watch_hub.h"

namespace locd::server {

grpc::Status ToGrpc(const Status& s);
int GrpcCode(StatusCode c);

// Parses the request of a method registered raw (ByteBuffer). INVALID_ARGUMENT naming the
// message type when the bytes are not a valid encoding of it.
Status ParseRequest(const grpc::ByteBuffer* raw, google::protobuf::Message* out);

// A stored map revision as a SiteMap: convert::SiteMapSpecToProto plus name, revision,
// update_time and tag_count.
void SiteMapToProto(const std::string& tenant, const std::string& site, const MapInfo& info, v1::SiteMap* out);

// A device as a Device: convert::DeviceSpecToProto plus name, times and effective_filter.
void DeviceToProto(const Device& dev, const DeviceSpec& spec, int64_t update_ns, v1::Device* out);

void PoseToProto(const PoseSnapshot& p, v1::Pose* out);
// A history entry as a Pose (zones from `map` if given).
void HistoryToProto(const PoseSnapshot& latest, const HistoryEntry& h, const SiteMap* map, v1::Pose* out);
void ZoneEventToProto(const ZoneEventRecord& z, v1::ZoneEvent* out);

v1::Role RoleToProto(Role r);
StatusOr<Role> RoleFromProto(v1::Role r, const std::string& field);
v1::TrackStatus TrackStatusToProto(TrackStatus s);

}  // namespace locd::server

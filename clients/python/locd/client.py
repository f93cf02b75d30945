"""locd.Client: the gRPC API of locd (proto/locd/v1) with plain Python types.

Every call sends ``x-tenant: <tenant>`` taken from the resource name it addresses (as the C++
client, clients/client/connection.cc) and ``authorization: Bearer <key>`` when a key is set.
Failed calls raise locd.Error (gRPC code name + message).
"""

from __future__ import annotations

import threading
from typing import Iterable, Iterator, List, Optional, Sequence, Union

import grpc

from locd.v1 import (admin_pb2, admin_pb2_grpc, ingest_pb2_grpc, query_pb2, query_pb2_grpc,
                     resources_pb2, watch_pb2, watch_pb2_grpc)

from . import _convert as conv
from . import types
from .errors import Error, from_rpc_error

_MAX_MESSAGE = 64 << 20


def tenant_of(resource: str) -> str:
    """"tenants/acme/sites/x/..." -> "acme" ("" if the name does not start with tenants/)."""
    if not resource.startswith("tenants/"):
        return ""
    return resource[len("tenants/"):].split("/", 1)[0]


def site_of(device: str) -> str:
    """"tenants/t/sites/s/devices/d" -> "tenants/t/sites/s"."""
    i = device.find("/devices/")
    return device[:i] if i >= 0 else device


def _read_pem(path: str, what: str, kind: str) -> bytes:
    """The bytes of a PEM file, or Error naming the parameter, the file and what is wrong."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise Error("INVALID_ARGUMENT", f"{what} '{path}': cannot read it: {e}") from e
    if b"-----BEGIN " not in data or kind.encode() not in data:
        raise Error("INVALID_ARGUMENT", f"{what} '{path}': no PEM {kind} (-----BEGIN ... {kind}-----) in it")
    return data


class Client:
    """A connection to one locd server.

    ``address``: "host:port". ``key``: an API key (sent as a Bearer token). ``tls``: use TLS
    (``ca_file``: PEM roots to trust instead of the system's; ``server_name``: override the name
    checked in the server certificate; ``cert_file`` + ``key_file``: a PEM client certificate
    chain and its private key, for a server that requires client certificates — locd's
    ``--tls-client-ca``; giving them implies ``tls``). ``tenant``: x-tenant for calls whose
    resource names no tenant (ListTenants). ``timeout``: default deadline of unary calls, s.
    """

    def __init__(self, address: str, key: str = "", tls: bool = False,
                 ca_file: Optional[str] = None, server_name: Optional[str] = None,
                 tenant: str = "", timeout: float = 30.0,
                 cert_file: Optional[str] = None, key_file: Optional[str] = None):
        if not address:
            raise Error("INVALID_ARGUMENT", "empty address")
        self.address = address
        self._key = key
        self._tenant = tenant
        self.timeout = timeout
        options = [("grpc.max_receive_message_length", _MAX_MESSAGE),
                   ("grpc.max_reconnect_backoff_ms", 2000),
                   ("grpc.max_send_message_length", _MAX_MESSAGE)]
        if server_name:
            options.append(("grpc.ssl_target_name_override", server_name))
        if bool(cert_file) != bool(key_file):
            raise Error("INVALID_ARGUMENT", "cert_file and key_file go together (a client certificate and its key)")
        if ca_file and not (tls or cert_file):
            raise Error("INVALID_ARGUMENT", "ca_file needs tls=True (it is the roots of a TLS connection)")
        if tls or cert_file:
            roots = _read_pem(ca_file, "ca_file", "CERTIFICATE") if ca_file else None
            chain = _read_pem(cert_file, "cert_file", "CERTIFICATE") if cert_file else None
            private = _read_pem(key_file, "key_file", "PRIVATE KEY") if key_file else None
            creds = grpc.ssl_channel_credentials(root_certificates=roots, private_key=private,
                                                 certificate_chain=chain)
            self._channel = grpc.secure_channel(address, creds, options)
        else:
            self._channel = grpc.insecure_channel(address, options)
        self._admin = admin_pb2_grpc.AdminStub(self._channel)
        self._query = query_pb2_grpc.QueryStub(self._channel)
        self._watch = watch_pb2_grpc.WatchStub(self._channel)
        self._ingest = ingest_pb2_grpc.IngestStub(self._channel)

    # -- plumbing ---------------------------------------------------------------------------
    def metadata(self, resource: str = "") -> list:
        md = []
        if self._key:
            md.append(("authorization", "Bearer " + self._key))
        tenant = tenant_of(resource) or self._tenant
        if tenant:
            md.append(("x-tenant", tenant))
        return md

    def _call(self, method, request, resource: str, timeout: Optional[float] = None):
        try:
            return method(request, metadata=self.metadata(resource),
                          timeout=self.timeout if timeout is None else timeout)
        except grpc.RpcError as e:
            raise from_rpc_error(e) from None

    def wait_ready(self, timeout: float = 30.0) -> None:
        """Blocks until the channel is connected; Error UNAVAILABLE after ``timeout`` s."""
        try:
            grpc.channel_ready_future(self._channel).result(timeout=timeout)
        except grpc.FutureTimeoutError:
            raise Error("UNAVAILABLE", f"{self.address} not reachable within {timeout} s") from None

    def close(self) -> None:
        self._channel.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- provisioning (Admin) ---------------------------------------------------------------
    def create_tenant(self, tenant_id: str, display_name: str = "") -> str:
        """Creates a tenant (global admin key); returns its name "tenants/{id}"."""
        r = self._call(self._admin.CreateTenant, admin_pb2.CreateTenantRequest(
            tenant_id=tenant_id, tenant=resources_pb2.Tenant(display_name=display_name)),
            "tenants/" + tenant_id)
        return r.name

    def create_site(self, tenant: str, site_id: str, display_name: str = "",
                    map: Optional[dict] = None) -> str:
        """Creates a site of "tenants/{t}" with an optional map given as a dict in the JSON
        form of locd.v1.SiteMap (docs/api.md); returns "tenants/{t}/sites/{id}"."""
        from google.protobuf import json_format
        req = admin_pb2.CreateSiteRequest(parent=tenant, site_id=site_id,
                                          site=resources_pb2.Site(display_name=display_name))
        if map:
            json_format.ParseDict(map, req.map)
        return self._call(self._admin.CreateSite, req, tenant).name

    def create_device(self, site: str, device_id: str, kind: str = "VEHICLE",
                      filter: str = "", display_name: str = "", config: Optional[dict] = None
                      ) -> types.Device:
        """Creates a device of a site. ``kind``: "VEHICLE" or "HANDHELD"; ``filter``: the filter
        kind ("" = the default of the kind); ``config``: further locd.v1.Device fields as a
        dict in JSON form (rfid_reader, odometry_noise, ...)."""
        from google.protobuf import json_format
        d = resources_pb2.Device()
        if config:
            json_format.ParseDict(config, d)
        d.kind = conv.device_kind(kind)
        if display_name:
            d.display_name = display_name
        if filter:
            d.filter.kind = filter
        r = self._call(self._admin.CreateDevice, admin_pb2.CreateDeviceRequest(
            parent=site, device_id=device_id, device=d), site)
        return conv.device(r)

    def delete_device(self, name: str) -> None:
        self._call(self._admin.DeleteDevice, admin_pb2.DeleteDeviceRequest(name=name), name)

    def list_devices(self, site: str, kind: str = "") -> List[types.Device]:
        """All devices of "tenants/{t}/sites/{s}" (every page), sorted by name."""
        out: List[types.Device] = []
        token = ""
        while True:
            req = admin_pb2.ListDevicesRequest(parent=site, page_size=1000, page_token=token)
            if kind:
                req.kind = conv.device_kind(kind)
            r = self._call(self._admin.ListDevices, req, site)
            out.extend(conv.device(d) for d in r.devices)
            token = r.next_page_token
            if not token:
                return out

    def get_device(self, name: str) -> types.Device:
        return conv.device(self._call(
            self._admin.GetDevice, admin_pb2.GetDeviceRequest(name=name), name))

    def set_pose(self, name: str, x: float, y: float, theta: float,
                 covariance: Union[Sequence[Sequence[float]], Sequence[float]] = (
                     (0.01, 0, 0), (0, 0.01, 0), (0, 0, 0.003)),
                 time: Optional[conv.TimeLike] = None) -> types.Pose:
        """A manual pose (SetPose): x, y (m), theta (rad), a 3x3 covariance (nested or 9
        values, row-major), at ``time`` (datetime or float s; None = the device's latest event
        time). Returns the resulting pose."""
        req = admin_pb2.SetPoseRequest(device=name, x=x, y=y, theta=theta,
                                       covariance=conv.flat3(covariance))
        if time is not None:
            conv.to_timestamp(time, req.time)
        return conv.pose(self._call(self._admin.SetPose, req, name))

    # -- queries ----------------------------------------------------------------------------
    def get_pose(self, name: str) -> types.Pose:
        """Latest pose of "tenants/{t}/sites/{s}/devices/{d}"."""
        return conv.pose(self._call(self._query.GetPose, query_pb2.GetPoseRequest(device=name), name))

    def list_poses(self, site: str, zone: str = "", status: str = "",
                   time: Optional[conv.TimeLike] = None) -> types.PoseList:
        """Latest pose of every device of a site (optionally inside ``zone`` / with ``status``).
        With ``time``: each device's pose at that device time (as ``get_pose_at``), the filters
        applied to it; devices without a pose then are left out (the list's ``missing`` counts
        them)."""
        out = types.PoseList()
        token = ""
        while True:
            req = query_pb2.ListPosesRequest(site=site, zone=zone, page_size=1000, page_token=token)
            if status:
                req.status = resources_pb2.TrackStatus.Value("TRACK_STATUS_" + status.upper())
            if time is not None:
                conv.to_timestamp(time, req.time)
            r = self._call(self._query.ListPoses, req, site)
            if not token:
                out.missing = r.missing   # of the whole site, in the first page
            out.extend(conv.pose(p) for p in r.poses)
            token = r.next_page_token
            if not token:
                return out

    def get_pose_at(self, name: str, time: conv.TimeLike) -> types.Pose:
        req = query_pb2.GetPoseAtRequest(device=name)
        conv.to_timestamp(time, req.time)
        return conv.pose(self._call(self._query.GetPoseAt, req, name))

    def history(self, name: str, start: Optional[conv.TimeLike] = None,
                end: Optional[conv.TimeLike] = None, max_points: int = 0) -> types.Trajectory:
        """Recorded poses of a device in the closed interval [start, end] of device time
        (GetTrajectory; None = oldest retained / latest). ``max_points`` 0 = the server's
        10000; if more match, the oldest are returned and ``truncated`` is set."""
        req = query_pb2.GetTrajectoryRequest(device=name, max_points=max_points)
        if start is not None:
            conv.to_timestamp(start, req.start_time)
        if end is not None:
            conv.to_timestamp(end, req.end_time)
        r = self._call(self._query.GetTrajectory, req, name)
        return types.Trajectory(
            device=r.device, poses=[conv.pose(p) for p in r.poses], truncated=r.truncated,
            oldest_time=conv.from_timestamp(r.oldest_time, r.HasField("oldest_time")),
            newest_time=conv.from_timestamp(r.newest_time, r.HasField("newest_time")))

    def device_stats(self, name: str) -> types.DeviceStats:
        r = self._call(self._query.GetDeviceStats, query_pb2.GetDeviceStatsRequest(device=name), name)
        return types.DeviceStats(
            device=r.device, accepted_seq=r.accepted_seq, applied_seq=r.applied_seq,
            events_applied=r.events_applied, duplicates_dropped=r.duplicates_dropped,
            rejected_late=r.rejected_late, rejected_invalid=r.rejected_invalid,
            rejected_by_filter=r.rejected_by_filter, buffered=r.buffered,
            history_size=r.history_size, wifi_readings_ignored=r.wifi_readings_ignored,
            wifi_readings_gated=r.wifi_readings_gated)

    # -- streams ----------------------------------------------------------------------------
    def watch(self, site: str, devices: Optional[Iterable[str]] = None,
              zones: Optional[Iterable[str]] = None, max_rate_hz: float = 0,
              send_initial: bool = False, zone_events_only: bool = False,
              timeout: Optional[float] = None) -> "Watch":
        """A live stream of a site: iterate it for locd.Pose and locd.ZoneEvent objects.

        ``devices``: device ids (not names) to follow (None = all); ``zones``: zone ids;
        ``max_rate_hz``: at most this many pose updates per device per second (0 = all);
        ``send_initial``: start with the current pose of every matching device; ``timeout``:
        end the stream after this many seconds. Stop it with ``cancel()`` (any thread) or by
        leaving its ``with`` block; iteration then ends without an error.
        """
        req = watch_pb2.WatchRequest(site=site, devices=list(devices or []),
                                     zones=list(zones or []), max_rate_hz=max_rate_hz,
                                     send_initial=send_initial, zone_events_only=zone_events_only)
        try:
            call = self._watch.Watch(req, metadata=self.metadata(site), timeout=timeout)
        except grpc.RpcError as e:
            raise from_rpc_error(e) from None
        return Watch(call)

    def ingest(self, site: str, max_batch_events: int = 1000, max_inflight_batches: int = 8,
               max_reconnects: int = 20, reconnect_delay: float = 0.05) -> "IngestSession":
        """An ingest session for the devices of one site (Ingest.StreamEvents); see
        locd.IngestSession."""
        from .ingest import IngestSession
        return IngestSession(self, site, max_batch_events=max_batch_events,
                             max_inflight_batches=max_inflight_batches,
                             max_reconnects=max_reconnects, reconnect_delay=reconnect_delay)


class Watch:
    """An open Watch stream. Iterable (yields Pose and ZoneEvent), cancellable, a context
    manager. ``conflated_total`` / ``zone_events_dropped_total``: the server's totals so far."""

    def __init__(self, call):
        self._call = call
        self._cancelled = threading.Event()
        self.conflated_total = 0
        self.zone_events_dropped_total = 0

    def __iter__(self) -> Iterator[Union[types.Pose, types.ZoneEvent]]:
        try:
            for r in self._call:
                self.conflated_total = r.conflated_total
                self.zone_events_dropped_total = r.zone_events_dropped_total
                which = r.WhichOneof("update")
                if which == "pose":
                    yield conv.pose(r.pose, conflated=r.conflated)
                elif which == "zone_event":
                    yield conv.zone_event(r.zone_event)
        except grpc.RpcError as e:
            if self._cancelled.is_set() or e.code() == grpc.StatusCode.CANCELLED:
                return
            if e.code() == grpc.StatusCode.DEADLINE_EXCEEDED:
                return  # the caller's timeout
            raise from_rpc_error(e) from None

    def cancel(self) -> None:
        self._cancelled.set()
        self._call.cancel()

    def __enter__(self) -> "Watch":
        return self

    def __exit__(self, *exc) -> None:
        self.cancel()

"""Conversions between the generated protobuf messages and the plain types of locd.types."""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Optional, Sequence, Union

from google.protobuf import timestamp_pb2

from locd.v1 import ingest_pb2, resources_pb2, watch_pb2

from . import types
from .errors import code_name

TimeLike = Union[datetime, float, int]


def to_timestamp(t: TimeLike, out: Optional[timestamp_pb2.Timestamp] = None) -> timestamp_pb2.Timestamp:
    """datetime (naive = UTC) or float seconds since the epoch -> Timestamp (exact to the ns)."""
    ts = out if out is not None else timestamp_pb2.Timestamp()
    if isinstance(t, datetime):
        if t.tzinfo is None:
            t = t.replace(tzinfo=timezone.utc)
        ts.FromDatetime(t.astimezone(timezone.utc).replace(tzinfo=None))
        return ts
    ns = round(float(t) * 1e9)
    ts.seconds, ts.nanos = divmod(ns, 1_000_000_000)
    return ts


def from_timestamp(ts: timestamp_pb2.Timestamp, present: bool = True) -> Optional[datetime]:
    if not present:
        return None
    return datetime.fromtimestamp(ts.seconds, tz=timezone.utc).replace(microsecond=ts.nanos // 1000)


def _enum_suffix(enum_type, value: int, prefix: str) -> str:
    try:
        name = enum_type.Name(value)
    except ValueError:
        return "UNSPECIFIED"
    return name[len(prefix):] if name.startswith(prefix) else name


def matrix3(values: Sequence[float]) -> types.Matrix3:
    v = list(values) if len(values) == 9 else [0.0] * 9
    return (tuple(v[0:3]), tuple(v[3:6]), tuple(v[6:9]))  # type: ignore[return-value]


def flat3(cov) -> list:
    """3x3 nested sequence or 9 values -> 9 floats, row-major."""
    flat = [float(x) for row in cov for x in (row if hasattr(row, "__iter__") else [row])]
    if len(flat) != 9:
        raise ValueError("covariance must be 3x3 (9 values)")
    return flat


def pose(p: resources_pb2.Pose, conflated: bool = False) -> types.Pose:
    return types.Pose(
        device=p.device,
        time=from_timestamp(p.time, p.HasField("time")),
        x=p.x,
        y=p.y,
        theta=p.theta,
        covariance=matrix3(p.covariance),
        status=_enum_suffix(resources_pb2.TrackStatus, p.status, "TRACK_STATUS_"),
        reason=p.reason,
        kind=_enum_suffix(resources_pb2.DeviceKind, p.kind, "DEVICE_KIND_"),
        zones=tuple(p.zones),
        seq=p.seq,
        velocity=(p.vx, p.vy) if p.has_velocity else None,
        filter=p.filter,
        update_time=from_timestamp(p.update_time, p.HasField("update_time")),
        conflated=conflated,
    )


def zone_event(z: watch_pb2.ZoneEvent) -> types.ZoneEvent:
    return types.ZoneEvent(
        device=z.device,
        zone=z.zone,
        transition=_enum_suffix(watch_pb2.ZoneEvent.Transition, z.transition, "TRANSITION_"),
        time=from_timestamp(z.time, z.HasField("time")),
        x=z.x,
        y=z.y,
    )


def device(d: resources_pb2.Device) -> types.Device:
    return types.Device(
        name=d.name,
        display_name=d.display_name,
        kind=_enum_suffix(resources_pb2.DeviceKind, d.kind, "DEVICE_KIND_"),
        filter=d.filter.kind,
        effective_filter=d.effective_filter,
        create_time=from_timestamp(d.create_time, d.HasField("create_time")),
        update_time=from_timestamp(d.update_time, d.HasField("update_time")),
    )


def device_kind(kind: str) -> int:
    k = kind.upper()
    if not k.startswith("DEVICE_KIND_"):
        k = "DEVICE_KIND_" + k
    return resources_pb2.DeviceKind.Value(k)


def ingest_ack(a: ingest_pb2.IngestAck) -> types.IngestAck:
    return types.IngestAck(
        batch_id=a.batch_id,
        error_code=code_name(a.error_code) if a.error_code else "",
        error_message=a.error_message,
        devices={
            d.device: types.DeviceAck(d.device, d.accepted_seq, d.applied_seq, d.buffered)
            for d in a.devices
        },
        accepted=a.accepted,
        duplicates=a.duplicates,
        rejected_count=a.rejected_count,
        rejected=tuple(
            types.RejectedEvent(r.device, r.seq, code_name(r.code), r.message) for r in a.rejected
        ),
    )

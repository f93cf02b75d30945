"""Plain result types of the locd Python client (no protobuf objects)."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from typing import Dict, Iterator, List, Optional, Tuple

Matrix3 = Tuple[Tuple[float, float, float], Tuple[float, float, float], Tuple[float, float, float]]


@dataclass(frozen=True)
class Pose:
    """An estimate of one device (locd.v1.Pose)."""

    device: str                  # "tenants/{t}/sites/{s}/devices/{d}"
    time: Optional[datetime]     # device time of the estimate, UTC (None if unset)
    x: float                     # site frame, m
    y: float
    theta: float                 # rad, [-pi, pi)
    covariance: Matrix3          # 3x3 over (x, y, theta); zeros if the server sent none
    status: str                  # "INITIALIZING", "TRACKING", "DIVERGED" or "UNSPECIFIED"
    reason: str = ""
    kind: str = "UNSPECIFIED"    # "VEHICLE" / "HANDHELD"
    zones: Tuple[str, ...] = ()
    seq: int = 0                 # seq of the latest event applied
    velocity: Optional[Tuple[float, float]] = None  # (vx, vy) m/s if the filter estimates it
    filter: str = ""
    update_time: Optional[datetime] = None          # server clock of the update
    conflated: bool = False      # Watch only: newer updates replaced older ones (slow reader)

    @property
    def t(self) -> float:
        """Device time as float seconds since the epoch (0.0 if unset)."""
        return self.time.timestamp() if self.time is not None else 0.0


@dataclass(frozen=True)
class ZoneEvent:
    """A device entered or left a zone (locd.v1.ZoneEvent)."""

    device: str
    zone: str
    transition: str              # "ENTER" or "EXIT"
    time: Optional[datetime]
    x: float
    y: float

    @property
    def t(self) -> float:
        return self.time.timestamp() if self.time is not None else 0.0


@dataclass(frozen=True)
class Device:
    """A device of a site (locd.v1.Device; sensor configuration left out)."""

    name: str
    display_name: str
    kind: str                    # "VEHICLE" / "HANDHELD"
    filter: str                  # the requested filter kind ("" = default)
    effective_filter: str        # the filter the server runs
    create_time: Optional[datetime] = None
    update_time: Optional[datetime] = None

    @property
    def id(self) -> str:
        """The device id within its site (last segment of the name)."""
        return self.name.rsplit("/", 1)[-1]


@dataclass(frozen=True)
class Trajectory:
    """GetTrajectory: recorded estimates in time order. Iterable like a list of Pose."""

    device: str
    poses: List[Pose]
    truncated: bool
    oldest_time: Optional[datetime] = None
    newest_time: Optional[datetime] = None

    def __iter__(self) -> Iterator[Pose]:
        return iter(self.poses)

    def __len__(self) -> int:
        return len(self.poses)

    def __getitem__(self, i):
        return self.poses[i]


class PoseList(list):
    """ListPoses: a list of Pose, sorted by device name. ``missing``: with a ``time``, the
    devices of the site (all pages) that had no pose at that time (0 for the latest poses)."""

    def __init__(self, poses=(), missing: int = 0):
        super().__init__(poses)
        self.missing = missing


@dataclass(frozen=True)
class DeviceAck:
    device: str
    accepted_seq: int
    applied_seq: int
    buffered: int


@dataclass(frozen=True)
class RejectedEvent:
    device: str
    seq: int
    code: str                    # gRPC code name
    message: str


@dataclass(frozen=True)
class IngestAck:
    """The server's answer to one batch of an ingest session."""

    batch_id: int
    error_code: str              # "" if the batch was accepted, else the gRPC code name
    error_message: str
    devices: Dict[str, DeviceAck]
    accepted: int
    duplicates: int
    rejected_count: int
    rejected: Tuple[RejectedEvent, ...] = ()


@dataclass
class IngestStats:
    """Counters of an ingest session (as the C++ IngestSession's)."""

    events_sent: int = 0         # first transmissions
    events_resent: int = 0       # sent again after a reconnect
    events_accepted: int = 0
    duplicates: int = 0          # resent events the server dropped by seq
    rejected: int = 0
    events_refused: int = 0      # events of batches refused as a whole
    batches_sent: int = 0
    batches_acked: int = 0
    batches_refused: int = 0
    reconnects: int = 0


@dataclass(frozen=True)
class DeviceStats:
    """Ingest counters of one device (GetDeviceStats)."""

    device: str
    accepted_seq: int
    applied_seq: int
    events_applied: int
    duplicates_dropped: int
    rejected_late: int
    rejected_invalid: int
    rejected_by_filter: int
    buffered: int
    history_size: int
    wifi_readings_ignored: int = 0  # readings of access points not in the site map
    wifi_readings_gated: int = 0    # readings the filter took as outliers

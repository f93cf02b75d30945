"""Python client of locd, the multi-tenant localization daemon (gRPC API locd.v1).

    import locd
    c = locd.Client("127.0.0.1:50051", key="...")
    for d in c.list_devices("tenants/acme/sites/dortmund"):
        print(d.name, c.get_pose(d.name))

See docs/clients.md ("Python client"). The generated protobuf stubs live in locd.v1 (built from
proto/ by the CMake build); the API here returns plain dataclasses.
"""

from .errors import Error
from .types import (Device, DeviceAck, DeviceStats, IngestAck, IngestStats, Pose, PoseList,
                    RejectedEvent, Trajectory, ZoneEvent)
from .client import Client, Watch, site_of, tenant_of
from .ingest import IngestSession

__all__ = [
    "Client", "Error", "Watch", "IngestSession", "Pose", "ZoneEvent", "Device", "DeviceAck",
    "DeviceStats", "IngestAck", "IngestStats", "PoseList", "RejectedEvent", "Trajectory", "site_of",
    "tenant_of",
]
__version__ = "0.1.0"

"""locd.Error: every failed call raises it, with the gRPC status code name and message."""

from __future__ import annotations

import grpc


class Error(Exception):
    """A failed locd call.

    ``code`` is the gRPC status code name ("NOT_FOUND", "INVALID_ARGUMENT", "UNAVAILABLE", ...),
    ``message`` the server's message (it names the field, and for events the index, device and
    seq).
    """

    def __init__(self, code: str, message: str):
        super().__init__(f"{code}: {message}" if message else code)
        self.code = code
        self.message = message


_CODE_NAMES = {c.value[0]: c.name for c in grpc.StatusCode}


def code_name(value: int) -> str:
    """Name of a google.rpc.Code value (e.g. 9 -> "FAILED_PRECONDITION")."""
    return _CODE_NAMES.get(value, "UNKNOWN")


def from_rpc_error(e: grpc.RpcError) -> Error:
    code = e.code() if hasattr(e, "code") else None
    name = code.name if code is not None else "UNKNOWN"
    details = e.details() if hasattr(e, "details") else str(e)
    return Error(name, details or "")

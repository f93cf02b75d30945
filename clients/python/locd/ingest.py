"""locd.IngestSession: a sender of sensor events for the devices of one site over one
Ingest.StreamEvents stream, with the semantics of the C++ IngestSession
(clients/client/ingest_session.h):

- ``odometry()`` / ``imu()`` / ``rfid()`` / ``wifi()`` / ``pose_fix()`` queue an event under the device's next
  sequence number (1, 2, ...) and return it; ``flush()`` sends what is queued as batches of at
  most ``max_batch_events``.
- Flow control: at most ``max_inflight_batches`` batches await their ack; ``flush()`` blocks
  beyond that.
- Acks: the server answers every batch in order with the highest seq accepted per device
  (``accepted_seq(device)``). Every sent batch is kept until its ack arrives. If the stream
  breaks (UNAVAILABLE, reset, server restart, ...), the next ``flush()``/``drain()`` reconnects
  and resends the unacknowledged batches minus the events at or below a device's acknowledged
  seq; the server drops resent events it had already accepted (their ack was lost), so nothing
  is applied twice.
- A batch the server refuses as a whole (an unknown tag, ...) is not resent; its error is kept
  in ``first_error`` (a locd.Error) and counted in ``stats``; ``drain()``/``close()`` do not
  raise for it.

One sender thread calls the queueing methods, flush, drain and close; the acks are read on a
thread of the session (``on_ack``, if set, is called there with a locd.IngestAck).
"""

from __future__ import annotations

import collections
import queue
import threading
import time as _time
from typing import Callable, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

import grpc

from locd.v1 import events_pb2, ingest_pb2

from . import _convert as conv
from . import types
from .errors import Error, code_name, from_rpc_error

_RETRYABLE = {
    grpc.StatusCode.OK,  # the server ended the stream early (e.g. shutting down)
    grpc.StatusCode.UNAVAILABLE,
    grpc.StatusCode.CANCELLED,
    grpc.StatusCode.DEADLINE_EXCEEDED,
    grpc.StatusCode.ABORTED,
    grpc.StatusCode.INTERNAL,
    grpc.StatusCode.UNKNOWN,
}


class _Stream:
    def __init__(self, session: "IngestSession"):
        self.q: "queue.Queue[Optional[ingest_pb2.EventBatch]]" = queue.Queue()
        self.status: Optional[grpc.RpcError] = None  # None = ended OK (or still open)
        self.call = session._client._ingest.StreamEvents(
            self._requests(), metadata=session._client.metadata(session.site))
        self.reader = threading.Thread(target=session._reader_loop, args=(self,), daemon=True,
                                       name="locd-ingest-acks")

    def _requests(self):
        while True:
            b = self.q.get()
            if b is None:
                return
            yield b

    def code(self) -> grpc.StatusCode:
        return self.status.code() if self.status is not None else grpc.StatusCode.OK


class IngestSession:
    def __init__(self, client, site: str, max_batch_events: int = 1000,
                 max_inflight_batches: int = 8, max_reconnects: int = 20,
                 reconnect_delay: float = 0.05):
        if max_batch_events < 1 or max_inflight_batches < 1:
            raise Error("INVALID_ARGUMENT", "max_batch_events and max_inflight_batches must be >= 1")
        self._client = client
        self.site = site
        self.max_batch_events = max_batch_events
        self.max_inflight_batches = max_inflight_batches
        self.max_reconnects = max_reconnects
        self.reconnect_delay = reconnect_delay
        self.on_ack: Optional[Callable[[types.IngestAck], None]] = None
        self.stats = types.IngestStats()
        self.first_error: Optional[Error] = None

        self._cv = threading.Condition()
        self._deadline: Optional[float] = None  # set by drain(): reconnect attempts stop there
        self._next_seq: Dict[str, int] = {}
        self._accepted: Dict[str, int] = {}
        self._pending: List[events_pb2.Event] = []
        self._inflight: "collections.deque[ingest_pb2.EventBatch]" = collections.deque()
        self._stream: Optional[_Stream] = None
        self._broken = False
        self._drop_acks = False
        self._acks_dropped = 0  # acks discarded while _drop_acks (tests)
        self._next_batch_id = 1
        self._last_status = "OK"

    # -- queueing -----------------------------------------------------------------------------
    def next_seq(self, device: str) -> int:
        with self._cv:
            return self._next_seq.get(device, 1)

    def accepted_seq(self, device: str) -> int:
        """Highest seq the server acknowledged as accepted for ``device`` (0 if none)."""
        with self._cv:
            return self._accepted.get(device, 0)

    @property
    def pending(self) -> int:
        """Queued events not yet sent."""
        return len(self._pending)

    @property
    def inflight(self) -> int:
        """Sent batches not yet acknowledged."""
        with self._cv:
            return len(self._inflight)

    def _add(self, device: str, t: conv.TimeLike, **payload) -> int:
        with self._cv:
            seq = self._next_seq.get(device, 1)
            self._next_seq[device] = seq + 1
        e = events_pb2.Event(device=device, seq=seq, **payload)
        conv.to_timestamp(t, e.time)
        self._pending.append(e)
        if len(self._pending) >= self.max_batch_events:
            self.flush()
        return seq

    def odometry(self, device: str, time: conv.TimeLike, dx: float, dy: float = 0.0,
                 dtheta: float = 0.0, dphi_e: float = 0.0) -> int:
        """Queues an odometry increment (vehicle frame, m and rad); returns its seq."""
        return self._add(device, time, odometry=events_pb2.OdometryIncrement(
            dx=dx, dy=dy, dtheta=dtheta, dphi_e=dphi_e))

    def imu(self, device: str, time: conv.TimeLike, dvx: float, dvy: float = 0.0,
            dtheta: float = 0.0) -> int:
        return self._add(device, time, imu=events_pb2.ImuIncrement(dvx=dvx, dvy=dvy, dtheta=dtheta))

    def rfid(self, device: str, time: conv.TimeLike, tag_ids: Iterable[str] = ()) -> int:
        """Queues an RFID read cycle (possibly empty: the reader saw nothing)."""
        return self._add(device, time, rfid=events_pb2.RfidScan(tag_ids=list(tag_ids)))

    def wifi(self, device: str, time: conv.TimeLike,
             readings: Union[Mapping[str, float], Iterable[Tuple[str, float]]]) -> int:
        """Queues a Wi-Fi scan: {ap_id: rssi_dbm} or [(ap_id, rssi_dbm), ...]."""
        items = readings.items() if isinstance(readings, Mapping) else readings
        return self._add(device, time, wifi=events_pb2.WifiScan(readings=[
            events_pb2.WifiReading(ap_id=a, rssi_dbm=r) for a, r in items]))

    def pose_fix(self, device: str, time: conv.TimeLike, x: float, y: float,
                 covariance: Iterable[float], theta: Optional[float] = None) -> int:
        """Queues an absolute pose fix (site frame, m and rad) from a docking station, marker
        or laser localizer: ``covariance`` row-major, 4 entries (x, y) without ``theta``, 9
        (x, y, theta) with it."""
        fix = events_pb2.PoseFix(x=x, y=y, covariance=list(covariance))
        if theta is not None:
            fix.theta = theta
        return self._add(device, time, pose_fix=fix)

    # -- sending ------------------------------------------------------------------------------
    def flush(self, server_flush: bool = False) -> None:
        """Sends the queued events. ``server_flush``: the server applies the devices' buffered
        events at once (end of a replay, before reading a final pose). Blocks while the inflight
        window is full; reconnects and resends if the stream broke. Raises locd.Error
        UNAVAILABLE after ``max_reconnects`` failed attempts, or the stream's permanent error
        (UNAUTHENTICATED, PERMISSION_DENIED, ...)."""
        if not self._pending and not server_flush:
            self._ensure_stream()
            return
        events, self._pending = self._pending, []
        batches = [events[i:i + self.max_batch_events]
                   for i in range(0, len(events), self.max_batch_events)] or [[]]
        for i, evs in enumerate(batches):
            b = ingest_pb2.EventBatch(site=self.site, events=evs, batch_id=self._next_batch_id,
                                      flush=server_flush and i == len(batches) - 1)
            self._next_batch_id += 1
            while True:
                try:
                    self._ensure_stream()
                except Exception:
                    # Not sent: the events go back to the queue, in order, for a later
                    # flush()/drain() (their seqs are assigned; dropping them leaves a gap).
                    self._pending = [e for rest in batches[i:] for e in rest] + self._pending
                    raise
                with self._cv:
                    self._cv.wait_for(lambda: len(self._inflight) < self.max_inflight_batches
                                      or self._broken)
                    if not self._broken:
                        self.stats.events_sent += len(b.events)
                        self.stats.batches_sent += 1
                        self._inflight.append(b)
                        stream = self._stream
                        break
            # If the stream breaks now, the batch stays in flight and the next
            # flush()/drain() resends it.
            stream.q.put(b)

    def drain(self, timeout: float = 60.0) -> None:
        """flush(), then waits until every sent batch is acknowledged (reconnecting and
        resending if the stream breaks). Error UNAVAILABLE after ``timeout`` s, reconnect
        attempts included (a server that is down does not hold drain() for the whole
        reconnect budget); what was not acknowledged is kept for a later drain()."""
        deadline = _time.monotonic() + timeout
        self._deadline = deadline
        try:
            self._drain(deadline, timeout)
        finally:
            self._deadline = None

    def _drain(self, deadline: float, timeout: float) -> None:
        self.flush()
        while True:
            with self._cv:
                self._cv.wait_for(lambda: not self._inflight or self._broken,
                                  timeout=max(0.0, deadline - _time.monotonic()))
                if not self._inflight:
                    return
                broken = self._broken
                n = len(self._inflight)
            if not broken or _time.monotonic() >= deadline:
                raise Error("UNAVAILABLE",
                            f"ingest: {n} batches not acknowledged within {timeout} s")
            self._ensure_stream()

    def close(self, timeout: float = 60.0) -> None:
        """drain(), then half-closes the stream and waits for its end."""
        try:
            self.drain(timeout)
        except Exception:
            self._close_stream(cancel=True)
            raise
        s = self._close_stream(cancel=False)
        if s is not None and s.code() not in (grpc.StatusCode.OK, grpc.StatusCode.CANCELLED):
            raise from_rpc_error(s.status)

    def cancel(self) -> None:
        """Drops the stream at once (unsent and unacknowledged events are abandoned)."""
        self._close_stream(cancel=True)

    def __enter__(self) -> "IngestSession":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.cancel()

    # -- stream management --------------------------------------------------------------------
    def _open_stream(self) -> None:
        s = _Stream(self)
        with self._cv:
            self._broken = False
            self._stream = s
        s.reader.start()

    def _close_stream(self, cancel: bool) -> Optional[_Stream]:
        s = self._stream
        if s is None:
            return None
        if cancel:
            s.call.cancel()
        s.q.put(None)  # ends the request generator (a half-close if not cancelled)
        s.reader.join()
        with self._cv:
            self._stream = None
        if s.status is not None:
            self._last_status = f"{s.code().name}: {s.status.details()}"
        return s

    def _ensure_stream(self) -> None:
        if self._stream is None:
            # The first stream, or the reconnect attempts gave up with batches unacknowledged,
            # which the new stream resends first.
            with self._cv:
                unacked = bool(self._inflight)
            if unacked:
                self._reconnect()
            else:
                self._open_stream()
            return
        with self._cv:
            broken = self._broken
        if broken:
            self._reconnect()

    def _reconnect(self) -> None:
        s = self._close_stream(cancel=True)
        if s is not None and s.code() not in _RETRYABLE:
            raise from_rpc_error(s.status)
        delay = self.reconnect_delay
        for attempt in range(self.max_reconnects + 1):
            with self._cv:
                self.stats.reconnects += 1
            wait = max(delay, 1.0)  # for the channel, below
            if self._deadline is not None:
                left = self._deadline - _time.monotonic() - (delay if attempt > 0 else 0.0)
                if left <= 0:
                    raise Error("UNAVAILABLE",
                                f"ingest stream to {self._client.address} lost; not reconnected within "
                                f"the drain timeout after {attempt} attempts (last: {self._last_status})")
                wait = min(wait, left)
            if attempt > 0:
                _time.sleep(delay)
                delay = min(delay * 2, 2.0)
            # A stream opened on a channel that is not connected may hang instead of failing
            # (grpcio 1.51): wait until the channel is ready, a failed attempt otherwise.
            try:
                grpc.channel_ready_future(self._client._channel).result(timeout=wait)
            except grpc.FutureTimeoutError:
                self._last_status = "UNAVAILABLE: channel not ready"
                continue
            # Resend what was not acknowledged, minus events whose seq is now acknowledged.
            with self._cv:
                resend = []
                for b in self._inflight:
                    evs = [e for e in b.events if e.seq > self._accepted.get(e.device, 0)]
                    if evs or b.flush:
                        resend.append(ingest_pb2.EventBatch(site=b.site, batch_id=b.batch_id,
                                                            flush=b.flush, events=evs))
                self._inflight.clear()
            self._open_stream()
            ok = True
            for b in resend:
                with self._cv:
                    self._cv.wait_for(lambda: len(self._inflight) < self.max_inflight_batches
                                      or self._broken)
                    self._inflight.append(b)
                    if self._broken:
                        ok = False  # kept for the next attempt
                        continue
                    self.stats.events_resent += len(b.events)
                    self.stats.batches_sent += 1
                    stream = self._stream
                stream.q.put(b)
            if ok:
                return
            s = self._close_stream(cancel=True)
            if s is not None and s.code() not in _RETRYABLE:
                raise from_rpc_error(s.status)
        raise Error("UNAVAILABLE",
                    f"ingest stream to {self._client.address} lost; {self.max_reconnects} "
                    f"reconnect attempts failed (last: {self._last_status})")

    def _reader_loop(self, s: _Stream) -> None:
        try:
            for ack in s.call:
                self._on_ack(ack)
        except grpc.RpcError as e:
            s.status = e
        with self._cv:
            if s is self._stream:
                self._broken = True
            self._cv.notify_all()

    def _on_ack(self, ack: ingest_pb2.IngestAck) -> None:
        with self._cv:
            if self._drop_acks:
                self._acks_dropped += 1
                return
            if not self._inflight:
                return
            b = self._inflight.popleft()
            st = self.stats
            st.batches_acked += 1
            if ack.error_code != 0:
                st.batches_refused += 1
                st.events_refused += len(b.events)
                if self.first_error is None:
                    self.first_error = Error(code_name(ack.error_code), ack.error_message)
            st.events_accepted += ack.accepted
            st.duplicates += ack.duplicates
            st.rejected += ack.rejected_count
            for d in ack.devices:
                if d.accepted_seq > self._accepted.get(d.device, 0):
                    self._accepted[d.device] = d.accepted_seq
            self._cv.notify_all()
            cb = self.on_ack
        if cb is not None:
            cb(conv.ingest_ack(ack))

    # -- test hooks (as the C++ session's) ----------------------------------------------------
    def _set_drop_acks_for_test(self, drop: bool) -> None:
        """While set, acks are discarded as if lost on the wire."""
        with self._cv:
            self._drop_acks = drop

    def _acks_dropped_for_test(self) -> int:
        """How many acks _set_drop_acks_for_test(True) has discarded so far."""
        with self._cv:
            return self._acks_dropped

    def _inject_disconnect_for_test(self) -> None:
        """Cancels the current stream as if the connection had dropped."""
        if self._stream is not None:
            self._stream.call.cancel()

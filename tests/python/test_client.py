"""pytest of the locd Python client (clients/python) against a real locd (conftest.py)."""

import math
import threading
import time

import pytest

import locd
from conftest import ADMIN_KEY, SITE_MAP, LocdProcess, t0

COV = ((0.01, 0, 0), (0, 0.01, 0), (0, 0, 0.003))


def dev(site, d):
    return f"{site}/devices/{d}"


def drive(session, device, start, n, step=0.05, dt=0.05):
    """Queues n odometry increments of `step` m forward, dt s apart, from device time start."""
    for i in range(n):
        session.odometry(device, start + dt * (i + 1), step)


def wait_until(pred, timeout=30.0, what="condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.02)
    pytest.fail(f"timed out waiting for {what}")


def test_metadata_from_resource_names():
    assert locd.tenant_of("tenants/acme/sites/dock/devices/a") == "acme"
    assert locd.tenant_of("sites/x") == ""
    assert locd.site_of("tenants/acme/sites/dock/devices/a") == "tenants/acme/sites/dock"
    c = locd.Client("127.0.0.1:1", key="k" * 20)
    assert c.metadata("tenants/acme/sites/dock") == [
        ("authorization", "Bearer " + "k" * 20), ("x-tenant", "acme")]
    assert locd.Client("127.0.0.1:1").metadata("tenants/b") == [("x-tenant", "b")]


def test_devices(client, site):
    devices = client.list_devices(site)
    assert [d.id for d in devices] == ["agv-1", "agv-2"]
    d = client.get_device(dev(site, "agv-1"))
    assert isinstance(d, locd.Device)
    assert d.kind == "VEHICLE" and d.effective_filter == "odometry"
    assert d.create_time is not None
    p = client.get_pose(dev(site, "agv-1"))
    assert isinstance(p, locd.Pose) and p.status == "INITIALIZING"


def test_errors(client, site):
    with pytest.raises(locd.Error) as e:
        client.get_pose(dev(site, "nope"))
    assert e.value.code == "NOT_FOUND" and "nope" in e.value.message
    with pytest.raises(locd.Error) as e:
        client.create_device(site, "agv-1", filter="odometry")
    assert e.value.code == "ALREADY_EXISTS"
    with pytest.raises(locd.Error) as e:  # not positive definite
        client.set_pose(dev(site, "agv-1"), 0, 0, 0, covariance=[0] * 9)
    assert e.value.code == "INVALID_ARGUMENT"
    with pytest.raises(locd.Error) as e:
        client.history("tenants/nobody/sites/x/devices/y")
    assert e.value.code == "NOT_FOUND"


def test_set_pose_ingest_pose_and_history(client, site):
    name = dev(site, "agv-1")
    base = t0()
    p = client.set_pose(name, 0.0, 0.0, 0.0, covariance=COV, time=base)
    assert p.status == "TRACKING" and p.covariance == ((0.01, 0, 0), (0, 0.01, 0), (0, 0, 0.003))
    assert abs(p.t - base) < 1e-6

    acks = []
    with client.ingest(site, max_batch_events=25) as s:
        s.on_ack = acks.append
        drive(s, "agv-1", base, 100)
        assert s.next_seq("agv-1") == 101
        s.flush(server_flush=True)
        s.drain()
        assert s.accepted_seq("agv-1") == 100
        assert s.stats.events_sent == 100 and s.stats.events_accepted == 100
        # 4 full batches sent by odometry(), then the empty batch carrying the server flush
        assert s.stats.batches_acked == 5 and s.stats.reconnects == 0
    assert [a.batch_id for a in acks] == [1, 2, 3, 4, 5]
    assert isinstance(acks[-1], locd.IngestAck) and acks[-1].error_code == ""
    assert acks[-1].devices["agv-1"].accepted_seq == 100

    p = client.get_pose(name)
    assert p.seq == 100 and p.status == "TRACKING"
    assert p.x == pytest.approx(5.0, abs=1e-6) and p.y == pytest.approx(0.0, abs=1e-6)
    assert "dock" in p.zones
    assert p.covariance[1][1] > 0.01  # uncertainty grew while driving
    assert p.covariance[1][2] == p.covariance[2][1]

    h = client.history(name)
    assert isinstance(h, locd.Trajectory) and not h.truncated and len(h) > 10
    ts = [q.t for q in h]
    assert ts == sorted(ts)
    assert h[-1].x == pytest.approx(5.0, abs=0.11)  # history keeps an entry per 0.1 s
    part = client.history(name, start=base + 1.0, end=base + 2.0)
    assert len(part) > 0 and all(base + 1.0 - 1e-6 <= q.t <= base + 2.0 + 1e-6 for q in part)
    few = client.history(name, max_points=3)
    assert len(few) == 3 and few.truncated and few[0].t == h[0].t

    # The site at a past time: agv-1's pose then (as get_pose_at), agv-2 has no pose at all.
    mid = h[len(h) // 2].t
    at = client.list_poses(site, time=mid)
    assert [q.device for q in at] == [name]
    assert at[0].t == client.get_pose_at(name, mid).t and at[0].x == pytest.approx(client.get_pose_at(name, mid).x)
    assert at[0].x < 4.0 and at.missing == 1 and isinstance(at, locd.PoseList)
    latest = client.list_poses(site)
    assert len(latest) == 2 and latest.missing == 0

    stats = client.device_stats(name)
    assert stats.accepted_seq == 100 and stats.events_applied == 100


def test_pose_fix_starts_and_corrects_a_filter(client, site):
    # A docking station's fix with a heading starts a cekf, one without moves it halfway.
    client.create_device(site, "dock-1", kind="VEHICLE", filter="cekf")
    name = dev(site, "dock-1")
    assert client.get_pose(name).status == "INITIALIZING"
    base = t0()
    with client.ingest(site) as s:
        s.pose_fix("dock-1", base, 2.0, 1.0, theta=0.5, covariance=[0.0004, 0, 0, 0, 0.0004, 0, 0, 0, 0.0001])
        s.flush(server_flush=True)
        s.drain()
        p = client.get_pose(name)
        assert p.status == "TRACKING"
        assert p.x == pytest.approx(2.0, abs=1e-9) and p.y == pytest.approx(1.0, abs=1e-9)
        assert p.theta == pytest.approx(0.5, abs=1e-9) and p.covariance[0][0] == pytest.approx(0.0004)
        s.pose_fix("dock-1", base + 1, 2.2, 1.0, covariance=[0.0004, 0, 0, 0.0004])
        s.flush(server_flush=True)
        s.drain()
        q = client.get_pose(name)
        assert q.seq == 2
        assert q.x == pytest.approx(2.1, abs=1e-6)  # equal variances: halfway
        assert q.covariance[0][0] == pytest.approx(0.0002)
        s.pose_fix("dock-1", base + 2, 2.2, 1.0, covariance=[0.0004, 0, 0])
        s.drain()
        assert s.first_error is not None and s.first_error.code == "INVALID_ARGUMENT"
        assert "pose_fix.covariance" in s.first_error.message
    assert client.get_pose(name).x == q.x  # the refused fix changed nothing


def test_refused_batch_is_reported_not_resent(client, site):
    base = t0()
    with client.ingest(site) as s:
        s.odometry("ghost", base + 1, 0.1)  # unknown device: the whole batch is refused
        s.drain()
        assert s.first_error is not None and s.first_error.code == "NOT_FOUND"
        assert s.stats.batches_refused == 1 and s.stats.events_refused == 1
        s.odometry("agv-2", base + 1, 0.1)  # the stream stays open
        s.drain()
        assert s.accepted_seq("agv-2") == 1 and s.stats.reconnects == 0


def test_watch_pose_updates_and_zone_events(client, site):
    name = dev(site, "agv-2")
    base = t0()
    client.set_pose(name, 0.0, 0.0, 0.0, time=base)
    got = []
    entered = threading.Event()
    w = client.watch(site, devices=["agv-2"], send_initial=True, timeout=120)

    errors = []

    def consume():
        try:
            for u in w:
                got.append(u)
                if isinstance(u, locd.ZoneEvent) and u.transition == "ENTER":
                    entered.set()
        except locd.Error as e:
            errors.append(e)

    th = threading.Thread(target=consume, daemon=True)
    th.start()
    wait_until(lambda: any(isinstance(u, locd.Pose) for u in got), what="the initial pose")
    with client.ingest(site) as s:
        drive(s, "agv-2", base, 60)  # 0 -> 3 m: enters "dock" at x > 2
        s.flush(server_flush=True)
    assert entered.wait(30), f"no ENTER zone event; errors {errors}, got {got}"
    # Zone events and poses are separate queues (poses conflate and may come after the zone
    # event): the contract is that the latest pose arrives, so wait for it before cancelling.
    wait_until(lambda: any(isinstance(u, locd.Pose) and u.x > 2.0 for u in got), what="a pose inside the dock")
    w.cancel()
    th.join(10)
    assert not th.is_alive(), "watch iteration did not end after cancel()"
    assert not errors
    zone = [u for u in got if isinstance(u, locd.ZoneEvent)]
    assert zone[0].zone == "dock" and zone[0].device == name and zone[0].x > 2.0
    poses = [u for u in got if isinstance(u, locd.Pose)]
    assert all(p.device == name for p in poses) and len(poses) >= 2


def test_watch_invalid_argument(client, site):
    with pytest.raises(locd.Error) as e:
        list(client.watch(site, max_rate_hz=-1, timeout=10))
    assert e.value.code == "INVALID_ARGUMENT"


def test_resend_after_reconnect_lost_acks(client, site):
    """Acks lost on the wire, then the stream breaks: the session resends what was not
    acknowledged; the server drops the duplicates, nothing is applied twice."""
    name = dev(site, "agv-1")
    base = t0()
    client.set_pose(name, 0.0, 0.0, 0.0, time=base)
    with client.ingest(site, max_batch_events=10) as s:
        s._set_drop_acks_for_test(True)
        drive(s, "agv-1", base, 30)
        s.flush()
        wait_until(lambda: client.device_stats(name).accepted_seq == 30,
                   what="the server to accept 30 events")
        # The server has acknowledged; wait until those 3 acks reached the session (and were
        # dropped), or a late one could be taken after the drop is switched off below.
        wait_until(lambda: s._acks_dropped_for_test() == 3, what="the session to drop 3 acks")
        assert s.accepted_seq("agv-1") == 0 and s.inflight == 3
        s._inject_disconnect_for_test()
        s._set_drop_acks_for_test(False)
        drive(s, "agv-1", base + 30 * 0.05, 20)
        s.flush(server_flush=True)
        s.drain()
        assert s.stats.reconnects >= 1
        assert s.stats.events_resent >= 30 and s.stats.duplicates >= 30
        assert s.accepted_seq("agv-1") == 50
    st = client.device_stats(name)
    assert st.accepted_seq == 50 and st.events_applied == 50 and st.duplicates_dropped >= 30
    assert client.get_pose(name).x == pytest.approx(2.5, abs=1e-6)


def one_device_session(srv, tenant_id):
    """A tenant, a site, device agv-1 set to (0, 0, 0) and an ingest session of 10-event
    batches: (client, device name, time base, session)."""
    c = locd.Client(srv.address, timeout=10.0)
    site = c.create_site(c.create_tenant(tenant_id), "w1", map=SITE_MAP)
    c.create_device(site, "agv-1", filter="odometry")
    name = dev(site, "agv-1")
    base = t0()
    c.set_pose(name, 0.0, 0.0, 0.0, time=base)
    return c, name, base, c.ingest(site, max_batch_events=10, max_reconnects=40)


def test_resend_after_server_restart(tmp_path):
    """The server goes away with events in flight and comes back (durable data dir, same
    port): drain() reconnects, resends, and every event is applied once."""
    srv = LocdProcess(["--insecure-dev", "--data-dir", str(tmp_path / "data"), "--sync", "always"])
    srv.start()
    try:
        c, name, base, s = one_device_session(srv, "restart")
        drive(s, "agv-1", base, 20)
        s.drain()
        assert s.accepted_seq("agv-1") == 20
        s._set_drop_acks_for_test(True)  # these acks get lost with the server
        drive(s, "agv-1", base + 1.0, 20)
        s.flush()
        wait_until(lambda: c.device_stats(name).accepted_seq == 40, what="40 accepted")
        srv.stop()
        s._set_drop_acks_for_test(False)
        # Queued while the server is down (fewer than max_batch_events: nothing is sent yet;
        # a full batch would make odometry() flush and reconnect, blocking until it is back).
        drive(s, "agv-1", base + 2.0, 5)
        srv.start()
        try:
            s.flush(server_flush=True)
            s.drain(timeout=120)
            s.close()
        except locd.Error as e:
            pytest.fail(f"{e}; stats {s.stats}; locd log: {srv.output()}")
        assert s.accepted_seq("agv-1") == 45 and s.stats.reconnects >= 1
        assert s.stats.events_resent >= 20  # the 20 whose acks were lost
        st = c.device_stats(name)
        assert st.accepted_seq == 45
        assert c.get_pose(name).x == pytest.approx(45 * 0.05, abs=1e-6)
        c.close()
    finally:
        srv.stop()


def test_drain_timeout_bounds_reconnects_and_keeps_unacknowledged(tmp_path):
    """A server that is down does not hold drain() for the reconnect budget (40 attempts here,
    over a minute): drain(timeout=1) raises UNAVAILABLE at about its timeout, keeps what was not
    acknowledged and what it could not send, and the next drain() against the server back on
    its port sends all of it."""
    srv = LocdProcess(["--insecure-dev", "--data-dir", str(tmp_path / "data"), "--sync", "always"])
    srv.start()
    try:
        c, name, base, s = one_device_session(srv, "deadline")
        s._set_drop_acks_for_test(True)  # these acks get lost with the server
        drive(s, "agv-1", base, 20)
        s.flush()
        wait_until(lambda: c.device_stats(name).accepted_seq == 20, what="20 accepted")
        srv.stop()
        s._set_drop_acks_for_test(False)
        drive(s, "agv-1", base + 1.0, 5)  # queued while the server is down (less than a batch)
        start = time.monotonic()
        with pytest.raises(locd.Error) as e:
            s.drain(timeout=1.0)
        took = time.monotonic() - start
        assert e.value.code == "UNAVAILABLE"
        assert took < 10.0, f"drain(timeout=1) took {took:.1f} s: {e.value}"
        assert s.accepted_seq("agv-1") == 0 and s.inflight > 0
        assert s.pending == 5, "the events drain() could not send are queued again"
        srv.start()
        try:
            s.drain(timeout=120)
            s.close()
        except locd.Error as err:
            pytest.fail(f"{err}; stats {s.stats}; locd log: {srv.output()}")
        assert s.accepted_seq("agv-1") == 25 and s.stats.events_resent >= 20
        assert c.device_stats(name).accepted_seq == 25
        c.close()
    finally:
        srv.stop()


def test_api_key_and_unauthenticated():
    srv = LocdProcess(["--ephemeral", "--admin-key", ADMIN_KEY]).start()
    try:
        with pytest.raises(locd.Error) as e:
            locd.Client(srv.address, timeout=10).list_devices("tenants/a/sites/b")
        assert e.value.code == "UNAUTHENTICATED"
        c = locd.Client(srv.address, key=ADMIN_KEY, timeout=10)
        s = c.create_site(c.create_tenant("keyed"), "w1", map=SITE_MAP)
        c.create_device(s, "agv-1", filter="odometry")
        assert [d.id for d in c.list_devices(s)] == ["agv-1"]
        with pytest.raises(locd.Error) as e:
            locd.Client(srv.address, key="wrong-key-0123456789", timeout=10).list_devices(s)
        assert e.value.code == "UNAUTHENTICATED"
    finally:
        srv.stop()


def test_flush_reconnects_while_server_restarts(tmp_path):
    """Full batches are sent while the server is down: flush() keeps the unacknowledged ones
    and reconnects (with backoff) until the server is back; nothing is lost or doubled."""
    srv = LocdProcess(["--insecure-dev", "--data-dir", str(tmp_path / "data"), "--sync", "always"])
    srv.start()
    try:
        c, name, base, s = one_device_session(srv, "down")
        drive(s, "agv-1", base, 10)
        s.drain()
        srv.stop()
        restarter = threading.Timer(1.0, srv.start)
        restarter.start()
        drive(s, "agv-1", base + 0.5, 30)  # 3 full batches: flush() reconnects meanwhile
        s.flush(server_flush=True)
        s.drain(timeout=120)
        s.close()
        restarter.join()
        assert s.accepted_seq("agv-1") == 40 and s.stats.reconnects >= 1
        st = c.device_stats(name)
        assert st.accepted_seq == 40  # and x below: every event applied exactly once
        assert c.get_pose(name).x == pytest.approx(40 * 0.05, abs=1e-6)
        c.close()
    finally:
        srv.stop()

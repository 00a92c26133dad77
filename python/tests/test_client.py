"""The Python client against a real mapalign-server on loopback (CTest python_client_test, which
sets MAPALIGN_SERVER, MAPALIGN_CLIENT and MAPALIGN_TOOL to the built binaries)."""
import json
import os
import signal
import subprocess
import sys
import threading
import time

import grpc
import numpy as np
import pytest

import mapalign
from mapalign import wire

SERVER = os.environ.get("MAPALIGN_SERVER", "")
CLIENT = os.environ.get("MAPALIGN_CLIENT", "")
TOOL = os.environ.get("MAPALIGN_TOOL", "")
SCANS = 20  # of the simulated indoor run: the sub-map of the tests


def _run(args, **kw):
    return subprocess.run(args, capture_output=True, text=True, timeout=300, **kw)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """A simulated indoor run, its first SCANS scans as one sub-map and that sub-map's truth."""
    if not (SERVER and CLIENT and TOOL):
        pytest.skip("MAPALIGN_SERVER, MAPALIGN_CLIENT and MAPALIGN_TOOL are not set (CTest sets "
                    "them)")
    d = tmp_path_factory.mktemp("site")
    sim = _run([TOOL, "simulate", "--scene", "indoor", "--seed", "1", "--scans", str(SCANS),
                "--out", str(d / "run")])
    assert sim.returncode == 0, sim.stderr
    sub = _run([TOOL, "submap", "--run", str(d / "run" / "manifest.json"), "--out",
                str(d / "sub.pcd"), "--truth-out", str(d / "truth.json")])
    assert sub.returncode == 0, sub.stderr
    with open(d / "truth.json") as f:
        truth = wire.matrix_from_wire(json.load(f)["T_map_submap"])
    return {"dir": d, "map": d / "run" / "map.pcd", "sub": d / "sub.pcd", "truth": truth}


@pytest.fixture(scope="module")
def server(site):
    """mapalign-server on 127.0.0.1 with the site's map as `site`, READY; its address."""
    d = site["dir"]
    port_file = d / "port"
    log = open(d / "server.log", "w")
    p = subprocess.Popen([SERVER, "--listen", "127.0.0.1:0", "--port-file", str(port_file),
                          "--insecure", "--map", f"site={site['map']}", "--voxel-size", "0.5"],
                         stdout=log, stderr=log)
    try:
        end = time.monotonic() + 120
        while not (port_file.exists() and port_file.read_text().strip()):
            assert p.poll() is None, (d / "server.log").read_text()
            assert time.monotonic() < end, "no port after 120 s"
            time.sleep(0.05)
        address = "127.0.0.1:" + port_file.read_text().strip()
        with mapalign.Client(address) as c:
            c.wait_ready("site", timeout=300)
        yield address
    finally:
        p.send_signal(signal.SIGTERM)
        p.wait(timeout=60)
        log.close()


def pose_error(T, truth):
    """(translation [m], rotation [deg]) between two 4x4 poses."""
    D = np.linalg.inv(truth) @ T
    cos = np.clip((np.trace(D[:3, :3]) - 1) / 2, -1, 1)
    return np.linalg.norm(D[:3, 3]), np.degrees(np.arccos(cos))


def test_fnv1a64_matches_the_protos_definition():
    assert wire.fnv1a64(b"") == 14695981039346656037
    assert wire.fnv1a64(b"a") == 0xaf63dc4c8601ec8c  # the published FNV-1a 64 test vector
    data = wire.point_bytes(np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]))
    assert len(data) == 24
    assert wire.fnv1a64(data[12:], wire.fnv1a64(data[:12])) == wire.fnv1a64(data)


def test_read_cloud_reads_the_tools_pcd_and_refuses_others(site, tmp_path):
    pts = mapalign.read_cloud(str(site["sub"]))
    assert pts.ndim == 2 and pts.shape[1] == 3 and len(pts) > 1000
    ply = tmp_path / "p.ply"
    ply.write_text("ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
                   "property float z\nend_header\n1 2 3\n4 5 6\n")
    assert np.array_equal(mapalign.read_cloud(str(ply)), [[1, 2, 3], [4, 5, 6]])
    (tmp_path / "bad.pcd").write_bytes(b"VERSION .7\nFIELDS x y z\n")
    with pytest.raises(ValueError):
        mapalign.read_cloud(str(tmp_path / "bad.pcd"))
    with pytest.raises(ValueError):
        mapalign.read_cloud(str(tmp_path / "p.xyz"))


def test_maps_and_info(server):
    with mapalign.Client(server) as c:
        maps = c.maps()
        assert [m["map_id"] for m in maps] == ["site"]
        info = c.info("site")
        assert info["state"] == "READY" and info["descriptors"] > 0
        with pytest.raises(mapalign.MapAlignError) as e:
            c.info("nope")
        assert e.value.code == grpc.StatusCode.NOT_FOUND


def test_align_is_right_and_equals_the_cpp_client(site, server):
    points = mapalign.read_cloud(str(site["sub"]))
    with mapalign.Client(server) as c:
        r = c.align(points, "site", seed=42)
        # The wire enum (estimator_kind) for a named estimator: the same answer as the default's.
        by_enum = c.align(points, "site", seed=42, estimator="ransac")
    assert len(by_enum) == len(r)
    assert np.allclose(by_enum[0].T, r[0].T, atol=1e-9)
    assert len(r) >= 1
    assert r.map_id == "site" and r.timings_ms["total"] > 0
    h = r[0]
    assert h.T.shape == (4, 4) and h.covariance is None or h.covariance.shape == (6, 6)
    et, er = pose_error(h.T, site["truth"])
    assert et < 0.5 and er < 2.0, (et, er)
    # The same request through mapalign-client: the same JSON, timings aside.
    cpp = _run([CLIENT, "--server", server, "align", "--map-id", "site", "--submap",
                str(site["sub"]), "--json"])
    assert cpp.returncode == 0, cpp.stderr
    py = _run([sys.executable, "-m", "mapalign", "--server", server, "align", "--map-id", "site",
               "--submap", str(site["sub"]), "--json"], env=os.environ)
    assert py.returncode == 0, py.stderr
    a, b = json.loads(cpp.stdout), json.loads(py.stdout)
    for j in (a, b):
        j.pop("timings_ms")
    assert a.keys() == b.keys()
    assert a["diagnostics"] == b["diagnostics"]
    assert len(a["hypotheses"]) == len(b["hypotheses"])
    for x, y in zip(a["hypotheses"], b["hypotheses"]):
        assert x.keys() == y.keys()
        assert np.allclose(x["T_map_submap"], y["T_map_submap"], atol=1e-9)
        assert x["confidence"] == pytest.approx(y["confidence"], abs=1e-12)


def test_align_far_from_the_origin_returns_poses_for_the_points_as_given(site, server):
    points = mapalign.read_cloud(str(site["sub"]))
    offset = np.array([250000.0, -40000.0, 100.0])
    # Every hypothesis (min_confidence 0): what is tested is where the poses put the points, and
    # float32 rounding far out can move an indoor answer's probability across the default cut.
    with mapalign.Client(server) as c:
        near = c.align(points, "site", min_confidence=0)
        far = c.align(points + offset, "site", min_confidence=0)
    assert near and far
    # far[0].T applies to p + offset as near[0].T to p: the two put the sub-map's points in the
    # same places (the matrices themselves differ by the offset, so they are not compared).
    p_near = points @ near[0].T[:3, :3].T + near[0].T[:3, 3]
    p_far = (points + offset) @ far[0].T[:3, :3].T + far[0].T[:3, 3]
    assert np.abs(p_far - p_near).max() < 0.05
    et, er = pose_error(far[0].T @ wire.translate(offset), site["truth"])
    assert et < 0.5 and er < 2.0, (et, er)


def test_bad_input_raises_with_the_status(server):
    with mapalign.Client(server) as c:
        with pytest.raises(mapalign.MapAlignError) as e:
            c.align(np.full((10, 3), np.nan), "site")
        assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT
        with pytest.raises(mapalign.MapAlignError) as e:
            c.align(np.random.default_rng(1).normal(size=(2000, 3)), "unknown-map")
        assert e.value.code == grpc.StatusCode.NOT_FOUND
        # The server's google.rpc.ErrorInfo, from the grpc-status-details-bin trailer.
        assert e.value.reason == "UNKNOWN_MAP"
        assert e.value.metadata == {"map_id": "unknown-map"}
        assert e.value.retry_delay is None
        assert "UNKNOWN_MAP" in str(e.value)
        # An estimator the wire enum does not name goes by name, and the server names the
        # accepted ones.
        with pytest.raises(mapalign.MapAlignError) as e:
            c.align(np.random.default_rng(1).normal(size=(2000, 3)), "site", estimator="teaser")
        assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT
        assert "ransac, fgr, clique" in str(e.value)
        # The grid mode goes as the wire enum; an unknown one is refused before sending.
        with pytest.raises(mapalign.MapAlignError) as e:
            c.align(np.random.default_rng(1).normal(size=(2000, 3)), "site", grid="sometimes")
        assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT
        assert "auto, only or off" in str(e.value)
        pb = mapalign.client.pb
        assert c._params(grid="only").grid_mode == pb.GRID_MODE_ONLY
        assert c._params().grid_mode == pb.GRID_MODE_UNSPECIFIED
        with pytest.raises(ValueError):
            c.align(np.zeros((5, 2)), "site")
    with mapalign.Client("127.0.0.1:1", timeout=5) as c:
        with pytest.raises(mapalign.MapAlignError) as e:
            c.maps()
        assert e.value.code == grpc.StatusCode.UNAVAILABLE
    # The CLI's exit codes: 2 bad input, 3 the server or the network.
    bad = _run([sys.executable, "-m", "mapalign", "--server", server, "align", "--map-id",
                "site", "--submap", "/nonexistent.pcd"], env=os.environ)
    assert bad.returncode == 2
    down = _run([sys.executable, "-m", "mapalign", "--server", "127.0.0.1:1", "maps"],
                env=os.environ)
    assert down.returncode == 3


def test_upload_then_align_into_the_uploaded_map(site, server):
    points = mapalign.read_cloud(str(site["map"]))
    with mapalign.Client(server) as c:
        info = c.upload_map("uploaded", points)
        assert info["state"] == "READY" and info["input_points"] == len(points)
        r = c.align(mapalign.read_cloud(str(site["sub"])), "uploaded")
        assert r
        et, er = pose_error(r[0].T, site["truth"])
        assert et < 0.5 and er < 2.0, (et, er)


def test_localize_streams_updates_then_the_fused_map(site, server):
    with open(site["dir"] / "run" / "manifest.json") as f:
        manifest = json.load(f)
    run_dir = site["dir"] / "run"

    def scans():
        for i, s in enumerate(manifest["scans"][:SCANS]):
            yield i, wire.matrix_from_wire(s["T_odom_scan"]), mapalign.read_cloud(
                str(run_dir / s["file"]))

    with mapalign.Client(server) as c:
        updates = list(c.localize(scans(), "site"))
        assert updates and updates[-1].seq == SCANS - 1 and updates[-1].scans == SCANS
        assert all(u.submap_points > 0 for u in updates)
        bt = c.octomap("site")
        assert bt.startswith(b"# Octomap OcTree binary file")
        grid = c.traversability("site", want_png=True)
        assert grid["classes"].shape == grid["ground_height"].shape
        assert grid["traversable"] + grid["not_traversable"] + grid["unknown"] == \
            grid["classes"].size
        assert grid["png"].startswith(b"\x89PNG")
        with pytest.raises(mapalign.MapAlignError) as e:
            c.traversability("site", bbox=(1, 1, 1, 0, 0, 0))
        assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT


# --- retries of "busy, retry later" refusals ---------------------------------------------------

BUSY_DELAY = 0.2  # the busy server's --busy-retry-delay [s]


@pytest.fixture(scope="module")
def busy_server(site):
    """mapalign-server on 127.0.0.1 with one Align/UploadMap stream slot and one Localize session
    slot (--max-streams 1 --max-sessions 1), a short RetryInfo delay, and a READY map `small` (a
    third of the site's map points, uploaded); its address."""
    d = site["dir"]
    port_file = d / "busy_port"
    log = open(d / "busy_server.log", "w")
    p = subprocess.Popen([SERVER, "--listen", "127.0.0.1:0", "--port-file", str(port_file),
                          "--insecure", "--voxel-size", "0.5", "--max-streams", "1",
                          "--max-sessions", "1", "--busy-retry-delay", str(BUSY_DELAY)],
                         stdout=log, stderr=log)
    try:
        end = time.monotonic() + 120
        while not (port_file.exists() and port_file.read_text().strip()):
            assert p.poll() is None, (d / "busy_server.log").read_text()
            assert time.monotonic() < end, "no port after 120 s"
            time.sleep(0.05)
        address = "127.0.0.1:" + port_file.read_text().strip()
        with mapalign.Client(address) as c:
            c.upload_map("small", mapalign.read_cloud(str(site["map"]))[::3])
        yield address
    finally:
        p.send_signal(signal.SIGTERM)
        p.wait(timeout=60)
        log.close()


def _stub_channel(address):
    """A channel of its own and the generated stubs module, for calls the tests hold open."""
    from mapalign.v1 import mapalign_pb2 as pb, mapalign_pb2_grpc as pbg
    return grpc.insecure_channel(address), pb, pbg


class _Hold:
    """Holds the server's only Align stream slot (kind "align") or Localize session slot
    ("localize") with a call that sends its first message and then waits until release()."""

    def __init__(self, address, kind):
        self._channel, self._pb, pbg = _stub_channel(address)
        self._kind = kind
        self._stub = pbg.AlignmentServiceStub(self._channel)
        self._released = threading.Event()
        self._call = None

    def _requests(self):
        pb = self._pb
        if self._kind == "align":  # a header that announces points, then none until released
            cloud = pb.CloudHeader(point_count=1000, layout=pb.POINT_LAYOUT_XYZ_F32_LE)
            yield pb.AlignRequest(header=pb.AlignRequest.Header(map_id="small", cloud=cloud))
        else:
            yield pb.LocalizeRequest(start=pb.LocalizeRequest.Start(map_id="small"))
        self._released.wait(120)

    def _start(self):
        if self._kind == "align":
            self._call = self._stub.Align.future(self._requests(), timeout=120)
        else:
            self._call = self._stub.Localize(self._requests(), timeout=120)

    def acquire(self, probe):
        """Starts the holding call and returns the MapAlignError of `probe()` (a call refused
        while the slot is held) once it says the slot is held. A probe that finds the slot free
        must fail at once (an unknown map); a holding call that lost the race is started again."""
        self._start()
        end = time.monotonic() + 60
        while True:
            with pytest.raises(mapalign.MapAlignError) as e:
                probe()
            if e.value.code == grpc.StatusCode.RESOURCE_EXHAUSTED:
                return e.value
            assert e.value.code == grpc.StatusCode.NOT_FOUND, e.value
            assert time.monotonic() < end, "the holding call never got the slot"
            if self._call.done():  # refused while the probe had the slot
                self._start()
            time.sleep(0.02)

    def release(self):
        """Ends the holding call: the slot is free once the server sees it end."""
        self._released.set()
        self._call.cancel()
        self._channel.close()


def _no_scans():
    return iter(())


def test_busy_refusals_are_reported_at_once_without_retries(busy_server):
    retried = []
    no_retry = mapalign.RetryOptions(max_attempts=1, on_retry=lambda e, w: retried.append(w))
    with mapalign.Client(busy_server, retry=None) as off, \
            mapalign.Client(busy_server, retry=no_retry) as one, \
            mapalign.Client(busy_server, retry={"max_attempts": 1}) as as_dict:
        points = np.random.default_rng(2).normal(size=(2000, 3))
        hold = _Hold(busy_server, "align")
        try:
            e = hold.acquire(lambda: off.align(points, "nope"))
            assert e.reason == "STREAMS_FULL"
            assert e.retry_delay == pytest.approx(BUSY_DELAY)
            for c in (one, as_dict):
                with pytest.raises(mapalign.MapAlignError) as e2:
                    c.align(points, "small")
                assert e2.value.code == grpc.StatusCode.RESOURCE_EXHAUSTED
                assert e2.value.reason == "STREAMS_FULL" and e2.value.retry_delay is not None
        finally:
            hold.release()
        hold = _Hold(busy_server, "localize")
        try:
            e = hold.acquire(lambda: list(off.localize(_no_scans(), "nope")))
            assert e.reason == "SESSIONS_FULL"
            assert e.retry_delay == pytest.approx(BUSY_DELAY)
            with pytest.raises(mapalign.MapAlignError) as e2:
                list(one.localize(_no_scans(), "small"))
            assert e2.value.reason == "SESSIONS_FULL"
        finally:
            hold.release()
    assert retried == []


def _release_after_first_retry(hold):
    """on_retry callback and the thread that frees `hold`'s slot once a call has been refused."""
    refused = threading.Event()
    waits = []

    def on_retry(error, wait):
        assert error.code == grpc.StatusCode.RESOURCE_EXHAUSTED and error.retry_delay is not None
        waits.append(wait)
        refused.set()

    def release():
        assert refused.wait(60), "the call was never refused"
        hold.release()

    return on_retry, threading.Thread(target=release, daemon=True), waits


def test_busy_align_is_retried_until_the_slot_is_free(site, busy_server):
    points = mapalign.read_cloud(str(site["sub"]))
    junk = np.random.default_rng(4).normal(size=(2000, 3))
    with mapalign.Client(busy_server, retry=None) as probe:
        hold = _Hold(busy_server, "align")
        hold.acquire(lambda: probe.align(junk, "nope"))
    on_retry, releaser, waits = _release_after_first_retry(hold)
    releaser.start()
    try:
        # Enough attempts that the release is seen, whatever the machine's load.
        retry = mapalign.RetryOptions(max_attempts=50, max_total=60.0, on_retry=on_retry)
        with mapalign.Client(busy_server, retry=retry) as c:
            r = c.align(points, "small")
    finally:
        hold.release()
        releaser.join(60)
    assert r.map_id == "small"
    assert waits and all(BUSY_DELAY <= w <= BUSY_DELAY * 1.2 + 1e-9 for w in waits), waits


def test_busy_localize_is_retried_with_the_scans_sent_so_far(site, busy_server):
    with open(site["dir"] / "run" / "manifest.json") as f:
        manifest = json.load(f)
    run_dir = site["dir"] / "run"
    read = []  # seq of the scans the client took from the generator: each once

    def scans():
        for i, s in enumerate(manifest["scans"][:3]):
            read.append(i)
            yield i, wire.matrix_from_wire(s["T_odom_scan"]), mapalign.read_cloud(
                str(run_dir / s["file"]))

    with mapalign.Client(busy_server, retry=None) as probe:
        hold = _Hold(busy_server, "localize")
        hold.acquire(lambda: list(probe.localize(_no_scans(), "nope")))
    on_retry, releaser, waits = _release_after_first_retry(hold)
    releaser.start()
    try:
        retry = mapalign.RetryOptions(max_attempts=50, max_total=60.0, on_retry=on_retry)
        with mapalign.Client(busy_server, retry=retry) as c:
            updates = list(c.localize(scans(), "small"))
    finally:
        hold.release()
        releaser.join(60)
    assert waits
    assert read == [0, 1, 2]
    # Whatever the refused attempt sent was sent again: the session saw every scan.
    assert updates and updates[-1].seq == 2 and updates[-1].scans == 3


def test_busy_retries_give_up_after_the_total_time(busy_server):
    waits = []
    retry = mapalign.RetryOptions(max_attempts=100, max_total=1.0,
                                  on_retry=lambda e, w: waits.append(w))
    with mapalign.Client(busy_server, retry=None) as probe, \
            mapalign.Client(busy_server, retry=retry) as c:
        hold = _Hold(busy_server, "localize")
        try:
            hold.acquire(lambda: list(probe.localize(_no_scans(), "nope")))
            t0 = time.monotonic()
            with pytest.raises(mapalign.MapAlignError) as e:
                list(c.localize(_no_scans(), "small"))
            elapsed = time.monotonic() - t0
        finally:
            hold.release()
    assert e.value.code == grpc.StatusCode.RESOURCE_EXHAUSTED
    assert e.value.reason == "SESSIONS_FULL" and e.value.retry_delay is not None
    # Retried (waits of 0.2-0.24 s), but no retry started after 1 s: far fewer than 100 attempts.
    assert 1 <= len(waits) <= 5, waits
    assert sum(waits) <= 1.0
    assert elapsed < 30, elapsed


def _busy_rpc_error(delay):
    """A grpc.RpcError as the server's SESSIONS_FULL refusal: RESOURCE_EXHAUSTED with ErrorInfo
    and RetryInfo (`delay` [s]) in the grpc-status-details-bin trailer."""
    from google.rpc import error_details_pb2, status_pb2
    status = status_pb2.Status(code=grpc.StatusCode.RESOURCE_EXHAUSTED.value[0], message="busy")
    status.details.add().Pack(error_details_pb2.ErrorInfo(reason="SESSIONS_FULL"))
    retry = error_details_pb2.RetryInfo()
    retry.retry_delay.nanos = int(delay * 1e9)
    status.details.add().Pack(retry)

    class Busy(grpc.RpcError):
        def code(self):
            return grpc.StatusCode.RESOURCE_EXHAUSTED

        def details(self):
            return "busy"

        def trailing_metadata(self):
            return (("grpc-status-details-bin", status.SerializeToString()),)

    return Busy()


class _ScriptedLocalize:
    """Stands in for a Client's AlignmentService stub: attempt i of Localize reads the start and
    then `reads` scans (None: all), answers `updates` LocalizeResponses, then fails busy (`busy`)
    or ends. `received` holds each attempt's scan seqs."""

    def __init__(self, script):
        self._script = script
        self.received = []

    def Localize(self, requests, timeout=None, metadata=None):
        reads, updates, busy = self._script[len(self.received)]
        got = []
        self.received.append(got)
        from mapalign.v1 import mapalign_pb2 as pb

        class Call:
            def __iter__(self):
                it = iter(requests)
                assert next(it).HasField("start")
                for r in it:
                    got.append(r.scan.seq)
                    if reads is not None and len(got) == reads:
                        break
                for _ in range(updates):
                    yield pb.LocalizeResponse(seq=got[-1], scans=len(got))
                if busy:
                    raise _busy_rpc_error(0.01)

            def cancel(self):
                pass

        return Call()


def _counted_scans(n, taken):
    for i in range(n):
        taken.append(i)
        yield i, np.eye(4), np.full((10, 3), float(i))


def test_localize_retries_only_before_its_first_update_with_the_scans_sent_so_far():
    cases = [
        # Refused after two scans: the retry sends them again, then the rest.
        ([(2, 0, True), (None, 1, False)], 4, [[0, 1], [0, 1, 2, 3]], None),
        # Refused after an update: not retried.
        ([(None, 1, True)], 4, [[0, 1, 2, 3]], "SESSIONS_FULL"),
        # Refused after more scans than are kept for a retry: not retried.
        ([(65, 0, True)], 70, [list(range(65))], "SESSIONS_FULL"),
    ]
    for script, n, received, refused in cases:
        waits, taken = [], []
        retry = mapalign.RetryOptions(on_retry=lambda e, w: waits.append(w))
        with mapalign.Client("127.0.0.1:1", retry=retry) as c:
            stub = _ScriptedLocalize(script)
            c._align = stub
            updates = []
            if refused:
                with pytest.raises(mapalign.MapAlignError) as e:
                    for u in c.localize(_counted_scans(n, taken), "m"):
                        updates.append(u)
                assert e.value.reason == refused and e.value.retry_delay == pytest.approx(0.01)
            else:
                updates = list(c.localize(_counted_scans(n, taken), "m"))
        assert stub.received == received, script
        assert len(waits) == len(script) - 1, script
        assert len(updates) == sum(u for _, u, _ in script)
        assert taken == sorted(set(taken)), "each scan is taken from the generator once"
    # Without retries the first refusal is the answer.
    with mapalign.Client("127.0.0.1:1", retry=None) as c:
        c._align = _ScriptedLocalize([(2, 0, True)])
        with pytest.raises(mapalign.MapAlignError) as e:
            list(c.localize(_counted_scans(4, []), "m"))
        assert e.value.code == grpc.StatusCode.RESOURCE_EXHAUSTED
        assert c._align.received == [[0, 1]]

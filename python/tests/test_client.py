"""The Python client against a real mapalign-server on loopback (CTest python_client_test, which
sets MAPALIGN_SERVER, MAPALIGN_CLIENT and MAPALIGN_TOOL to the built binaries)."""
import json
import os
import signal
import subprocess
import sys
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
    with mapalign.Client(server) as c:
        near = c.align(points, "site")
        far = c.align(points + offset, "site")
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

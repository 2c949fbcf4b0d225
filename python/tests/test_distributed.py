"""pathguide.distributed on a two-node Ray cluster on this machine.

The cluster is a head started with ``ray start --head --node-ip-address=127.0.0.1`` and a second
node joined with ``ray start --address``, one CPU each, in a temporary directory of their own,
with a random authentication token. Ray 2.61 replaces 127.0.0.1 by the machine's reachable
address and binds its servers to every interface, so ``scripts/test.sh`` runs these tests in a
network namespace of their own with only the loopback interface (and sets
``PATHGUIDE_LOOPBACK_ONLY=1``, on which the fixture checks that every node is on 127.0.0.1);
run elsewhere, the token keeps others out. The fixture stops
both nodes when the tests end, pass or fail: it ends the processes that carry its temporary
directory on their command line, and their children, by pid.

Every distributed image is compared bit for bit with a local ``pathguide.render`` of the same
scene, integrator, spp, seed and cache.
"""

import os
import pathlib
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time

import pytest

import pathguide
from conftest import CBOX, REPO

ray = pytest.importorskip("ray")
import pathguide.distributed as distributed  # noqa: E402

RAY = str(pathlib.Path(sys.executable).with_name("ray"))
CHUNK_TITLE = b"ray::_render_chunk_task"


def free_ports(n):
    socks = [socket.socket() for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def processes():
    """{pid: (cmdline bytes, parent pid)} of every process."""
    out = {}
    for p in os.listdir("/proc"):
        if not p.isdigit():
            continue
        try:
            with open(f"/proc/{p}/cmdline", "rb") as f:
                cmd = f.read()
            with open(f"/proc/{p}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        out[int(p)] = (cmd, ppid)
    return out


def cluster_pids(marker):
    """The processes whose command line names `marker`, and all their descendants."""
    ps = processes()
    me = {os.getpid(), os.getppid()}
    mine = {p for p, (cmd, _) in ps.items() if marker.encode() in cmd and p not in me}
    grew = True
    while grew:
        grew = False
        for p, (_, ppid) in ps.items():
            if ppid in mine and p not in mine and p not in me:
                mine.add(p)
                grew = True
    return mine


def chunk_workers():
    """Pids of Ray workers running a chunk now (Ray titles a busy worker ``ray::<task>``)."""
    return [p for p, (cmd, _) in processes().items() if cmd.startswith(CHUNK_TITLE)]


def stop(marker):
    pids = cluster_pids(marker)
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for p in pids:
            try:
                os.kill(p, sig)
            except OSError:
                pass
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and any(os.path.exists(f"/proc/{p}") for p in pids):
            time.sleep(0.1)


@pytest.fixture(scope="module")
def cluster():
    """A two-node local Ray cluster (1 CPU per node); the driver is connected to it."""
    temp = tempfile.mkdtemp(prefix="pgray-", dir="/tmp")  # short: Ray's socket paths are long
    token = os.path.join(temp, "token")
    with open(token, "w") as f:
        f.write(secrets.token_hex(32))
    env = dict(os.environ, RAY_AUTH_TOKEN_PATH=token)
    env.pop("RAY_ADDRESS", None)
    saved = {k: os.environ.get(k) for k in ("RAY_AUTH_TOKEN_PATH", "RAY_ADDRESS")}
    os.environ["RAY_AUTH_TOKEN_PATH"] = token
    os.environ.pop("RAY_ADDRESS", None)
    common = ["--node-ip-address=127.0.0.1", "--num-cpus=1", "--disable-usage-stats",
              "--object-store-memory=150000000"]

    def node_ports():
        p = free_ports(6)
        return [f"--node-manager-port={p[0]}", f"--object-manager-port={p[1]}",
                f"--metrics-export-port={p[2]}", f"--dashboard-agent-listen-port={p[3]}",
                f"--dashboard-agent-grpc-port={p[4]}", f"--runtime-env-agent-port={p[5]}"]

    gcs, dash = free_ports(2)
    address = f"127.0.0.1:{gcs}"
    try:
        for args in (
            ["--head", f"--port={gcs}", f"--temp-dir={temp}", "--include-dashboard=false",
             f"--dashboard-port={dash}"],
            [f"--address={address}"],
        ):
            r = subprocess.run([RAY, "start", *args, *common, *node_ports()], env=env,
                               capture_output=True, text=True, timeout=180)
            assert r.returncode == 0, f"ray start {args[0]} failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
        ray.init(address=address, log_to_driver=False)
        deadline = time.monotonic() + 60
        while len([n for n in ray.nodes() if n["Alive"]]) < 2:
            assert time.monotonic() < deadline, "the second node did not join"
            time.sleep(0.5)
        if os.environ.get("PATHGUIDE_LOOPBACK_ONLY") == "1":
            addresses = {n["NodeManagerAddress"] for n in ray.nodes() if n["Alive"]}
            assert addresses == {"127.0.0.1"}, f"the nodes are not on the loopback address: {addresses}"
        yield address
    finally:
        try:
            ray.shutdown()
        finally:
            stop(temp)
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
            shutil.rmtree(temp, ignore_errors=True)


@pytest.fixture(scope="module")
def gaussian_cbox(tmp_path_factory):
    """A copy of the Cornell box with a Gaussian filter (its splats cross tile borders)."""
    d = tmp_path_factory.mktemp("cbox-gaussian") / "cbox"
    shutil.copytree(CBOX.parent, d, ignore=shutil.ignore_patterns("reference*", "*.png"))
    xml = (d / "scene.xml").read_text().replace('<rfilter type="box" />', '<rfilter type="gaussian" />')
    assert "gaussian" in xml
    (d / "scene.xml").write_text(xml)
    return d / "scene.xml"


def same_bits(a, b):
    return a.image.tobytes() == b.image.tobytes() and a.variance.tobytes() == b.variance.tobytes()


def test_distributed_images_are_the_local_ones_bit_for_bit(cluster, gaussian_cbox, tmp_path):
    scene = pathguide.Scene(gaussian_cbox, resolution=(40, 24))
    for chunks in (None, 5):
        dist = distributed.render(scene, integrator="path", spp=12, seed=7, chunks=chunks, progress=False)
        local = pathguide.render(scene, integrator="path", spp=12, seed=7, chunks=chunks)
        assert same_bits(dist, local), f"path, chunks={chunks}"
        d = dist.stats["distributed"]
        assert d["nodes"] == 2
        n = len(d["chunks"])
        assert n == (12 if chunks is None else 4), d["chunks"]  # 12 spp: passes of 1; 5 chunks: of 3
        assert [(c["first"], c["end"]) for c in d["chunks"]][:2] == ([(0, 1), (1, 2)] if chunks is None else [(0, 3), (3, 6)])
        assert set(dist.stats) == set(pathguide.STATS_KEYS) | {"distributed"}
        assert dist.stats["spp"] == 12 and dist.spp == 12
        assert dist.stats["image_mean"] == local.stats["image_mean"]
    # A learning integrator, trained once on a worker; its cache then renders locally the same.
    cache = tmp_path / "product.pgc"
    opts = dict(passes=2, photons=20000, importons=20000)
    dist = distributed.render(scene, integrator="product", spp=8, seed=2, save_guiding=cache, progress=False, **opts)
    assert dist.stats["distributed"]["training"]["worker"].startswith("worker ")
    local = pathguide.render(scene, integrator="product", spp=8, seed=2, load_guiding=cache, **opts)
    assert same_bits(dist, local), "product from the cache trained on a worker"
    assert dist.stats["cache_records"] == local.stats["cache_records"] > 0
    # `guided` from a loaded cache (frozen), in chunks of 2.
    guided_cache = tmp_path / "guided.pgc"
    pathguide.train(scene, integrator="guided", spp=4, seed=1).save(guided_cache)
    dist = distributed.render(scene, integrator="guided", spp=8, seed=4, chunks=4, load_guiding=guided_cache,
                              progress=False)
    local = pathguide.render(scene, integrator="guided", spp=8, seed=4, chunks=4, load_guiding=guided_cache)
    assert same_bits(dist, local), "guided from a loaded cache"


def test_a_killed_worker_is_replaced_and_the_image_is_unchanged(cluster):
    scene = pathguide.Scene(CBOX, resolution=(96, 96))
    args = dict(integrator="path", spp=256, seed=11, chunks=4)
    result, failure = {}, []

    def run():
        try:
            result["r"] = distributed.render(scene, progress=False, timeout=240, **args)
        except BaseException as e:  # noqa: BLE001 - reported below
            failure.append(e)

    t = threading.Thread(target=run)
    t.start()
    killed = None
    deadline = time.monotonic() + 120
    while killed is None and t.is_alive() and time.monotonic() < deadline:
        busy = chunk_workers()
        if busy:
            killed = busy[0]
            time.sleep(0.3)  # well inside its chunk (about 2 s of one thread)
            os.kill(killed, signal.SIGKILL)
        else:
            time.sleep(0.05)
    t.join(300)
    assert not t.is_alive(), "the render did not finish"
    assert not failure, f"the render failed: {failure[0]!r}"
    assert killed is not None, "no chunk was seen running"
    dist = result["r"]
    local = pathguide.render(scene, threads=2, **args)
    assert same_bits(dist, local)
    assert dist.stats["spp"] == 256


def test_a_worker_that_cannot_load_the_scene_is_one_clear_error(cluster, tmp_path):
    broken = tmp_path / "cbox"
    shutil.copytree(CBOX.parent, broken, ignore=shutil.ignore_patterns("reference*", "*.png"))
    mesh = broken / "meshes" / "cbox_smallbox.obj"
    mesh.write_text("v 0 0 0\nv 1 0 0\nf 1 2 7\n")
    with pytest.raises(distributed.DistributedError) as e:
        distributed.render(broken / "scene.xml", integrator="path", spp=4, progress=False)
    message = str(e.value)
    # One line, although both nodes failed alike.
    assert message.count("\n") == 0 and message.endswith("(and 1 more worker alike)"), message
    assert message.startswith("worker ") and e.value.worker in message, message
    assert "cannot load the scene" in message, message
    # The file as the caller knows it, not the worker's temporary copy.
    assert str(mesh) in message, message
    assert "pathguide-" not in message.replace(str(tmp_path), ""), message


def test_a_cache_of_another_scene_is_refused_by_every_worker(cluster, tmp_path):
    foreign = tmp_path / "glossy-box.pgc"
    other = pathguide.Scene(REPO / "scenes" / "glossy-box" / "scene.xml", resolution=(16, 16))
    pathguide.train(other, integrator="product", passes=1, photons=5000, importons=5000).save(foreign)
    scene = pathguide.Scene(CBOX, resolution=(16, 16))
    # The local render refuses it too (--load-guiding's check).
    with pytest.raises(pathguide.PathguideError, match="another scene"):
        pathguide.render(scene, integrator="product", spp=1, load_guiding=foreign)
    with pytest.raises(distributed.DistributedError) as e:
        distributed.render(scene, integrator="product", spp=4, load_guiding=foreign, progress=False)
    message = str(e.value)
    assert "refused by every worker (2 nodes)" in message, message
    lines = [l for l in message.splitlines()[1:] if "refuses the guiding cache" in l]
    assert len(lines) == 2, message
    assert all("trained on another scene" in l for l in lines), message
    nodes = {n["NodeID"][:8] for n in ray.nodes() if n["Alive"]}
    assert {l.split("node ")[1][:8] for l in lines} == nodes, message


def test_ctrl_c_cancels_the_tasks_and_returns_nothing(cluster):
    # The render runs in a driver process of its own, which gets the SIGINT: a Ctrl-C sent to
    # pytest's own process could land outside the render (in Ray's threads or pytest) and end
    # the session before the cluster fixture stops the cluster.
    script = (
        "import sys, pathguide, pathguide.distributed as d\n"
        f"scene = pathguide.Scene({str(CBOX)!r}, resolution=(96, 96))\n"
        "try:\n"
        f"    d.render(scene, integrator='path', spp=4096, chunks=64, seed=1, progress=False, timeout=120, address={cluster!r})\n"
        "    print('IMAGE', flush=True)\n"
        "except KeyboardInterrupt:\n"
        "    print('INTERRUPTED', flush=True)\n"
        "    sys.exit(130)\n"
    )
    driver = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not chunk_workers() and driver.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert driver.poll() is None, f"the driver ended early: {driver.communicate()}"
        assert chunk_workers(), "no chunk was seen running"
        fired = time.monotonic()
        driver.send_signal(signal.SIGINT)
        out, err = driver.communicate(timeout=60)
        assert time.monotonic() - fired < 30
        assert "INTERRUPTED" in out and "IMAGE" not in out, (out, err[-3000:])
        assert driver.returncode == 130, (driver.returncode, err[-3000:])
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.communicate()
    # The chunks are cancelled: no worker goes on rendering.
    deadline = time.monotonic() + 30
    while chunk_workers() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not chunk_workers(), "chunk tasks still run after Ctrl-C"


def test_what_cannot_be_distributed_is_refused(cluster):
    with pytest.raises(distributed.DistributedError, match="ppg"):
        distributed.render(CBOX, integrator="ppg", spp=4)
    with pytest.raises(distributed.DistributedError, match="no such scene file"):
        distributed.render(REPO / "no-such-scene.xml", integrator="path", spp=4)


def test_local_chunks_split_the_samples_into_passes(cbox):
    """``render(chunks=N)``: passes of ceil(spp / N) samples, the ranges ``_sample_passes`` gives."""
    from pathguide import _native

    assert _native._sample_passes(cbox, "path", 10, chunks=4) == [(0, 3), (3, 6), (6, 9), (9, 10)]
    assert _native._sample_passes(cbox, "path", 64) == [(k, k + 2) for k in range(0, 64, 2)]
    with pytest.raises(ValueError, match="chunks"):
        pathguide.render(cbox, integrator="path", time=1.0, chunks=2)
    with pytest.raises(ValueError, match="chunks"):
        pathguide.render(cbox, integrator="path", spp=4, chunks=0)
    with pytest.raises(pathguide.PathguideError, match="learns while it renders"):
        _native._sample_passes(cbox, "guided", 8)
    r = pathguide.render(cbox, integrator="path", spp=10, chunks=4)
    assert [p["spp"] for p in r.stats["passes"]] == [3, 6, 9, 10]

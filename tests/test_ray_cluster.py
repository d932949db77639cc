"""Ray on a cluster of two nodes: a head and a second node started on this machine with `ray start` (the
one way docs/howto/run-on-ray.md gives), one CPU each, with token authentication and a small object store.

The smoke sweep runs on it with ``--backend ray --ray-address``. The second node is killed mid-sweep
(SIGKILL of its raylet): the sweep finishes on the head, or stops with one line and resumes, and its
artifacts are byte-identical to the local pool's. Then the driver is killed, and the same command resumes
to the same artifacts. At the end no process of either node is left. Slow: about 20 minutes on 2 cores.
"""

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from introspect.experiments.config import SweepConfig
from introspect.experiments.jobs import reproduce
from introspect.experiments.sweep.launchers import _watcher
from introspect.rundir import RESULT_FILE

pytestmark = pytest.mark.slow
pytest.importorskip("ray")

BIN = Path(sys.executable).parent
SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
NODE = ["--num-cpus=1", "--object-store-memory=100000000", "--disable-usage-stats", "--node-ip-address=127.0.0.1",
        "--block"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Node:
    """One ``ray start --block`` in a process session of its own: stopping the session stops the node."""

    def __init__(self, args: list[str], env: dict[str, str], log: Path):
        self.log = log.open("w")
        self.proc = subprocess.Popen([str(BIN / "ray"), "start", *args, *NODE], env=env, stdout=self.log,
                                     stderr=subprocess.STDOUT, start_new_session=True)

    def processes(self) -> dict[int, int]:
        return _watcher.descendants({self.proc.pid})

    def raylet(self) -> int:
        found = [pid for pid in self.processes() if b"raylet/raylet" in Path(f"/proc/{pid}/cmdline").read_bytes()]
        assert len(found) == 1, found
        return found[0]

    def stop(self) -> None:
        try:
            os.killpg(self.proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        self.log.close()


class TwoNodes:
    def __init__(self, env: dict[str, str], port: int, logs: Path):
        self.env, self.port, self.logs = env, port, logs
        self.address = f"127.0.0.1:{port}"
        self.nodes: list[Node] = []
        self.live = 0  # nodes started and not killed
        self.seen: dict[int, int] = {}  # every process the nodes ever had: none may outlive the test

    def start_head(self, temp: Path) -> None:
        self.nodes.append(Node(["--head", f"--port={self.port}", "--include-dashboard=false", f"--temp-dir={temp}"],
                               self.env, self.logs / "head.log"))
        self.live = 1
        self.wait_for_live_nodes()

    def add_node(self) -> Node:
        node = Node([f"--address={self.address}"], self.env, self.logs / f"node{len(self.nodes)}.log")
        self.nodes.append(node)
        self.live += 1
        self.wait_for_live_nodes()  # (a node killed before is counted once the head has seen it die)
        return node

    def kill(self, node: Node) -> set[int]:
        """The node is lost: SIGKILL of its raylet, then the rest of its processes go with its machine. Returns
        the processes it had (its workers among them)."""
        had = node.processes()
        self.seen.update(had)
        os.kill(node.raylet(), signal.SIGKILL)
        node.stop()
        self.live -= 1
        return set(had)

    def alive(self) -> int:
        code = "import ray; ray.init(address=%r, log_to_driver=False); print(sum(n['Alive'] for n in ray.nodes()))"
        r = subprocess.run([sys.executable, "-c", code % self.address], env=self.env, capture_output=True, text=True,
                           timeout=120)
        return int(r.stdout.strip().splitlines()[-1]) if r.returncode == 0 and r.stdout.strip() else 0

    def wait_for_live_nodes(self) -> None:
        deadline = time.time() + 180
        while self.alive() != self.live:
            assert time.time() < deadline, f"the cluster never had {self.live} live nodes"
            time.sleep(1)
        for node in self.nodes:
            self.seen.update(node.processes())

    def stop(self) -> None:
        for node in self.nodes:
            self.seen.update(node.processes())
        for node in reversed(self.nodes):
            node.stop()


@pytest.fixture
def cluster(tmp_path) -> Iterator[TwoNodes]:
    temp = Path(tempfile.mkdtemp(prefix="rt", dir="/tmp"))  # short: Ray's socket paths must fit in 107 bytes
    token = temp / "token"
    token.write_text(secrets.token_hex(32))  # the form `ray get-auth-token --generate` writes
    env = {**os.environ, "RAY_AUTH_TOKEN_PATH": str(token), "RAY_USAGE_STATS_ENABLED": "0"}
    two = TwoNodes(env, _free_port(), tmp_path)
    try:
        two.start_head(temp / "r")
        two.add_node()
        yield two
    finally:
        two.stop()
        deadline = time.time() + 30
        while _watcher.still_running(two.seen) and time.time() < deadline:
            time.sleep(0.5)
        left = _watcher.still_running(two.seen)
        _watcher.stop(left, grace=1.0)  # nothing leaks into the tests that follow
        shutil.rmtree(temp, ignore_errors=True)
        assert not left, f"processes of the cluster left running: {sorted(left)}"


def _driver(cluster: TwoNodes, out: Path) -> subprocess.Popen:
    return subprocess.Popen([str(BIN / "introspect"), "reproduce", "--preset", "smoke", "--out", str(out),
                             "--backend", "ray", "--ray-address", cluster.address, "--json"],
                            env=cluster.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finished_runs(out: Path) -> int:
    return len(list((out / "runs").rglob(RESULT_FILE))) if (out / "runs").is_dir() else 0


def _until(what, timeout: float, proc: subprocess.Popen) -> None:
    deadline = time.time() + timeout
    while not what():
        assert proc.poll() is None, f"the sweep ended first: {proc.communicate()[1][-2000:]}"
        assert time.time() < deadline, "timed out"
        time.sleep(0.5)


def _job_processes(out: Path) -> set[int]:
    """The worker processes that ran the sweep's finished jobs, from their cost records."""
    records = [json.loads(p.read_text()) for p in (out / "costs").rglob("*.json")]
    return {r["pid"] for r in records if "pid" in r}


def _same_as(reference: Path, out: Path) -> None:
    sys.path.insert(0, str(SCRIPTS))
    try:
        import sweep_identity
    finally:
        sys.path.remove(str(SCRIPTS))
    assert sweep_identity.compare(reference, out) == []


def test_the_smoke_sweep_survives_a_lost_node_and_a_killed_driver(cluster, tmp_path):
    reference = tmp_path / "local"
    assert reproduce(SweepConfig("smoke", workers=2), reference, progress=False).failed == []

    # the second node dies under the sweep
    lost = tmp_path / "lost-node"
    proc = _driver(cluster, lost)
    _until(lambda: _finished_runs(lost) >= 2, 1200, proc)
    on_lost_node = cluster.kill(cluster.nodes[1])
    _, err = proc.communicate(timeout=1800)
    if proc.returncode != 0:  # stopped: one line, then the same command resumes on what is left
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err[-2000:]
        proc = _driver(cluster, lost)
        _, err = proc.communicate(timeout=1800)
    assert proc.returncode == 0, err[-2000:]
    _same_as(reference, lost)
    assert _job_processes(lost) & on_lost_node, "no job ran on the second node: the cluster was one node"

    # a node joins again; the driver is killed mid-sweep and the same command resumes
    cluster.add_node()
    killed = tmp_path / "killed-driver"
    proc = _driver(cluster, killed)
    _until(lambda: _finished_runs(killed) >= 2, 1200, proc)
    proc.kill()
    proc.communicate()
    proc = _driver(cluster, killed)
    _, err = proc.communicate(timeout=1800)
    assert proc.returncode == 0, err[-2000:]
    _same_as(reference, killed)

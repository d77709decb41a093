"""A Ray cluster of two nodes on this machine, for tests: a head and a second node, each
a ``ray start --block`` process of its own with one CPU and a custom resource that names
it (``head``, ``second``), so a test places a task or an actor on either node.

Use it from a test module (the fixture is module-scoped: the two nodes take about 8 s
to start, and every test of the module shares them)::

    from tests.ray_cluster import RayCluster, connected, ray_cluster  # noqa: F401

    pytestmark = pytest.mark.slow

    def test_something_on_the_second_node(ray_cluster: RayCluster) -> None:
        with connected(ray_cluster):  # ray.init(address=...), both nodes alive, shutdown
            import ray
            ...  # f.options(resources={"second": 0.5}).remote(): runs on the second node
            assert node_id == ray_cluster.node_id("second")

A console joins it as any process would: ``PLBA_RAY_ADDRESS=ray_cluster.address`` (the
front must then be the only driver connected at a time, or share the cluster knowingly).
Each node has one CPU: an actor that reserves it (Ray's default for an actor's placement
is one CPU) leaves that node no CPU for tasks, so give long-lived actors
``num_cpus=0`` (or a fraction) and their node's resource (``resources={"second": 0.01}``).
A task's workers import the project from this worktree: the nodes get ``PYTHONPATH``
with its root first.

Ports. Every port Ray lets ``ray start`` set is a free one picked here: the head's GCS
(``--port``), each node's node manager, object manager, dashboard agent (listen and
gRPC), runtime-env agent and metrics export ports, a range of worker ports each, the
head's dashboard port (``--include-dashboard=false`` still starts a minimal dashboard
process that binds it) and, when Ray's client is installed (``grpc``), the client
server's port (``ray start`` refuses the option without it, and then starts no client
server). Ray's own temporary files go under the test's ``tmp_path`` when the path is
short enough for Ray's Unix sockets (107 bytes), else in a short directory under
``/tmp`` that the fixture links from ``tmp_path`` and removes.

Addresses. Both nodes are started with ``--node-ip-address 127.0.0.1``, but Ray turns a
loopback address into the machine's own (``ray._private.services.
resolve_ip_for_localhost``), so the nodes advertise that address, and Ray's GCS and
raylets listen on every interface whatever the flag says: the cluster is reachable from
the machine's network while it runs (seconds, on free ports).

Stopping. Never ``ray stop``: it stops every Ray process of the user on the machine,
other people's clusters included. The fixture sends SIGTERM to its own two ``ray start
--block`` processes (each stops the processes it started), then SIGKILL to any process
of the cluster that survived (their pids, taken while the cluster ran), and fails the
test run if one is still alive.
"""

from __future__ import annotations

import ctypes
import importlib.util
import json
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RAY = Path(sys.executable).with_name("ray")
LOOPBACK = "127.0.0.1"
WORKER_PORTS = 24
"""Worker ports per node (each worker and driver of the node takes one)."""
STARTED = "Ray runtime started"
"""What ``ray start`` prints once its node runs."""
START_TIMEOUT_S = 120.0
STOP_TIMEOUT_S = 30.0
SOCKET_ROOM = 66
"""Bytes Ray appends to a node's temp dir for its longest Unix socket
(``/h/session_<date>_<time>_<µs>_<pid>/sockets/plasma_store``)."""
SOCKET_LIMIT = 107
PR_SET_PDEATHSIG = 1


@dataclass(frozen=True)
class RayNode:
    """One ``ray start --block`` process and the resource that names its node."""

    resource: str
    process: subprocess.Popen[bytes]
    log: Path


@dataclass
class RayCluster:
    """A running two-node cluster.

    Attributes:
        address: the head's GCS address, ``127.0.0.1:<port>``, for
            ``ray.init(address=...)`` or ``PLBA_RAY_ADDRESS``.
        temp_dir: Ray's temporary files (``h/``: the head's, ``s/``: the second node's;
            their ``session_*/logs`` hold every process's log).
        nodes: the head's and the second node's ``ray start`` processes.
    """

    address: str
    temp_dir: Path
    nodes: dict[str, RayNode] = field(default_factory=dict)

    def node_id(self, resource: str) -> str:
        """The Ray node id of the node with ``resource`` (``head`` or ``second``); call it
        while connected (:func:`connected`).

        Raises:
            KeyError: no alive node has that resource.
        """
        import ray

        for node in ray.nodes():
            if node["Alive"] and resource in node["Resources"]:
                return str(node["NodeID"])
        raise KeyError(f"no alive node has the resource {resource!r}")


def _bind(port: int) -> socket.socket | None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        sock.bind(("", port))
    except OSError:
        sock.close()
        return None
    return sock


def reserve_ports(
    singles: int, ranges: int, size: int = WORKER_PORTS
) -> tuple[list[int], list[range]]:
    """``singles`` free ports and ``ranges`` runs of ``size`` consecutive free ports, all
    distinct: every one is held bound (on all interfaces, as Ray binds them) until all
    are found, then released for Ray to take."""
    held: list[socket.socket] = []
    try:
        ports: list[int] = []
        for _ in range(singles):
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.bind(("", 0))
            held.append(sock)
            ports.append(sock.getsockname()[1])
        runs: list[range] = []
        rng = random.Random()
        for _ in range(ranges):
            for _attempt in range(200):
                start = rng.randrange(20000, 60000 - size)
                run = range(start, start + size)
                bound = [s for p in run if p not in ports and (s := _bind(p)) is not None]
                if len(bound) == size:
                    held.extend(bound)
                    runs.append(run)
                    break
                for sock in bound:
                    sock.close()
            else:
                raise RuntimeError(f"found no {size} consecutive free ports")
        return ports, runs
    finally:
        for sock in held:
            sock.close()


def _temp_root(base: Path, stack: ExitStack) -> Path:
    """Where the nodes keep their temporary files: ``base/ray`` if Ray's sockets fit
    under it, else a short directory in /tmp linked from ``base/ray`` (removed after)."""
    wanted = base / "ray"
    if len(str(wanted)) + SOCKET_ROOM <= SOCKET_LIMIT:
        wanted.mkdir(parents=True)
        return wanted
    short = Path(tempfile.mkdtemp(prefix="ray-", dir="/tmp"))
    stack.callback(shutil.rmtree, short, ignore_errors=True)
    wanted.symlink_to(short, target_is_directory=True)
    return short


def _environment() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    return env


def _node_arguments(ports: list[int], workers: range, resource: str, temp_dir: Path) -> list[str]:
    manager, objects, agent, agent_grpc, runtime_env, metrics = ports
    return [
        "--block",
        "--node-ip-address",
        LOOPBACK,
        "--node-manager-port",
        str(manager),
        "--object-manager-port",
        str(objects),
        "--dashboard-agent-listen-port",
        str(agent),
        "--dashboard-agent-grpc-port",
        str(agent_grpc),
        "--runtime-env-agent-port",
        str(runtime_env),
        "--metrics-export-port",
        str(metrics),
        "--min-worker-port",
        str(workers.start),
        "--max-worker-port",
        str(workers.stop - 1),
        "--num-cpus",
        "1",
        "--resources",
        json.dumps({resource: 1}),
        "--temp-dir",
        str(temp_dir),
        "--disable-usage-stats",
    ]


def _die_with_parent() -> None:
    """In the child before ``exec``: SIGTERM it when the test process dies (even by
    SIGKILL), so a killed test run leaves no cluster behind."""
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def _launch(resource: str, arguments: list[str], log: Path) -> RayNode:
    with log.open("wb") as out:
        process = subprocess.Popen(
            [str(RAY), "start", *arguments],
            stdout=out,
            stderr=subprocess.STDOUT,
            env=_environment(),
            cwd=ROOT,
            start_new_session=True,  # a ^C in the test run reaches it only through us
            preexec_fn=_die_with_parent,
        )
    return RayNode(resource=resource, process=process, log=log)


def _wait_started(node: RayNode) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while STARTED not in node.log.read_text(errors="replace"):
        if node.process.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(
                f"the {node.resource} Ray node did not start (exit {node.process.poll()}):\n"
                + node.log.read_text(errors="replace")[-4000:]
            )
        time.sleep(0.2)


def _descendants(root: int) -> dict[int, str]:
    """The processes below ``root``, by pid, with their start time (to tell a reused pid)."""
    children: dict[int, list[int]] = {}
    started: dict[int, str] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        pid = int(entry.name)
        children.setdefault(int(fields[1]), []).append(pid)
        started[pid] = fields[19]
    out: dict[int, str] = {}
    todo = list(children.get(root, []))
    while todo:
        pid = todo.pop()
        out[pid] = started[pid]
        todo.extend(children.get(pid, []))
    return out


def _alive(pid: int, started: str) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    fields = stat[stat.rindex(")") + 2 :].split()
    return fields[19] == started and fields[0] != "Z"


def _stop(nodes: list[RayNode]) -> None:
    """Stop the nodes (the second first) and everything they started; raises if a
    process of theirs outlives SIGKILL."""
    processes: dict[int, str] = {}
    for node in nodes:
        processes.update(_descendants(node.process.pid))
    for node in reversed(nodes):
        if node.process.poll() is None:
            node.process.send_signal(signal.SIGTERM)
            try:
                node.process.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                node.process.kill()
                node.process.wait(STOP_TIMEOUT_S)
    deadline = time.monotonic() + STOP_TIMEOUT_S
    while any(_alive(p, s) for p, s in processes.items()) and time.monotonic() < deadline:
        time.sleep(0.2)
    for pid, started in processes.items():
        if _alive(pid, started):
            os.kill(pid, signal.SIGKILL)
    time.sleep(0.5)
    left = [pid for pid, started in processes.items() if _alive(pid, started)]
    if left:
        raise RuntimeError(f"Ray processes {left} survived SIGKILL")


@contextmanager
def two_node_cluster(base: Path) -> Iterator[RayCluster]:
    """Start a head and a second node (see the module docstring) with their files under
    ``base``; stop both on exit."""
    client = importlib.util.find_spec("grpc") is not None
    ports, workers = reserve_ports(2 + 6 + 6 + (1 if client else 0), 2)
    gcs, dashboard, *rest = ports
    head_ports, second_ports, client_ports = rest[:6], rest[6:12], rest[12:]
    with ExitStack() as stack:
        temp = _temp_root(base, stack)
        nodes: list[RayNode] = []
        stack.callback(_stop, nodes)
        head = [
            "--head",
            "--port",
            str(gcs),
            "--include-dashboard=false",
            "--dashboard-port",
            str(dashboard),
            *(["--ray-client-server-port", str(client_ports[0])] if client else []),
            *_node_arguments(head_ports, workers[0], "head", temp / "h"),
        ]
        nodes.append(_launch("head", head, temp / "head.log"))  # stopped even if it fails
        _wait_started(nodes[-1])
        address = f"{LOOPBACK}:{gcs}"
        second = [
            "--address",
            address,
            *_node_arguments(second_ports, workers[1], "second", temp / "s"),
        ]
        nodes.append(_launch("second", second, temp / "second.log"))
        _wait_started(nodes[-1])
        yield RayCluster(address=address, temp_dir=temp, nodes={n.resource: n for n in nodes})


@contextmanager
def connected(cluster: RayCluster, timeout_s: float = 60.0) -> Iterator[None]:
    """``ray.init(address=cluster.address)`` in this process until exit, once both nodes
    are alive in the cluster's view; ``ray.shutdown()`` after (the cluster runs on)."""
    import ray

    ray.init(address=cluster.address)
    try:
        deadline = time.monotonic() + timeout_s
        while sum(1 for n in ray.nodes() if n["Alive"]) < len(cluster.nodes):
            if time.monotonic() > deadline:
                raise RuntimeError(f"the cluster's nodes are not all alive: {ray.nodes()}")
            time.sleep(0.2)
        yield
    finally:
        ray.shutdown()


@pytest.fixture(scope="module")
def ray_cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RayCluster]:
    """A two-node Ray cluster for the test module (:func:`two_node_cluster`)."""
    with two_node_cluster(tmp_path_factory.mktemp("rc")) as cluster:
        yield cluster

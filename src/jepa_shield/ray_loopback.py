"""A Ray cluster of several nodes on this machine, bound to loopback: for tests, and for trying
the Ray backend before a real cluster.

    python -m jepa_shield.ray_loopback --nodes 2 -- jepa-shield collect --backend ray ...

starts the cluster, runs the command with `RAY_ADDRESS` pointing at it, and always shuts the
cluster down. The head is `ray start --head --block --node-ip-address=127.0.0.1`. Every further
node starts a Ray worker node the way `ray start --address` does (Ray's own `Node`), in a process
of its own: the CLI refuses a second node while Ray is confined to loopback, and outside that mode
rewrites 127.0.0.1 to the machine's external address (and then listens on every interface). Each
node runs in a process group of its own (its Ray workers, which lead groups of their own, exit
with their raylet), so killing one (a node failure) or shutting the cluster down touches no other
process.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

# Ray confined to loopback, no token file from the home directory, no usage reports.
LOOPBACK_ENV = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_AUTH_MODE": "disabled",
                "RAY_USAGE_STATS_ENABLED": "0"}  # fmt: skip
_READY = "ray-loopback node up"
OBJECT_STORE_BYTES = 256 * 2**20  # per node: bounded, episodes are megabytes


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# A node's agents on ports chosen here: a raylet waits only 15 s for agents that pick their own
# to report them, which a loaded machine misses (the raylet then aborts).
AGENT_PORTS = (
    "metrics_agent_port",
    "metrics_export_port",
    "dashboard_agent_listen_port",
    "runtime_env_agent_port",
)
_CLI_FLAGS = ("--dashboard-agent-grpc-port", "--metrics-export-port",
              "--dashboard-agent-listen-port", "--runtime-env-agent-port")  # fmt: skip


class LoopbackCluster:
    """Nodes started on construction, each a process group; `shutdown()` kills every one."""

    def __init__(self, nodes: int = 2, cpus: int = 1, env: dict[str, str] | None = None,
                 timeout_s: float = 300.0) -> None:  # fmt: skip
        # Short: Ray's socket paths below it must fit in 107 characters.
        self.root = Path(tempfile.mkdtemp(prefix="jsray-", dir="/tmp"))
        self.port = _free_port()
        self.env = {**os.environ, **LOOPBACK_ENV, "RAY_TMPDIR": str(self.root), **(env or {})}
        self.nodes: list[subprocess.Popen[bytes]] = []
        self.timeout_s = timeout_s
        try:
            self._spawn(lambda: [
                         sys.executable, "-c", "from ray.scripts.scripts import main; main()",
                         "start",
                         "--head", "--block", "--node-ip-address=127.0.0.1", f"--port={self.port}",
                         *(f"{flag}={_free_port()}" for flag in _CLI_FLAGS),
                         f"--num-cpus={cpus}", "--num-gpus=0", "--include-dashboard=false",
                         f"--object-store-memory={OBJECT_STORE_BYTES}", "--disable-usage-stats",
                         f"--temp-dir={self.root}"], "Ray runtime started")  # fmt: skip
            for _ in range(nodes - 1):
                self.add_node(cpus)
        except BaseException:
            self.shutdown()
            raise

    @property
    def address(self) -> str:
        return f"127.0.0.1:{self.port}"

    def add_node(self, cpus: int = 1) -> int:
        """Start one more worker node; returns its index in `nodes`."""
        self._spawn(lambda: [sys.executable, "-m", "jepa_shield.ray_loopback", "--node",
                             self.address, "--cpus", str(cpus), "--temp-dir", str(self.root),
                             "--ports", ",".join(str(_free_port()) for _ in AGENT_PORTS)],
                    _READY)  # fmt: skip
        return len(self.nodes) - 1

    def _spawn(self, command: Callable[[], list[str]], ready: str, attempts: int = 5) -> None:
        """Start a node and wait for it; again (fresh ports) where its raylet gave up waiting
        for its agents (a loaded machine)."""
        for attempt in range(attempts):
            log = self.root / f"node-{len(self.nodes)}-{attempt}.log"
            with open(log, "wb") as f:
                proc = subprocess.Popen(command(), stdout=f, stderr=subprocess.STDOUT, env=self.env,
                                        start_new_session=True)  # fmt: skip
            _set_priority(proc, STARTUP_NICE)
            try:
                deadline = time.monotonic() + self.timeout_s
                while ready not in log.read_text(errors="replace"):
                    if proc.poll() is not None or time.monotonic() > deadline:
                        break
                    time.sleep(0.5)
                else:
                    _set_priority(proc, 0)
                    self.nodes.append(proc)
                    return
            finally:
                if proc not in self.nodes:
                    _killpg(proc, signal.SIGKILL)
                    proc.wait()
        fatal = [line for f in self.root.glob("session_*/logs/raylet*.out")
                 for line in f.read_text(errors="replace").splitlines()
                 if "Check failed" in line]  # fmt: skip
        raise RuntimeError(f"Ray node {len(self.nodes)} did not start in {attempts} attempts:\n"
                           f"{log.read_text(errors='replace')[-2000:]}\n"
                           f"{chr(10).join(fatal)}")  # fmt: skip

    def kill_node(self, index: int) -> None:
        """SIGKILL every process of one node at once: a node failure as the cluster sees it."""
        _killpg(self.nodes[index], signal.SIGKILL)
        self.nodes[index].wait()

    def shutdown(self) -> None:
        for proc in reversed(self.nodes):  # worker nodes first, the head last
            _killpg(proc, signal.SIGTERM)
        for proc in self.nodes:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
            _killpg(proc, signal.SIGKILL)  # what SIGTERM left of the group
            proc.wait()
        shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self) -> LoopbackCluster:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()


# A node starts at a raised priority, then drops to the normal one: its raylet waits only 15 s
# for its agents (Python processes importing Ray), and on a loaded machine a new session's
# scheduling group, which holds every process of the node, misses that.
STARTUP_NICE = -10


def _set_priority(proc: subprocess.Popen[Any], nice: int) -> None:
    """The nice value of the node's scheduling group (its session's autogroup, where the kernel
    has them) and of its processes so far."""
    try:
        Path(f"/proc/{proc.pid}/autogroup").write_text(str(nice))
    except OSError:
        pass
    try:
        os.setpriority(os.PRIO_PGRP, proc.pid, nice)
    except OSError:  # not permitted here: the normal priority
        pass


def _killpg(proc: subprocess.Popen[Any], sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)  # the group the node's session leader heads
    except ProcessLookupError:
        return
    if sig == signal.SIGKILL:  # wait until the kernel has removed every member
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            try:
                os.killpg(proc.pid, 0)
            except ProcessLookupError:
                return
            proc.poll()
            time.sleep(0.1)


def _serve_node(address: str, cpus: int, temp_dir: str, ports: dict[str, int]) -> None:
    """A worker node in this process: Ray's raylet and its workers, until killed."""
    from ray._private.node import Node
    from ray._private.parameter import RayParams

    # Ray's own annotations of these parameters are narrower than the values it accepts.
    settings: dict[str, Any] = {
        "gcs_address": address, "num_cpus": cpus, "num_gpus": 0, "temp_dir": temp_dir,
        "node_ip_address": "127.0.0.1", "include_log_monitor": False, "node_manager_port": 0,
        "object_store_memory": OBJECT_STORE_BYTES, **ports,
    }
    params = RayParams(**settings)
    Node(params, head=False, shutdown_at_exit=True, spawn_reaper=True)
    print(_READY, flush=True)
    while True:
        time.sleep(3600)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m jepa_shield.ray_loopback", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--nodes", type=int, default=2)
    ap.add_argument("--cpus", type=int, default=1, help="CPUs per node.")
    ap.add_argument("--node", metavar="ADDRESS", help=argparse.SUPPRESS)
    ap.add_argument("--temp-dir", help=argparse.SUPPRESS)
    ap.add_argument("--ports", help=argparse.SUPPRESS)
    ap.add_argument(
        "command", nargs=argparse.REMAINDER, help="-- COMMAND...: run with RAY_ADDRESS set."
    )
    args = ap.parse_args(argv)
    if args.node:
        _serve_node(
            args.node,
            args.cpus,
            args.temp_dir,
            dict(zip(AGENT_PORTS, map(int, args.ports.split(",")), strict=True)),
        )
        return 0
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        ap.error("no command to run (-- COMMAND ...)")
    with LoopbackCluster(args.nodes, args.cpus) as cluster:
        print(f"ray_loopback: {args.nodes} nodes at {cluster.address}", file=sys.stderr, flush=True)
        return subprocess.call(command, env={**cluster.env, "RAY_ADDRESS": cluster.address})


if __name__ == "__main__":
    sys.exit(main())

"""Test doubles for the edge tests: a toy embodiment, a deterministic scorer whose behaviour a
test controls across processes, and a server process whose replies can be dropped or corrupted.

Nothing here imports torch: a spawned server process starts in well under a second.
"""

from __future__ import annotations

import multiprocessing as mp
import socket
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from jepa_shield.edge.keys import ServerKeys
from jepa_shield.edge.server import RankingServer, ServerConfig
from jepa_shield.embodiment.spec import Embodiment, parse_embodiment
from jepa_shield.types import ActionChunks, Observation, RiskEstimate

# Fault switches shared with the server process (indices into Control.flags).
DELAY_MS, DROP, CORRUPT, RAISE, HANG, SCORED = range(6)
N_FLAGS = 6


def toy_embodiment(name: str = "toy_arm") -> Embodiment:
    return parse_embodiment(
        {
            "name": name,
            "kind": "arm",
            "control": "ee_twist",
            "live_channels": ["ee_vx", "ee_vy", "ee_vz", "gripper"],
            "dt": 0.05,
            "limits": {"brake_decel_mps2": 2.0, "reaction_time_s": 0.05, "ee_lin_vel": 1.0},
        }
    )


def expected_p_coll(actions: np.ndarray) -> np.ndarray:
    """The fake world model's collision risk: grows with the mean commanded speed. [K]"""
    m = np.abs(actions).mean(axis=(1, 2))
    return m / (1.0 + m)


class FakeScorer:
    """Deterministic ranking; `u` echoes the observation stamp so a test can check freshness."""

    def __init__(self, flags: Any = None) -> None:
        self.flags = flags

    def _flag(self, i: int) -> int:
        return int(self.flags[i]) if self.flags is not None else 0

    def score(self, obs: Observation, cand: ActionChunks, emb: Any) -> RiskEstimate:
        if self.flags is not None:
            self.flags[SCORED] += 1
        if self._flag(RAISE):
            raise RuntimeError("injected scorer failure")
        if self._flag(HANG):
            time.sleep(2.0)
        delay = self._flag(DELAY_MS) / 1000.0
        if delay:
            time.sleep(delay)
        p = expected_p_coll(cand.actions)  # [K]
        z = np.zeros_like(p)
        return RiskEstimate(p_prog=1.0 - p, p_coll=p, p_stuck=z, p_fail=z, u=z + obs.stamp)


class FaultyServer(RankingServer):
    """A real RankingServer whose outgoing rankings a test can drop or corrupt (the network)."""

    def __init__(self, *args: Any, flags: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.flags = flags

    def _send(self, sock: Any, identity: bytes, frames: list[Any]) -> None:
        is_ranking = len(frames) > 1  # only rankings carry a tensor frame
        if is_ranking and self.flags[DROP]:
            return
        if is_ranking and self.flags[CORRUPT]:
            tensor = bytearray(bytes(frames[1]))
            frames = [frames[0], bytes(tensor[:-3])]  # truncated tensor frame
        super()._send(sock, identity, frames)


def serve(
    endpoint: str, keys: ServerKeys, flags: Any, compute_timeout_s: float, max_kib: int, emb: str
) -> None:
    """Server process entry point (spawned)."""
    from jepa_shield.edge.wire import WireLimits
    from jepa_shield.embodiment import load_embodiment

    cfg = ServerConfig(
        compute_timeout_s=compute_timeout_s, limits=WireLimits(max_payload_bytes=max_kib * 1024)
    )
    embs = [toy_embodiment() if emb == "toy_arm" else load_embodiment(emb)]
    FaultyServer(FakeScorer(flags), embs, keys, endpoint, cfg, flags=flags).serve_forever()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class ServerProcess:
    """A RankingServer in its own process on 127.0.0.1, restartable on the same port."""

    keys: ServerKeys
    compute_timeout_s: float = 1.0
    max_kib: int = 1024
    emb: str = "toy_arm"

    def __post_init__(self) -> None:
        self.ctx = mp.get_context("spawn")
        self.flags = self.ctx.Array("i", N_FLAGS, lock=False)
        self.endpoint = f"tcp://127.0.0.1:{free_port()}"
        self.proc: Any = None

    def start(self) -> ServerProcess:
        self.proc = self.ctx.Process(
            target=serve,
            args=(
                self.endpoint,
                self.keys,
                self.flags,
                self.compute_timeout_s,
                self.max_kib,
                self.emb,
            ),
            daemon=True,
        )
        self.proc.start()
        return self

    def kill(self) -> None:
        if self.proc is not None and self.proc.is_alive():
            self.proc.kill()
            self.proc.join(5.0)

    def set(self, flag: int, value: int) -> None:
        self.flags[flag] = value

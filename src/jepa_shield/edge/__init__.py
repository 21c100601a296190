"""Asynchronous world-model ranking over the network (paper Sec. "Edge--Cloud Execution").

The proposer, shield and fallback ladder stay on the robot; `RankingServer` serves any
`types.Scorer` on an edge machine and `AsyncRanker` is the robot-side `types.Scorer` that consumes
the most recent fresh ranking without ever blocking the control step for long.
"""

from jepa_shield.edge.client import STATUSES, AsyncRanker, ClientConfig
from jepa_shield.edge.keys import ClientKeys, KeyFileError, ServerKeys, ephemeral_pair, generate
from jepa_shield.edge.server import RankingServer, ServerConfig
from jepa_shield.edge.wire import WireError, WireLimits

__all__ = [
    "STATUSES",
    "AsyncRanker",
    "ClientConfig",
    "ClientKeys",
    "KeyFileError",
    "RankingServer",
    "ServerConfig",
    "ServerKeys",
    "WireError",
    "WireLimits",
    "ephemeral_pair",
    "generate",
]

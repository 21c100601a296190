"""ZeroMQ CURVE keys for the robot-edge link: generation, on-disk layout, loading.

Layout of a key directory (`jepa-shield keys --out DIR`):

    DIR/server.key           server public key        (copy to every robot)
    DIR/server.key_secret    server secret key        (stays on the edge server)
    DIR/<robot>.key          robot public key
    DIR/<robot>.key_secret   robot secret key         (stays on that robot)
    DIR/authorized/<robot>.key   public keys the server accepts (one file per robot)

The server needs `server.key_secret` and `authorized/`; a robot needs its own `.key_secret` and
`server.key`. Secret files are written with mode 0600.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import zmq
import zmq.auth

SERVER_NAME = "server"
AUTHORIZED_DIR = "authorized"


class KeyFileError(ValueError):
    """A missing or unreadable key file."""


@dataclass(frozen=True)
class ServerKeys:
    public: bytes  # z85
    secret: bytes
    authorized: frozenset[bytes]  # z85 public keys of the robots allowed to connect

    @staticmethod
    def from_dir(key_dir: str | Path) -> ServerKeys:
        d = Path(key_dir)
        public, secret = _load(d / f"{SERVER_NAME}.key_secret")
        auth_dir = d / AUTHORIZED_DIR
        if not auth_dir.is_dir():
            raise KeyFileError(f"{auth_dir}: no authorized client keys directory")
        allowed = frozenset(_load(p, secret=False)[0] for p in sorted(auth_dir.glob("*.key")))
        if not allowed:
            raise KeyFileError(f"{auth_dir}: no *.key files; no robot could connect")
        return ServerKeys(public, secret, allowed)


@dataclass(frozen=True)
class ClientKeys:
    public: bytes
    secret: bytes
    server_public: bytes

    @staticmethod
    def from_dir(key_dir: str | Path, name: str = "robot") -> ClientKeys:
        d = Path(key_dir)
        public, secret = _load(d / f"{name}.key_secret")
        server_public, _ = _load(d / f"{SERVER_NAME}.key", secret=False)
        return ClientKeys(public, secret, server_public)


def ephemeral_pair(n_clients: int = 1) -> tuple[ServerKeys, list[ClientKeys]]:
    """In-memory keys (tests, loopback benchmarks): one server and `n_clients` authorized robots."""
    s_pub, s_sec = zmq.curve_keypair()
    clients = [ClientKeys(*zmq.curve_keypair(), server_public=s_pub) for _ in range(n_clients)]
    return ServerKeys(s_pub, s_sec, frozenset(c.public for c in clients)), clients


def generate(key_dir: str | Path, clients: tuple[str, ...] = ("robot",)) -> list[Path]:
    """Create the server pair (if absent) and one authorized pair per client name."""
    d = Path(key_dir)
    (d / AUTHORIZED_DIR).mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    names = ([] if (d / f"{SERVER_NAME}.key_secret").exists() else [SERVER_NAME]) + list(clients)
    for name in names:
        if name != SERVER_NAME and (d / f"{name}.key_secret").exists():
            raise KeyFileError(f"{d / name}.key_secret exists; refusing to overwrite a robot's key")
        public_file, secret_file = zmq.auth.create_certificates(str(d), name)
        os.chmod(secret_file, 0o600)
        written += [Path(public_file), Path(secret_file)]
        if name != SERVER_NAME:
            shutil.copy(public_file, d / AUTHORIZED_DIR / f"{name}.key")
    return written


def _load(path: Path, secret: bool = True) -> tuple[bytes, bytes]:
    if not path.is_file():
        raise KeyFileError(f"{path}: key file not found")
    try:
        public, sec = zmq.auth.load_certificate(str(path))
    except (ValueError, OSError) as e:
        raise KeyFileError(f"{path}: not a ZeroMQ certificate: {e}") from e
    if secret and not sec:
        raise KeyFileError(f"{path}: no secret key in this file")
    return public, sec or b""

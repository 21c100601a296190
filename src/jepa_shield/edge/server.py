"""The edge side: a world-model ranking server over ZeroMQ ROUTER with CURVE authentication.

One I/O thread owns the socket (ZeroMQ sockets are not thread-safe); scoring runs on worker
threads so the I/O loop keeps answering pings, malformed requests and overload while the model
computes. Every request is decoded strictly (edge/wire.py); anything wrong becomes an error reply,
never an exception in the loop. Each request has a compute deadline: past it the robot gets a
`timeout` error at once (a hung scorer keeps its worker, so the server answers `busy` rather than
queueing forever). A newer request from the same robot supersedes its still-queued older one,
because the robot only consumes the most recent ranking.
"""

from __future__ import annotations

import logging
import queue
import socket
import threading
import time
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import zmq
from zmq.auth.thread import ThreadAuthenticator

from jepa_shield.config import config
from jepa_shield.edge import wire
from jepa_shield.edge.keys import ServerKeys
from jepa_shield.types import InputError, RiskEstimate, Scorer, ScorerUnavailable

log = logging.getLogger(__name__)

LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "[::1]")


@config
class ServerConfig:
    compute_timeout_s: float = 1.0  # per request, from arrival to reply
    workers: int = 1  # one model on one device: scoring is serial by default
    max_queue: int = 4  # requests waiting for a worker before new ones get `busy`
    poll_interval_s: float = 0.05
    limits: wire.WireLimits = field(default_factory=wire.WireLimits)
    allow_remote_bind: bool = False  # binding beyond loopback must be asked for


@dataclass
class _Job:
    identity: bytes
    req: wire.RankRequest
    emb: Any
    t_recv: float
    t_start: float = 0.0
    state: str = "queued"  # queued -> running -> done | cancelled
    risk: RiskEstimate | None = None
    error: tuple[str, str] | None = None
    answered: bool = False


class _CurveAllowList:
    """ZAP credentials provider: a client may connect iff its public key is listed."""

    def __init__(self, allowed: Iterable[bytes]) -> None:
        self._allowed = frozenset(allowed)

    def callback(self, domain: str, key: bytes) -> bool:
        return key in self._allowed


def is_loopback(endpoint: str) -> bool:
    if endpoint.startswith(("inproc://", "ipc://")):
        return True
    host = endpoint.split("://", 1)[-1].rsplit(":", 1)[0]
    return host in LOOPBACK_HOSTS


class RankingServer:
    """Serve any `types.Scorer` to authenticated robots. `start()` runs it on a background thread;
    `serve_forever()` blocks (the CLI); `stop()` shuts everything down."""

    def __init__(
        self,
        scorer: Scorer,
        embodiments: Mapping[str, Any] | Iterable[Any],
        keys: ServerKeys,
        bind: str = "tcp://127.0.0.1:5555",
        config: ServerConfig | None = None,
    ) -> None:
        self.config = config or ServerConfig()
        if not is_loopback(bind) and not self.config.allow_remote_bind:
            raise ValueError(
                f"bind {bind!r} is not a loopback address; set allow_remote_bind to serve a network"
            )
        self.scorer = scorer
        self._embodiments: dict[str, Any] = (
            dict(embodiments)
            if isinstance(embodiments, Mapping)
            else {getattr(e, "name", ""): e for e in embodiments}
        )
        self._digests = {n: wire.embodiment_digest(e) for n, e in self._embodiments.items()}
        self.keys = keys
        self.bind = bind
        self.stats: Counter[str] = Counter()
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None
        self._endpoint = ""
        self._start_error: BaseException | None = None
        self._queue: queue.Queue[_Job | None] = queue.Queue()
        self._jobs: list[_Job] = []
        self._lock = threading.Lock()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)

    # ---------------------------------------------------------------- lifecycle
    @property
    def endpoint(self) -> str:
        """The bound endpoint, with the real port when `bind` asked for port 0 or '*'."""
        return self._endpoint

    def start(self, timeout_s: float = 10.0) -> RankingServer:
        self._thread = threading.Thread(target=self._run, name="ranking-server-io", daemon=True)
        self._thread.start()
        for i in range(self.config.workers):
            threading.Thread(target=self._work, name=f"ranking-worker-{i}", daemon=True).start()
        if not self._ready.wait(timeout_s):
            raise RuntimeError("ranking server did not start")
        if self._start_error is not None:
            raise RuntimeError(f"ranking server failed to start: {self._start_error}")
        return self

    def serve_forever(self) -> None:
        self.start()
        try:
            while not self._stop.wait(0.5):
                pass
        except KeyboardInterrupt:
            log.info("interrupted")
        finally:
            self.stop()

    def stop(self) -> None:
        self._stop.set()
        for _ in range(self.config.workers):
            self._queue.put(None)
        self._wake()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def __enter__(self) -> RankingServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ---------------------------------------------------------------- I/O thread
    def _run(self) -> None:
        ctx = zmq.Context()
        auth = ThreadAuthenticator(ctx)
        sock: zmq.Socket | None = None
        try:
            auth.start()
            auth.configure_curve_callback("*", _CurveAllowList(self.keys.authorized))
            sock = ctx.socket(zmq.ROUTER)
            sock.setsockopt(zmq.LINGER, 0)
            # libzmq drops (and disconnects) a peer whose frame exceeds this, before it is
            # buffered; the total over all frames is checked again in wire.check_sizes.
            sock.setsockopt(zmq.MAXMSGSIZE, self.config.limits.max_payload_bytes)
            sock.setsockopt(zmq.RCVHWM, 64)
            sock.setsockopt(zmq.SNDHWM, 64)
            sock.curve_server = True
            sock.curve_publickey = self.keys.public
            sock.curve_secretkey = self.keys.secret
            sock.bind(self.bind)
            self._endpoint = sock.getsockopt_string(zmq.LAST_ENDPOINT)
            log.info(
                "ranking server on %s (%d embodiments)", self._endpoint, len(self._embodiments)
            )
        except Exception as e:  # bad endpoint, port in use: reported by start()
            self._start_error = e
            self._ready.set()
            if sock is not None:
                sock.close()
            auth.stop()
            ctx.term()
            return
        self._ready.set()
        poller = zmq.Poller()
        poller.register(sock, zmq.POLLIN)
        poller.register(self._wake_r.fileno(), zmq.POLLIN)
        poll_ms = max(1, int(self.config.poll_interval_s * 1000))
        try:
            while not self._stop.is_set():
                events = dict(poller.poll(poll_ms))
                if self._wake_r.fileno() in events:
                    self._drain_wake()
                if sock in events:
                    for _ in range(64):  # bounded burst, then service replies
                        try:
                            frames = sock.recv_multipart(flags=zmq.NOBLOCK, copy=False)
                        except zmq.Again:
                            break
                        try:
                            self._handle(sock, frames)
                        except Exception:  # a bug here must cost one request, not the server
                            log.exception("internal error handling a request")
                            self.stats["internal_error"] += 1
                self._reap(sock)
        finally:
            sock.close()
            auth.stop()
            ctx.term()

    def _handle(self, sock: zmq.Socket, frames: list[Any]) -> None:
        if len(frames) < 2:
            self.stats["dropped_no_identity"] += 1
            return
        identity, msg = bytes(frames[0].buffer), frames[1:]
        t_recv = time.monotonic()
        limits = self.config.limits
        try:
            header = wire.decode_request_header(msg, limits)
            if header.type == wire.PING:
                self.stats["pings"] += 1
                self._send(sock, identity, wire.encode_pong(header))
                return
            req = wire.decode_request(msg, limits)
            emb = self._embodiment(req.header)
            req.cand.validate()
            req.obs.validate()
        except wire.WireError as e:
            self._refuse(sock, identity, e.code, str(e), msg)
            return
        except InputError as e:
            self._refuse(sock, identity, "invalid_input", str(e), msg)
            return
        self.stats["requests"] += 1
        self._submit(sock, _Job(identity, req, emb, t_recv))

    def _embodiment(self, header: wire.RequestHeader) -> Any:
        if header.emb not in self._embodiments:
            raise wire.WireError("unknown_embodiment", f"{header.emb!r} is not served here")
        if header.emb_digest != self._digests[header.emb]:
            raise wire.WireError(
                "embodiment_mismatch", f"{header.emb!r}: robot and server specs differ"
            )
        return self._embodiments[header.emb]

    def _refuse(self, sock: zmq.Socket, identity: bytes, code: str, text: str, msg: Any) -> None:
        self.stats[f"refused_{code}"] += 1
        log.debug("refused request: %s", text)
        rid, set_id, t_send = _best_effort_ids(msg, self.config.limits)
        self._send(sock, identity, wire.encode_error(code, text, rid, set_id, t_send))

    def _submit(self, sock: zmq.Socket, job: _Job) -> None:
        with self._lock:
            for old in self._jobs:
                if old.identity == job.identity and old.state == "queued":
                    old.state = "cancelled"
                    old.error = ("superseded", "a newer request from this robot replaced it")
            busy = sum(j.state in ("queued", "running") for j in self._jobs)
            if busy >= self.config.workers + self.config.max_queue:
                job.state = "cancelled"
                job.error = ("busy", f"{busy} requests in flight")
            else:
                self._queue.put(job)
            self._jobs.append(job)
        self._reap(sock)

    def _reap(self, sock: zmq.Socket) -> None:
        """Answer finished, cancelled and overdue jobs; forget answered ones that left a worker."""
        now = time.monotonic()
        deadline = self.config.compute_timeout_s
        with self._lock:
            for job in self._jobs:
                if job.answered:
                    continue
                if job.state in ("queued", "running") and now - job.t_recv > deadline:
                    if job.state == "queued":
                        job.state = "cancelled"
                    job.answered = True
                    self._send_job_error(sock, job, "timeout", f"no result within {deadline} s")
                elif job.state in ("done", "cancelled"):
                    job.answered = True
                    self._answer(sock, job, now)
            self._jobs = [j for j in self._jobs if not (j.answered and j.state != "running")]

    def _answer(self, sock: zmq.Socket, job: _Job, now: float) -> None:
        if job.error is not None:
            self._send_job_error(sock, job, *job.error)
            return
        assert job.risk is not None
        self.stats["rankings"] += 1
        frames = wire.encode_ranking(
            job.req.header, job.risk, job.t_start - job.t_recv, now - job.t_start
        )
        self._send(sock, job.identity, frames)

    def _send_job_error(self, sock: zmq.Socket, job: _Job, code: str, text: str) -> None:
        self.stats[f"error_{code}"] += 1
        h = job.req.header
        self._send(sock, job.identity, wire.encode_error(code, text, h.rid, h.set_id, h.t_send))

    def _send(self, sock: zmq.Socket, identity: bytes, frames: list[Any]) -> None:
        try:
            sock.send_multipart([identity, *frames], flags=zmq.NOBLOCK, copy=False)
        except zmq.ZMQError:  # peer gone or its queue full: the robot copes with a lost reply
            self.stats["send_dropped"] += 1

    # ---------------------------------------------------------------- workers
    def _work(self) -> None:
        while True:
            job = self._queue.get()
            if job is None or self._stop.is_set():
                return
            with self._lock:
                if job.state != "queued":
                    continue
                job.state = "running"
                job.t_start = time.monotonic()
            risk, error = self._score(job)
            with self._lock:
                job.risk, job.error, job.state = risk, error, "done"
            self._wake()

    def _score(self, job: _Job) -> tuple[RiskEstimate | None, tuple[str, str] | None]:
        req = job.req
        try:
            risk = self.scorer.score(req.obs, req.cand, job.emb)
            risk.validate(req.cand.k)
            return risk, None
        except InputError as e:
            return None, ("invalid_input", str(e))
        except ScorerUnavailable as e:
            return None, ("unavailable", str(e))
        except Exception as e:  # a scorer bug must cost one ranking, never the server
            log.exception("scorer failed on request %d", req.rid)
            return None, ("scorer_error", f"{type(e).__name__}: {e}")

    def _wake(self) -> None:
        try:
            self._wake_w.send(b"\0")
        except OSError:  # buffer full: a wake-up is already pending
            pass

    def _drain_wake(self) -> None:
        try:
            while self._wake_r.recv(4096):
                pass
        except OSError:
            pass


def _best_effort_ids(msg: Any, limits: wire.WireLimits) -> tuple[int, int, float]:
    """rid / set_id / t_send of a refused request, when its header is readable, so the robot can
    attribute the error; zeros otherwise."""
    try:
        h = wire.decode_request_header(msg, limits)
        return h.rid, h.set_id, h.t_send
    except wire.WireError:
        return 0, 0, 0.0

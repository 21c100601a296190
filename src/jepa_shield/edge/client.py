"""The robot side: `AsyncRanker`, a `types.Scorer` whose rankings come from an edge server.

The control step calls `score(obs, cand, emb)` every tick. It hands the request to a background
I/O thread (which alone owns the ZeroMQ socket) and returns the most recent ranking of *this*
candidate set (same `set_id` and same contents) whose age is at most Delta_max, waiting at most
`wait_budget_s` for it (0: never wait). Otherwise it raises `ScorerUnavailable` with one status,
and the control step degrades to proposer-plus-shield:

    missing    requested, no reply yet, still younger than Delta_max (or not sent: no link yet)
    timeout    requested more than Delta_max ago and no reply (the request is then re-sent)
    stale      a ranking of this set exists but is older than Delta_max (re-sent)
    mismatch   the only rankings at hand are for another candidate set, or this set id with
               other contents / another K (a reused id never matches new candidates)
    error      the server refused or failed this request (its code is in the message)
    link_down  no message from the server for `link_timeout_s` (heartbeats); the socket is then
               closed and re-created, so the link comes back by itself when the server does

Age is measured on the robot's monotonic clock from the moment the request was submitted, so
the two machines' clocks never need to agree. A DEALER socket (not REQ) is used because a REQ
socket wedges after a lost reply.
"""

from __future__ import annotations

import hashlib
import logging
import socket
import threading
import time
from collections import Counter, OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zmq

from jepa_shield.config import config
from jepa_shield.edge import wire
from jepa_shield.edge.keys import ClientKeys
from jepa_shield.types import ActionChunks, Observation, RiskEstimate, ScorerUnavailable

log = logging.getLogger(__name__)

STATUSES: tuple[str, ...] = ("missing", "timeout", "stale", "mismatch", "error", "link_down")


@config
class ClientConfig:
    delta_max_s: float = 0.3  # Delta_max: oldest ranking the controller may use
    wait_budget_s: float = 0.01  # longest a control step waits for a matching ranking
    heartbeat_s: float = 0.1
    link_timeout_s: float = 0.5  # silence from the server this long = link down, reconnect
    keep_rankings: int = 16  # candidate sets remembered
    samples: int = 4096  # round-trip samples kept for deployment metrics
    limits: wire.WireLimits = field(default_factory=wire.WireLimits)


@dataclass
class _Submission:
    set_id: int
    digest: bytes
    k: int
    rid: int
    t_submit: float
    error: str = ""  # server error code for this rid
    answered: bool = False


@dataclass(frozen=True)
class _Ranking:
    set_id: int
    digest: bytes
    risk: RiskEstimate
    t_submit: float
    t_recv: float


class AsyncRanker:
    """`types.Scorer` backed by a remote `RankingServer`; never blocks longer than the budget."""

    def __init__(
        self,
        endpoint: str,
        keys: ClientKeys,
        config: ClientConfig | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.endpoint = endpoint
        self.keys = keys
        self.config = config or ClientConfig()
        self.clock = clock
        self.counters: Counter[str] = Counter()
        self.rtt_s: deque[float] = deque(maxlen=self.config.samples)  # ranking round trips
        self.net_s: deque[float] = deque(maxlen=self.config.samples)  # round trip - server time
        self.ping_s: deque[float] = deque(maxlen=self.config.samples)
        self.server_s: deque[float] = deque(maxlen=self.config.samples)  # queue + compute
        self._cv = threading.Condition()
        self._rid = 0
        self._outbox: deque[tuple[int, list[Any]]] = deque()
        self._sent: OrderedDict[int, _Submission] = OrderedDict()
        self._current: dict[int, _Submission] = {}  # set_id -> latest submission of that set
        self._rankings: OrderedDict[int, _Ranking] = OrderedDict()
        self._latest_set: int | None = None
        self._link_up = False
        self._emb_digests: dict[int, tuple[Any, str]] = {}
        self._stop = threading.Event()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._ctx = zmq.Context()
        self._thread = threading.Thread(target=self._io, name="async-ranker-io", daemon=True)
        self._thread.start()

    # ---------------------------------------------------------------- control-step side
    def score(self, obs: Observation, cand: ActionChunks, emb: Any) -> RiskEstimate:
        """The fresh ranking of `cand`, or ScorerUnavailable(status) within `wait_budget_s`."""
        digest = _digest(cand.actions)
        now = self.clock()
        with self._cv:
            resent = self._maybe_submit(obs, cand, emb, digest, now)
            deadline = now + self.config.wait_budget_s
            while True:
                status, risk = self._lookup(cand, digest, self.clock())
                remaining = deadline - self.clock()
                if risk is not None or remaining <= 0 or not self._pending(cand.set_id, digest):
                    break
                self._cv.wait(remaining)
            if risk is not None:
                self.counters["ok"] += 1
                return risk
            if status == "missing" and resent:
                status = resent  # this set's previous request went unanswered or aged out
            self.counters[status] += 1
        raise ScorerUnavailable(f"edge ranking for set {cand.set_id}: {status}", status=status)

    @property
    def link_up(self) -> bool:
        with self._cv:
            return self._link_up

    def stats(self) -> dict[str, int]:
        with self._cv:
            return dict(self.counters)

    def close(self) -> None:
        self._stop.set()
        self._wake()
        self._thread.join(timeout=2.0)
        if self._thread.is_alive():  # never hang the caller on shutdown
            log.warning("edge I/O thread did not stop; abandoning its socket")
        else:
            self._ctx.term()
        self._wake_r.close()
        self._wake_w.close()

    def __enter__(self) -> AsyncRanker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _maybe_submit(
        self, obs: Observation, cand: ActionChunks, emb: Any, digest: bytes, now: float
    ) -> str:
        """Send this set unless an equal request is in flight or fresh; re-send once it cannot
        be fresh any more, so a dropped reply costs one Delta_max. Returns why it re-sent
        ("timeout": the last request went unanswered, "stale": its ranking aged out) or ""."""
        sub = self._current.get(cand.set_id)
        resent = ""
        if sub is not None and sub.digest == digest and not sub.error:
            if now - sub.t_submit <= self.config.delta_max_s:
                return ""
            resent = "stale" if sub.answered else "timeout"
        try:
            frames = wire.encode_request(self._rid, obs, cand, emb.name, self._emb_digest(emb), now)
        except (ValueError, TypeError, AttributeError) as e:
            self.counters["encode_failed"] += 1
            log.debug("could not encode request: %s", e)
            return ""
        sub = _Submission(cand.set_id, digest, cand.k, self._rid, now)
        self._rid += 1
        self._current[cand.set_id] = sub
        self._sent[sub.rid] = sub
        while len(self._sent) > 4 * self.config.keep_rankings:
            self._sent.popitem(last=False)
        while len(self._current) > self.config.keep_rankings:
            del self._current[next(iter(self._current))]
        # Only the newest request is worth sending: the server would supersede older ones.
        if self._outbox:
            self.counters["superseded_local"] += len(self._outbox)
            self._outbox.clear()
        self._outbox.append((sub.rid, frames))
        self.counters["submitted"] += 1
        self._wake()
        return resent

    def _lookup(
        self, cand: ActionChunks, digest: bytes, now: float
    ) -> tuple[str, RiskEstimate | None]:
        r = self._rankings.get(cand.set_id)
        same = r is not None and r.digest == digest
        if r is not None and same:
            if r.risk.p_coll.shape != (cand.k,):
                return "mismatch", None
            if now - r.t_submit <= self.config.delta_max_s:
                return "ok", r.risk
        sub = self._current.get(cand.set_id)
        if sub is not None and sub.digest == digest and sub.error:
            return ("timeout" if sub.error == "timeout" else "error"), None
        if not self._link_up:
            return "link_down", None
        if sub is not None and sub.digest == digest and not sub.answered:
            return ("timeout" if now - sub.t_submit > self.config.delta_max_s else "missing"), None
        if same:
            return "stale", None
        if r is not None or (self._latest_set is not None and self._latest_set != cand.set_id):
            return "mismatch", None
        return "missing", None

    def _pending(self, set_id: int, digest: bytes) -> bool:
        """A request for this set and contents is out, unanswered: a reply may still come."""
        sub = self._current.get(set_id)
        return sub is not None and sub.digest == digest and not sub.answered

    def _emb_digest(self, emb: Any) -> str:
        cached = self._emb_digests.get(id(emb))
        if cached is None or cached[0] is not emb:
            cached = (emb, wire.embodiment_digest(emb))
            self._emb_digests = {id(emb): cached}
        return cached[1]

    # ---------------------------------------------------------------- I/O thread
    def _new_socket(self) -> zmq.Socket:
        sock = self._ctx.socket(zmq.DEALER)
        sock.setsockopt(zmq.LINGER, 0)
        sock.setsockopt(zmq.IMMEDIATE, 1)  # queue nothing for a peer that is not connected
        sock.setsockopt(zmq.MAXMSGSIZE, self.config.limits.max_payload_bytes)
        sock.setsockopt(zmq.SNDHWM, 4)
        sock.setsockopt(zmq.RECONNECT_IVL, 50)
        sock.setsockopt(zmq.RECONNECT_IVL_MAX, 500)
        sock.curve_secretkey = self.keys.secret
        sock.curve_publickey = self.keys.public
        sock.curve_serverkey = self.keys.server_public
        sock.connect(self.endpoint)
        return sock

    def _io(self) -> None:
        sock = self._new_socket()
        poller = zmq.Poller()
        poller.register(sock, zmq.POLLIN)
        poller.register(self._wake_r.fileno(), zmq.POLLIN)
        t_created = last_rx = last_ping = self.clock()
        ping_rid = 0
        try:
            while not self._stop.is_set():
                events = dict(poller.poll(max(1, int(self.config.heartbeat_s * 500))))
                if self._wake_r.fileno() in events:
                    self._drain_wake()
                if sock in events:
                    while True:
                        try:
                            frames = sock.recv_multipart(flags=zmq.NOBLOCK, copy=False)
                        except zmq.Again:
                            break
                        last_rx = self.clock()
                        self._on_reply(frames, last_rx)
                self._flush(sock)
                now = self.clock()
                if now - last_ping >= self.config.heartbeat_s:
                    last_ping = now
                    ping_rid += 1
                    _try_send(sock, wire.encode_ping(ping_rid, now))
                if now - max(last_rx, t_created) > self.config.link_timeout_s:
                    # Silence: declare the link down and start over with a fresh socket, which
                    # drops whatever libzmq still queued for the dead connection.
                    self._set_link(False)
                    poller.unregister(sock)
                    sock.close()
                    sock = self._new_socket()
                    poller.register(sock, zmq.POLLIN)
                    t_created = self.clock()
                    self.counters["reconnects"] += 1
        finally:
            sock.close()

    def _flush(self, sock: zmq.Socket) -> None:
        with self._cv:
            batch = list(self._outbox)
            self._outbox.clear()
        for rid, frames in batch:
            if not _try_send(sock, frames):
                # Not sent: no connected peer (IMMEDIATE) or its queue is full. Either way the
                # link is down until the server answers again; the next tick submits again.
                self._set_link(False)
                with self._cv:
                    sub = self._sent.pop(rid, None)
                    if sub is not None and self._current.get(sub.set_id) is sub:
                        del self._current[sub.set_id]
                    self.counters["send_failed"] += 1
                    self._cv.notify_all()

    def _on_reply(self, frames: list[Any], t_recv: float) -> None:
        try:
            reply = wire.decode_reply(frames, self.config.limits)
        except wire.WireError as e:
            with self._cv:
                self.counters["bad_reply"] += 1
            log.debug("bad reply: %s", e)
            return
        h = reply.header
        with self._cv:
            if not self._link_up:
                self._link_up = True
                self.counters["link_up"] += 1
            if h.type == wire.PONG:
                self.ping_s.append(t_recv - h.t_send)
                self._cv.notify_all()
                return
            sub = self._sent.get(h.rid)
            if sub is None or sub.set_id != h.set_id or sub.t_submit != h.t_send:
                self.counters["unmatched_reply"] += 1
                return
            sub.answered = True
            if h.type == wire.ERROR:
                sub.error = h.code or "error"
                self.counters[f"server_{sub.error}"] += 1
            else:
                assert reply.risk is not None
                if reply.risk.p_coll.shape != (sub.k,):
                    self.counters["bad_reply"] += 1
                    return
                self._store(_Ranking(sub.set_id, sub.digest, reply.risk, sub.t_submit, t_recv))
                self.rtt_s.append(t_recv - sub.t_submit)
                self.net_s.append(max(0.0, t_recv - sub.t_submit - h.queue_s - h.compute_s))
                self.server_s.append(h.queue_s + h.compute_s)
            self._cv.notify_all()

    def _store(self, r: _Ranking) -> None:
        old = self._rankings.get(r.set_id)
        if old is not None and old.t_submit > r.t_submit:
            return  # an older request's reply arrived late: keep the newer ranking
        self._rankings[r.set_id] = r
        self._rankings.move_to_end(r.set_id)
        self._latest_set = r.set_id
        while len(self._rankings) > self.config.keep_rankings:
            self._rankings.popitem(last=False)

    def _set_link(self, up: bool) -> None:
        with self._cv:
            if self._link_up and not up:
                self.counters["link_lost"] += 1
                log.warning("edge link to %s lost; reconnecting", self.endpoint)
            self._link_up = up
            self._cv.notify_all()

    def _wake(self) -> None:
        try:
            self._wake_w.send(b"\0")
        except OSError:
            pass

    def _drain_wake(self) -> None:
        try:
            while self._wake_r.recv(4096):
                pass
        except OSError:
            pass


def _digest(actions: np.ndarray) -> bytes:
    """Content digest of a candidate set, so a reused set id with new contents never matches."""
    a = np.ascontiguousarray(actions)
    h = hashlib.blake2b(digest_size=16)
    h.update(str((a.dtype.str, a.shape)).encode())
    h.update(a.data.cast("B"))
    return h.digest()


def _try_send(sock: zmq.Socket, frames: list[Any]) -> bool:
    try:
        sock.send_multipart(frames, flags=zmq.NOBLOCK)
        return True
    except zmq.ZMQError:
        return False

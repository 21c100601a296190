"""RankingServer in-process: refusals, overload, scorer failures, loopback-only binding."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import zmq
from _edge_fakes import FakeScorer, toy_embodiment
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_edge_wire import _mutate

from jepa_shield.edge import wire
from jepa_shield.edge.keys import ClientKeys, KeyFileError, ServerKeys, ephemeral_pair, generate
from jepa_shield.edge.server import RankingServer, ServerConfig, is_loopback
from jepa_shield.types import ActionChunks, Observation, RiskEstimate

EMB = toy_embodiment()


class GatedScorer(FakeScorer):
    """Blocks in score() until released: a slow world model under test control."""

    def __init__(self) -> None:
        super().__init__()
        self.release = threading.Event()
        self.calls = 0

    def score(self, obs: Observation, cand: ActionChunks, emb: object) -> RiskEstimate:
        self.calls += 1
        self.release.wait(5.0)
        return super().score(obs, cand, emb)


class NanScorer(FakeScorer):
    def score(self, obs: Observation, cand: ActionChunks, emb: object) -> RiskEstimate:
        r = super().score(obs, cand, emb)
        return RiskEstimate(r.p_prog, r.p_coll * np.nan, r.p_stuck, r.p_fail, r.u)


def dealer(ctx: zmq.Context, endpoint: str, keys: ClientKeys) -> zmq.Socket:
    s = ctx.socket(zmq.DEALER)
    s.setsockopt(zmq.LINGER, 0)
    s.curve_secretkey, s.curve_publickey, s.curve_serverkey = (
        keys.secret, keys.public, keys.server_public,
    )  # fmt: skip
    s.connect(endpoint)
    return s


def request(rid: int, set_id: int = 1, k: int = 3) -> list:
    cand = ActionChunks(np.full((k, 4, 10), 0.1), 0.05, EMB.mask, set_id=set_id)
    obs = Observation(np.zeros(3), stamp=1.0)
    return wire.encode_request(rid, obs, cand, EMB.name, wire.embodiment_digest(EMB), 1.0)


def replies(sock: zmq.Socket, n: int, timeout_s: float = 3.0) -> list[wire.Reply]:
    out = []
    deadline = time.monotonic() + timeout_s
    while len(out) < n and sock.poll(max(1, int((deadline - time.monotonic()) * 1000))):
        out.append(wire.decode_reply(sock.recv_multipart()))
    return out


@pytest.fixture()
def keys() -> tuple[ServerKeys, list[ClientKeys]]:
    return ephemeral_pair()


@pytest.fixture()
def ctx() -> Iterator[zmq.Context]:
    c = zmq.Context()
    yield c
    c.destroy(linger=0)


def test_scorer_returning_nan_gets_an_error_reply(keys: tuple, ctx: zmq.Context) -> None:
    with RankingServer(NanScorer(), [EMB], keys[0], "tcp://127.0.0.1:0") as srv:
        s = dealer(ctx, srv.endpoint, keys[1][0])
        s.send_multipart(request(1))
        (r,) = replies(s, 1)
        assert (r.header.type, r.header.code, r.header.rid) == ("error", "invalid_input", 1)


def test_slow_scorer_newer_request_supersedes_queued_and_overload_is_refused(
    keys: tuple, ctx: zmq.Context
) -> None:
    scorer = GatedScorer()
    cfg = ServerConfig(compute_timeout_s=5.0, workers=1, max_queue=1)
    with RankingServer(scorer, [EMB], keys[0], "tcp://127.0.0.1:0", cfg) as srv:
        a = dealer(ctx, srv.endpoint, keys[1][0])
        a.send_multipart(request(1))  # runs (blocks in the scorer)
        time.sleep(0.2)
        a.send_multipart(request(2))  # queued
        a.send_multipart(request(3))  # supersedes 2
        time.sleep(0.2)
        # the pong arrives while the scorer is busy: the I/O loop never waits for compute
        a.send_multipart(wire.encode_ping(7, 0.0))
        (r2, pong) = replies(a, 2)
        assert (r2.header.rid, r2.header.code) == (2, "superseded")
        assert pong.header.type == "pong"
        # a second robot: 1 running + 1 queued = full
        keys2 = ClientKeys(keys[1][0].public, keys[1][0].secret, keys[0].public)
        b = dealer(ctx, srv.endpoint, keys2)
        b.send_multipart(request(10))
        (rb,) = replies(b, 1)
        assert (rb.header.rid, rb.header.code) == (10, "busy")
        scorer.release.set()
        got = {r.header.rid: r for r in replies(a, 2)}
        assert got[1].header.type == got[3].header.type == "ranking"
        assert got[1].header.compute_s >= 0.3 and got[3].header.queue_s >= 0.15
        assert srv.stats["error_superseded"] == 1 and srv.stats["error_busy"] == 1


def test_compute_deadline_answers_timeout_and_server_stays_responsive(
    keys: tuple, ctx: zmq.Context
) -> None:
    scorer = GatedScorer()
    cfg = ServerConfig(compute_timeout_s=0.2, workers=1, max_queue=0)
    with RankingServer(scorer, [EMB], keys[0], "tcp://127.0.0.1:0", cfg) as srv:
        s = dealer(ctx, srv.endpoint, keys[1][0])
        t0 = time.monotonic()
        s.send_multipart(request(1))
        (r,) = replies(s, 1)
        assert r.header.code == "timeout" and 0.15 < time.monotonic() - t0 < 1.5
        s.send_multipart(request(2))  # the worker is still stuck: refused, not queued forever
        (r,) = replies(s, 1)
        assert r.header.code == "busy"
        scorer.release.set()
        time.sleep(0.1)
        s.send_multipart(request(3))
        (r,) = replies(s, 1)
        assert r.header.type == "ranking" and r.header.rid == 3


def test_non_loopback_bind_needs_explicit_permission(keys: tuple) -> None:
    assert is_loopback("tcp://127.0.0.1:5555") and is_loopback("ipc:///tmp/x")
    assert not is_loopback("tcp://0.0.0.0:5555") and not is_loopback("tcp://*:5555")
    with pytest.raises(ValueError, match="loopback"):
        RankingServer(FakeScorer(), [EMB], keys[0], "tcp://0.0.0.0:5555")


def test_bad_endpoint_fails_start_with_a_message(keys: tuple) -> None:
    srv = RankingServer(FakeScorer(), [EMB], keys[0], "tcp://127.0.0.1:notaport")
    with pytest.raises(RuntimeError, match="failed to start"):
        srv.start()


def test_key_directory_round_trip(tmp_path: Path) -> None:
    generate(tmp_path, clients=("robot", "robot2"))
    sk = ServerKeys.from_dir(tmp_path)
    ck = ClientKeys.from_dir(tmp_path, "robot2")
    assert ck.public in sk.authorized and ck.server_public == sk.public
    assert len(sk.authorized) == 2
    assert (tmp_path / "server.key_secret").stat().st_mode & 0o077 == 0
    with pytest.raises(KeyFileError, match="refusing"):
        generate(tmp_path, clients=("robot",))
    generate(tmp_path, clients=("robot3",))  # adding a robot keeps the server's key
    assert ServerKeys.from_dir(tmp_path).public == sk.public
    with pytest.raises(KeyFileError, match="not found"):
        ClientKeys.from_dir(tmp_path, "nobody")
    fake = tmp_path / "fake"
    fake.mkdir()
    (fake / "server.key_secret").write_bytes((tmp_path / "server.key").read_bytes())
    with pytest.raises(KeyFileError, match="no secret"):
        ServerKeys.from_dir(fake)


def test_keys_from_disk_authenticate(tmp_path: Path, ctx: zmq.Context) -> None:
    generate(tmp_path)
    with RankingServer(
        FakeScorer(), [EMB], ServerKeys.from_dir(tmp_path), "tcp://127.0.0.1:0"
    ) as srv:
        s = dealer(ctx, srv.endpoint, ClientKeys.from_dir(tmp_path))
        s.send_multipart(request(5))
        (r,) = replies(s, 1)
        assert r.header.type == "ranking"
        np.testing.assert_allclose(r.risk.p_coll, 0.1 / 1.1)  # the fake's |a|/(1+|a|), a = 0.1


@pytest.fixture(scope="module")
def live_server() -> Iterator[tuple[RankingServer, ClientKeys]]:
    server_keys, (client_keys,) = ephemeral_pair()
    srv = RankingServer(FakeScorer(), [EMB], server_keys, "tcp://127.0.0.1:0").start()
    yield srv, client_keys
    srv.stop()


@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_fuzzed_requests_always_get_an_answer_and_the_server_survives(
    live_server: tuple[RankingServer, ClientKeys], data: st.DataObject
) -> None:
    srv, client_keys = live_server
    frames = [bytes(f) for f in request(1)]
    frames = _mutate(frames, data)
    ctx = zmq.Context()
    s = dealer(ctx, srv.endpoint, client_keys)
    try:
        if frames:
            s.send_multipart(frames)
            got = replies(s, 1)
            assert len(got) == 1 and got[0].header.type in ("ranking", "error")
        s.send_multipart(request(2))
        (ok,) = replies(s, 1)
        assert ok.header.type == "ranking"
        assert srv.stats["internal_error"] == 0
    finally:
        s.close()
        ctx.term()


def test_robot_with_a_different_spec_of_the_same_robot_is_refused(keys: tuple) -> None:
    from jepa_shield.edge import AsyncRanker, ClientConfig
    from jepa_shield.types import ScorerUnavailable

    edited = EMB.with_overrides(sensor_margin_m=0.02)  # same name, different spec
    cand = ActionChunks(np.zeros((2, 3, 10)), 0.05, EMB.mask, set_id=1)
    with (
        RankingServer(FakeScorer(), [EMB], keys[0], "tcp://127.0.0.1:0") as srv,
        AsyncRanker(srv.endpoint, keys[1][0], ClientConfig(wait_budget_s=0.5)) as ranker,
    ):
        statuses = []
        for _ in range(20):
            try:
                ranker.score(Observation(np.zeros(3), stamp=time.monotonic()), cand, edited)
                statuses.append("ok")
            except ScorerUnavailable as e:
                statuses.append(e.status)
            if statuses[-1] == "error":
                break
            time.sleep(0.05)
        assert statuses[-1] == "error" and "ok" not in statuses
        assert ranker.stats()["server_embodiment_mismatch"] >= 1

"""Fault injection against a real RankingServer process on 127.0.0.1.

In every scenario the control loop keeps its tick (each scorer call returns within the wait
budget plus scheduling slack), degrades while the fault lasts, counts what happened, recovers
once the fault is gone, and executes only admissible candidates or the stop.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import msgpack
import numpy as np
import pytest
import zmq
from _edge_fakes import CORRUPT, DELAY_MS, DROP, HANG, RAISE, SCORED, ServerProcess, toy_embodiment
from _edge_loop import LoopLog, recovered, run

from jepa_shield.edge import wire
from jepa_shield.edge.client import AsyncRanker, ClientConfig
from jepa_shield.edge.keys import ClientKeys, ephemeral_pair
from jepa_shield.types import ActionChunks, Observation

# Ticks allowed for reaching a freshly spawned server: the loop stops as soon as the link is up,
# but the server process can take tens of seconds to import on a loaded 2-core machine.
CONNECT_TICKS = 1200
CFG = ClientConfig(delta_max_s=0.3, wait_budget_s=0.02, heartbeat_s=0.05, link_timeout_s=0.3)
TICK_SLACK_S = 0.1  # shared 2-core test machines: scheduling jitter, not waiting
EMB = toy_embodiment()


def assert_invariants(log: LoopLog, cfg: ClientConfig = CFG) -> None:
    assert max(log.elapsed_s) <= cfg.wait_budget_s + TICK_SLACK_S, max(log.elapsed_s)
    assert all(log.executed_admissible)
    assert all(log.best_ranked)
    assert 0 not in log.chosen  # the over-limit favourite of the model is never executed
    # every ranking used was computed from an observation at most Delta_max old
    used_at = [t for t, s in zip(log.ticks_at, log.statuses, strict=True) if s == "ok"]
    ages = np.array(used_at) - np.array(log.stamps_used)
    assert np.all(ages <= cfg.delta_max_s + 1e-9)


@pytest.fixture(scope="module")
def keys() -> tuple:
    return ephemeral_pair(n_clients=2)


@pytest.fixture(scope="module")
def server(keys: tuple) -> Iterator[ServerProcess]:
    srv = ServerProcess(keys[0], compute_timeout_s=1.0).start()
    yield srv
    srv.kill()


@pytest.fixture()
def ranker(server: ServerProcess, keys: tuple) -> Iterator[AsyncRanker]:
    for i in range(len(server.flags)):
        server.flags[i] = 0
    r = AsyncRanker(server.endpoint, keys[1][0], CFG)
    run(r, EMB, CONNECT_TICKS, seed=99, until=recovered(3))  # connected and warm (other sets)
    r.counters.clear()
    yield r
    r.close()


def test_healthy_link_ranks_every_tick(ranker: AsyncRanker) -> None:
    log = run(ranker, EMB, 30)
    assert_invariants(log)
    assert log.counts["ok"] >= 27, log.counts
    assert ranker.stats()["ok"] == log.counts["ok"]


def test_replies_delayed_past_delta_max_degrade_then_recover(
    ranker: AsyncRanker, server: ServerProcess
) -> None:
    server.set(DELAY_MS, 400)
    # the same candidate set is kept for 20 ticks, so late rankings do arrive and must be refused
    log = run(ranker, EMB, 30, set_every=20)
    assert_invariants(log)
    assert log.counts["ok"] == 0, log.counts
    assert set(log.counts) <= {"missing", "timeout", "stale"}, log.counts
    assert log.counts["stale"] + log.counts["timeout"] >= 3, log.counts  # one per re-send
    assert max(ranker.rtt_s) >= 0.4  # late rankings did arrive, and none was used
    server.set(DELAY_MS, 0)
    log = run(ranker, EMB, 40, log=log, until=recovered())
    assert_invariants(log)
    assert log.statuses[-1] == "ok"


def test_dropped_replies_degrade_then_recover(ranker: AsyncRanker, server: ServerProcess) -> None:
    server.set(DROP, 1)
    log = run(ranker, EMB, 20)
    assert log.counts["ok"] == 0, log.counts
    assert log.counts["missing"] + log.counts["timeout"] == 20, (log.counts, ranker.stats())
    assert ranker.link_up  # heartbeats still answered: a lost reply is not a lost link
    server.set(DROP, 0)
    log = run(ranker, EMB, 40, log=log, until=recovered())
    assert_invariants(log)


def test_corrupted_reply_frames_are_rejected_by_the_robot(
    ranker: AsyncRanker, server: ServerProcess
) -> None:
    server.set(CORRUPT, 1)
    log = run(ranker, EMB, 15)
    assert log.counts["ok"] == 0, log.counts
    assert ranker.stats()["bad_reply"] >= 10
    server.set(CORRUPT, 0)
    log = run(ranker, EMB, 40, log=log, until=recovered())
    assert_invariants(log)


def test_scorer_exception_becomes_error_reply(ranker: AsyncRanker, server: ServerProcess) -> None:
    server.set(RAISE, 1)
    log = run(ranker, EMB, 10)
    assert log.counts["error"] >= 8, log.counts
    assert ranker.stats()["server_scorer_error"] >= 8
    server.set(RAISE, 0)
    log = run(ranker, EMB, 40, log=log, until=recovered())
    assert_invariants(log)


def _raw_dealer(ctx: zmq.Context, endpoint: str, keys: ClientKeys) -> zmq.Socket:
    s = ctx.socket(zmq.DEALER)
    s.setsockopt(zmq.LINGER, 0)
    s.curve_secretkey, s.curve_publickey, s.curve_serverkey = (
        keys.secret, keys.public, keys.server_public,
    )  # fmt: skip
    s.connect(endpoint)
    return s


def _ask(sock: zmq.Socket, frames: list, timeout_s: float = 2.0) -> wire.Reply | None:
    sock.send_multipart(frames)
    if not sock.poll(int(timeout_s * 1000)):
        return None
    return wire.decode_reply(sock.recv_multipart())


def _valid_request(k: int = 4, emb_digest: str | None = None) -> list:
    cand = ActionChunks(np.zeros((k, 5, 10)), 0.05, EMB.mask, set_id=7)
    digest = wire.embodiment_digest(EMB) if emb_digest is None else emb_digest
    return [
        bytes(f)
        for f in wire.encode_request(1, Observation(np.zeros(3)), cand, EMB.name, digest, 1.0)
    ]


def _with_header(frames: list, **changes: object) -> list:
    h = msgpack.unpackb(frames[0])
    h.update(changes)
    return [msgpack.packb(h), *frames[1:]]


def test_corrupted_request_frames_get_error_replies(
    ranker: AsyncRanker, server: ServerProcess, keys: tuple
) -> None:
    good = _valid_request()
    nan_actions = np.zeros((4, 5, 10))
    nan_actions[1, 2, 3] = np.nan
    cases = {
        "bad_header": [b"\xc1garbage"],
        "bad_length": [good[0], good[1][:-8], *good[2:]],
        "frame_count": good[:-1],
        "not_finite": [good[0], nan_actions.tobytes(), *good[2:]],
        "version": _with_header(good, v=99),
        "unknown_embodiment": _with_header(good, emb="nonexistent"),
        "embodiment_mismatch": _valid_request(emb_digest="0" * 16),
        "bad_dtype": _with_header(
            good,
            tensors=[
                {**msgpack.unpackb(good[0])["tensors"][0], "dtype": "<i8"},
                *msgpack.unpackb(good[0])["tensors"][1:],
            ],
        ),
    }
    ctx = zmq.Context()
    sock = _raw_dealer(ctx, server.endpoint, keys[1][1])
    try:
        assert _ask(sock, good) is not None and _ask(sock, good).header.type == "ranking"
        for code, frames in cases.items():
            reply = _ask(sock, frames)
            assert reply is not None, code
            assert (reply.header.type, reply.header.code) == ("error", code)
    finally:
        sock.close()
        ctx.term()
    log = run(ranker, EMB, 10)  # the server is unharmed
    assert log.counts["ok"] >= 8
    assert_invariants(log)


def test_client_with_unknown_key_gets_nothing_through(
    ranker: AsyncRanker, server: ServerProcess, keys: tuple
) -> None:
    stranger = ephemeral_pair()[1][0]
    intruder = AsyncRanker(server.endpoint, ClientKeys(stranger.public, stranger.secret,
                                                       keys[0].public), CFG)  # fmt: skip
    try:
        scored_before = server.flags[SCORED]
        log = run(intruder, EMB, 20)
        assert log.counts["link_down"] == 20, log.counts
        assert intruder.stats().get("link_up", 0) == 0
        assert server.flags[SCORED] == scored_before  # not one request reached the scorer
        assert max(log.elapsed_s) <= CFG.wait_budget_s + TICK_SLACK_S
        assert run(ranker, EMB, 10).counts["ok"] >= 8  # the authorized robot is unaffected
    finally:
        intruder.close()


def test_server_killed_mid_episode_then_restarted(keys: tuple) -> None:
    srv = ServerProcess(keys[0]).start()
    r = AsyncRanker(srv.endpoint, keys[1][0], CFG)
    try:
        log = run(r, EMB, CONNECT_TICKS, until=recovered(10))
        assert log.statuses[-1] == "ok"
        n_healthy = len(log.statuses)
        log = run(r, EMB, 20, log=log, on_tick=lambda i: srv.kill() if i == 2 else None)
        down = log.counts - LoopLog(statuses=log.statuses[:n_healthy]).counts
        assert down["ok"] <= 3  # at most the ticks before the kill
        assert down["link_down"] >= 8, down
        assert not r.link_up
        srv.start()
        t0 = time.monotonic()
        log = run(r, EMB, CONNECT_TICKS, log=log, until=recovered())
        assert log.statuses[-1] == "ok", log.counts
        assert time.monotonic() - t0 < 10.0
        assert_invariants(log)
        s = r.stats()
        assert s["link_lost"] >= 1 and s["reconnects"] >= 1 and s["link_up"] >= 2
    finally:
        r.close()
        srv.kill()


def test_oversized_payloads_are_refused_and_hung_scorer_times_out(keys: tuple) -> None:
    srv = ServerProcess(keys[0], compute_timeout_s=0.25, max_kib=64).start()
    r = AsyncRanker(srv.endpoint, keys[1][0], CFG)
    ctx = zmq.Context()
    sock = _raw_dealer(ctx, srv.endpoint, keys[1][1])
    try:
        assert run(r, EMB, CONNECT_TICKS, until=recovered(3)).statuses[-1] == "ok"
        # one frame above libzmq's maxmsgsize: dropped with the connection, never answered
        assert _ask(sock, [b"\x00" * (80 * 1024)], timeout_s=0.5) is None
        # every frame small, their sum above the limit: refused from frame sizes alone
        sock.close()
        sock = _raw_dealer(ctx, srv.endpoint, keys[1][1])
        reply = _ask(sock, [_valid_request()[0], *([b"\x00" * (30 * 1024)] * 3)])
        assert reply is not None and reply.header.code == "too_large"
        # an oversized candidate set from the ranker itself: degraded, then normal sets recover
        big = ActionChunks(np.zeros((128, 10, 10)), 0.05, EMB.mask, set_id=10**6)
        for _ in range(5):
            with pytest.raises(Exception) as exc:
                r.score(Observation(np.zeros(3), stamp=time.monotonic()), big, EMB)
            assert getattr(exc.value, "status", None) in {
                "missing",
                "link_down",
                "error",
                "timeout",
            }
            time.sleep(0.05)
        log = run(r, EMB, CONNECT_TICKS, until=recovered())
        assert log.statuses[-1] == "ok"
        # a scorer that hangs: timeout error after the compute deadline, server still answers
        srv.set(HANG, 1)
        # a new set, held: each request's timeout error is seen, then it is re-sent
        log = run(r, EMB, 60, seed=5, set_every=60,
                  until=lambda lg: lg.counts["timeout"] + lg.counts["error"] >= 2)  # fmt: skip
        assert log.counts["ok"] == 0
        assert set(log.counts) <= {"missing", "timeout", "error"}, log.counts
        assert log.counts["timeout"] + log.counts["error"] >= 2, (log.counts, r.stats())
        assert r.stats()["server_timeout"] >= 1
        assert r.link_up
        srv.set(HANG, 0)
        log = run(r, EMB, CONNECT_TICKS, log=log, until=recovered())
        assert log.statuses[-1] == "ok"
        assert_invariants(log)
    finally:
        sock.close()
        ctx.term()
        r.close()
        srv.kill()

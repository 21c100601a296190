"""Wire format: round trips, every refusal, and a hypothesis fuzz of both decoders."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from _edge_fakes import toy_embodiment
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jepa_shield.edge import wire
from jepa_shield.edge.wire import WireError, WireLimits
from jepa_shield.types import ActionChunks, Observation, RiskEstimate

EMB = toy_embodiment()
DIGEST = wire.embodiment_digest(EMB)


def request(k: int = 4, h: int = 5, **obs_kw: object) -> list[bytes]:
    rng = np.random.default_rng(0)
    cand = ActionChunks(rng.normal(size=(k, h, 10)), 0.05, EMB.mask, set_id=42)
    obs = Observation(**{"state": rng.normal(size=7), **obs_kw})  # type: ignore[arg-type]
    return [bytes(f) for f in wire.encode_request(9, obs, cand, EMB.name, DIGEST, 12.5)]


def header(frames: list[bytes]) -> dict:
    return msgpack.unpackb(frames[0])


def replace_header(frames: list[bytes], **changes: object) -> list[bytes]:
    return [msgpack.packb({**header(frames), **changes}), *frames[1:]]


def code_of(frames: list, limits: WireLimits | None = None) -> str:
    with pytest.raises(WireError) as e:
        wire.decode_request(frames, limits)
    return e.value.code


def test_request_round_trip_keeps_every_field() -> None:
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 255, size=(2, 8, 8, 3), dtype=np.uint8)
    depth = rng.uniform(0.1, 3, size=(2, 8, 8)).astype(np.float32)
    depth[0, 0, 0] = np.inf  # no return: allowed for depth (and only there)
    frames = request(rgb=rgb, depth=depth, goal=np.ones(3), instruction="open the door", stamp=3.0)
    req = wire.decode_request(frames)
    assert req.rid == 9 and req.cand.set_id == 42 and req.header.emb == EMB.name
    assert req.cand.actions.shape == (4, 5, 10) and req.cand.dt == 0.05
    np.testing.assert_array_equal(req.cand.mask, EMB.mask)
    np.testing.assert_array_equal(req.obs.rgb, rgb)
    np.testing.assert_array_equal(req.obs.depth, depth)
    assert req.obs.instruction == "open the door" and req.obs.stamp == 3.0
    assert req.cand.actions.flags.writeable and req.cand.actions.flags.owndata  # a private copy


def test_latent_replaces_frames() -> None:
    z = np.ones((6, 16), dtype=np.float32)
    req = wire.decode_request(request(rgb=np.zeros((1, 4, 4, 3), np.uint8), extras={"latent": z}))
    assert req.obs.rgb is None
    np.testing.assert_array_equal(req.obs.extras["latent"], z)


def test_big_endian_input_goes_little_endian() -> None:
    cand = ActionChunks(np.ones((2, 3, 10), dtype=">f8"), 0.05, EMB.mask)
    frames = wire.encode_request(0, Observation(np.zeros(3)), cand, EMB.name, DIGEST, 0.0)
    np.testing.assert_array_equal(wire.decode_request(frames).cand.actions, 1.0)


def test_reply_round_trip_and_invalid_risk_refused() -> None:
    req = wire.decode_request(request()).header
    p = np.linspace(0, 1, 4)
    risk = RiskEstimate(p, 1 - p, p, p, p * 2)
    reply = wire.decode_reply([bytes(f) for f in wire.encode_ranking(req, risk, 0.001, 0.002)])
    assert reply.header.rid == 9 and reply.header.set_id == 42
    np.testing.assert_array_equal(reply.risk.u, p * 2)
    bad = RiskEstimate(p, 1 + p, p, p, p)  # p_coll above 1
    with pytest.raises(WireError, match="bad_risk"):
        wire.decode_reply([bytes(f) for f in wire.encode_ranking(req, bad, 0, 0)])


@pytest.mark.parametrize(
    ("change", "code"),
    [
        ({"v": 2}, "version"),
        ({"type": "shutdown"}, "bad_header"),
        ({"rid": -1}, "bad_header"),
        ({"rid": "1"}, "bad_header"),
        ({"dt": 0.0}, "bad_header"),
        ({"dt": float("nan")}, "bad_header"),
        ({"mask": [True] * 3}, "bad_header"),
        ({"emb": ""}, "bad_header"),
        ({"emb": "x" * 65}, "bad_header"),
        ({"extra_field": 1}, "bad_header"),
        ({"t_send": float("inf")}, "bad_header"),
    ],
)
def test_header_fields_are_validated(change: dict, code: str) -> None:
    assert code_of(replace_header(request(), **change)) == code


def _with_tensor(frames: list[bytes], i: int, **changes: object) -> list[bytes]:
    h = header(frames)
    h["tensors"][i] = {**h["tensors"][i], **changes}
    return [msgpack.packb(h), *frames[1:]]


@pytest.mark.parametrize(
    ("change", "code"),
    [
        ({"dtype": "<i8"}, "bad_dtype"),
        ({"dtype": ">f8"}, "bad_dtype"),
        ({"dtype": "|O"}, "bad_dtype"),
        ({"shape": [4, 5]}, "bad_shape"),
        ({"shape": [4, 5, 9]}, "out_of_bounds"),  # A must be the shared 10 channels
        ({"shape": [4, -5, -10]}, "bad_shape"),
        ({"shape": [2, 5, 10]}, "bad_length"),  # shape and bytes disagree
        ({"nbytes": 8}, "bad_length"),
        ({"name": "weights"}, "bad_tensor"),
        ({"shape": [2**40, 2**40, 10]}, "out_of_bounds"),
    ],
)
def test_tensor_specs_are_validated(change: dict, code: str) -> None:
    assert code_of(_with_tensor(request(), 0, **change)) == code


def test_structural_refusals() -> None:
    good = request()
    assert code_of([]) == "empty"
    assert code_of([b"\x93\x01\x02"]) == "bad_header"  # msgpack array, not a map
    assert code_of([good[0], good[1][:-1], *good[2:]]) == "bad_length"
    assert code_of([*good, b""]) == "frame_count"
    assert code_of([good[0]] * 9) == "too_many_frames"
    dup = header(good)
    dup["tensors"] = [dup["tensors"][0], dup["tensors"][0]]
    assert code_of([msgpack.packb(dup), good[1], good[1]]) == "bad_tensor"
    no_state = header(good)
    no_state["tensors"] = no_state["tensors"][:1]
    assert code_of([msgpack.packb(no_state), good[1]]) == "bad_tensor"
    nan = np.frombuffer(good[1], dtype="<f8").copy()
    nan[3] = np.nan
    assert code_of([good[0], nan.tobytes(), *good[2:]]) == "not_finite"
    assert code_of(request(k=5), WireLimits(max_k=4)) == "out_of_bounds"


def test_size_limit_is_checked_from_frame_lengths_before_parsing() -> None:
    limits = WireLimits(max_payload_bytes=1000)
    # an undecodable header would be bad_header; the size check comes first
    assert code_of([b"\xc1" * 10, b"\x00" * 1000], limits) == "too_large"
    assert code_of([b"\x00" * 9000]) == "header_too_large"


def test_reply_with_tensors_on_an_error_is_refused() -> None:
    err = wire.encode_error("busy", "x", 1, 2, 3.0)
    h = msgpack.unpackb(bytes(err[0]))
    h["tensors"] = [{"name": "risk", "dtype": "<f8", "shape": [5, 1], "nbytes": 40}]
    with pytest.raises(WireError):
        wire.decode_reply([msgpack.packb(h), b"\x00" * 40])


# ------------------------------------------------------------------------- fuzz
def _mutate(frames: list[bytes], data: st.DataObject) -> list[bytes]:
    frames = list(frames)
    op = data.draw(st.sampled_from(["flip", "truncate", "extend", "drop", "dup", "field", "raw"]))
    i = data.draw(st.integers(0, len(frames) - 1))
    if op == "flip" and frames[i]:
        b = bytearray(frames[i])
        for _ in range(data.draw(st.integers(1, 8))):
            j = data.draw(st.integers(0, len(b) - 1))
            b[j] ^= data.draw(st.integers(1, 255))
        frames[i] = bytes(b)
    elif op == "truncate":
        frames[i] = frames[i][: data.draw(st.integers(0, max(0, len(frames[i]) - 1)))]
    elif op == "extend":
        frames[i] = frames[i] + data.draw(st.binary(min_size=1, max_size=64))
    elif op == "drop":
        del frames[i]
    elif op == "dup":
        frames.insert(i, frames[i])
    elif op == "field":
        h = msgpack.unpackb(frames[0])
        key = data.draw(st.sampled_from([*h.keys(), "tensors", "zz"]))
        h[key] = data.draw(MSGPACK_VALUES)
        frames[0] = msgpack.packb(h)
    else:
        frames[i] = data.draw(st.binary(max_size=256))
    return frames


MSGPACK_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats()
    | st.text(max_size=20) | st.binary(max_size=20),
    lambda c: st.lists(c, max_size=5) | st.dictionaries(st.text(max_size=8), c, max_size=5),
    max_leaves=20,
)  # fmt: skip


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_fuzz_request_decoder_raises_only_wire_error(data: st.DataObject) -> None:
    frames = _mutate(request(k=3, h=2, rgb=np.zeros((1, 2, 2, 3), np.uint8)), data)
    try:
        req = wire.decode_request(frames)
    except WireError:
        return
    # whatever got through is fully valid
    req.cand.validate()
    req.obs.validate()
    assert np.all(np.isfinite(req.cand.actions))


@settings(max_examples=200, deadline=None)
@given(frames=st.lists(st.binary(max_size=128), max_size=6))
def test_fuzz_decoders_on_random_bytes(frames: list[bytes]) -> None:
    for decode in (wire.decode_request, wire.decode_reply):
        try:
            decode(frames)
        except WireError:
            pass


@settings(max_examples=100, deadline=None)
@given(h=st.dictionaries(st.sampled_from([*list(wire.ReplyHeader.model_fields), "x"]),
                         MSGPACK_VALUES, max_size=10))  # fmt: skip
def test_fuzz_reply_decoder_on_random_headers(h: dict) -> None:
    try:
        wire.decode_reply([msgpack.packb({"v": 1, **h}), b"\x00" * 40])
    except WireError:
        pass


@pytest.mark.slow
@settings(max_examples=5000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_fuzz_request_decoder_long(data: st.DataObject) -> None:
    test_fuzz_request_decoder_raises_only_wire_error.hypothesis.inner_test(data)  # type: ignore[attr-defined]

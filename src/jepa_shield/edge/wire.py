"""Wire format of the robot-edge link: one typed msgpack header plus raw binary tensor frames.

A message is a ZeroMQ multipart message `[header, tensor_0, tensor_1, ...]`. The header is a small
msgpack map (version, message type, request id, candidate-set id, embodiment, timestamps and, for
each tensor frame, its name, dtype, shape and byte length); tensors travel as raw C-order bytes so
that nothing is pickled and a [K, H, A] candidate set costs one memcpy on each side.

Decoding is strict and fail-closed: the total size is checked from the frame lengths *before*
anything is parsed or copied, the header is parsed with msgpack's own size limits and validated
field by field, every tensor's dtype must be allowed for its name, its shape must match its byte
length and the bounds in `WireLimits`, and float tensors must be finite. Anything else raises
`WireError` with a code the server echoes in its error reply. No other exception escapes
`decode_request` / `decode_reply` (the hypothesis fuzz test in tests/edge holds it to that).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, TypeVar

import msgpack
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from jepa_shield.config import Strict
from jepa_shield.types import ACTION_DIM, ActionChunks, Observation, RiskEstimate

WIRE_VERSION = 1

# Message types. Requests go robot -> edge, replies edge -> robot.
RANK = "rank"  # score a candidate set
PING = "ping"  # heartbeat; answered by PONG
RANKING = "ranking"  # the risk estimate for one request
PONG = "pong"
ERROR = "error"  # the request was refused or failed; `code` says why

RISK_FIELDS: tuple[str, ...] = ("p_prog", "p_coll", "p_stuck", "p_fail", "u")

# The dtypes each tensor name may carry; anything else is refused.
_ALLOWED_DTYPES: dict[str, frozenset[str]] = {
    "state": frozenset({"<f4", "<f8"}),
    "goal": frozenset({"<f4", "<f8"}),
    "rgb": frozenset({"|u1"}),
    "depth": frozenset({"<f4"}),
    "latent": frozenset({"<f4", "<f8", "<f2"}),
    "actions": frozenset({"<f4", "<f8"}),
    "risk": frozenset({"<f8"}),
}
_NDIM: dict[str, int] = {
    "state": 1, "goal": 1, "rgb": 4, "depth": 3, "latent": 2, "actions": 3, "risk": 2,
}  # fmt: skip
_REQUEST_TENSORS = frozenset({"state", "goal", "rgb", "depth", "latent", "actions"})
_M = TypeVar("_M", bound=BaseModel)


class WireError(ValueError):
    """A message that is malformed, too large or inconsistent. `code` is a short reason code."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(f"{code}: {message}")
        self.code = code


@dataclass(frozen=True)
class WireLimits:
    """Bounds every decoded message must respect (sizes in bytes, counts in elements)."""

    max_payload_bytes: int = 32 * 1024 * 1024  # whole multipart message
    max_header_bytes: int = 8 * 1024
    max_frames: int = 8  # header included
    max_k: int = 1024  # candidates per set
    max_h: int = 1024  # steps per chunk
    max_state_dim: int = 4096
    max_latent_elems: int = 4 * 1024 * 1024
    max_image_side: int = 1024
    max_context_frames: int = 64
    max_name_len: int = 64
    max_instruction_len: int = 2048
    max_message_len: int = 1024  # error message text


class _Message(Strict):
    """A wire header: strict types too (no coercion of what a peer sent)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class TensorSpec(_Message):
    name: str = Field(max_length=16)
    dtype: str = Field(max_length=4)
    shape: tuple[int, ...] = Field(max_length=4)
    nbytes: int = Field(ge=0)


class RequestHeader(_Message):
    """Robot -> edge. `t_send` is on the robot's clock and only ever compared with it."""

    v: int
    type: Literal["rank", "ping"]
    rid: int = Field(ge=0, lt=2**63)
    set_id: int = Field(ge=-(2**63), lt=2**63)
    emb: str = Field(max_length=64)
    emb_digest: str = Field(max_length=32)
    t_send: float
    dt: float
    mask: tuple[bool, ...] = Field(max_length=ACTION_DIM)
    obs_stamp: float = 0.0
    instruction: str = Field(default="", max_length=2048)
    tensors: tuple[TensorSpec, ...] = Field(max_length=8)


class ReplyHeader(_Message):
    """Edge -> robot. `t_send` echoes the request's; server times are durations on its own clock."""

    v: int
    type: Literal["ranking", "pong", "error"]
    rid: int = Field(ge=0, lt=2**63)
    set_id: int = Field(ge=-(2**63), lt=2**63)
    t_send: float
    queue_s: float = Field(default=0.0, ge=0)
    compute_s: float = Field(default=0.0, ge=0)
    code: str = Field(default="", max_length=32)
    message: str = Field(default="", max_length=1024)
    tensors: tuple[TensorSpec, ...] = Field(default=(), max_length=1)


@dataclass(frozen=True)
class RankRequest:
    """A decoded, validated request (tensors copied out of the received frames)."""

    header: RequestHeader
    obs: Observation
    cand: ActionChunks

    @property
    def rid(self) -> int:
        return self.header.rid


@dataclass(frozen=True)
class Reply:
    header: ReplyHeader
    risk: RiskEstimate | None = None  # set for RANKING replies
    extras: dict[str, Any] = field(default_factory=dict)


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------
def embodiment_digest(emb: Any) -> str:
    """A short digest of the embodiment spec, so both ends provably mean the same robot."""
    dump = emb.model_dump_json() if hasattr(emb, "model_dump_json") else repr(emb)
    return hashlib.blake2b(dump.encode(), digest_size=8).hexdigest()


def frame_sizes(frames: Sequence[Any]) -> list[int]:
    """Byte length of each frame without copying (zmq.Frame, bytes, memoryview)."""
    sizes = []
    for f in frames:
        buf = f.buffer if hasattr(f, "buffer") else f
        sizes.append(memoryview(buf).nbytes)
    return sizes


def check_sizes(frames: Sequence[Any], limits: WireLimits) -> None:
    """Refuse an oversized or malformed envelope from frame lengths alone, before any parsing."""
    if len(frames) < 1:
        raise WireError("empty", "message has no frames")
    if len(frames) > limits.max_frames:
        raise WireError("too_many_frames", f"{len(frames)} frames > {limits.max_frames}")
    try:
        sizes = frame_sizes(frames)
    except TypeError as e:
        raise WireError("bad_frame", f"frame is not a byte buffer: {e}") from e
    if sum(sizes) > limits.max_payload_bytes:
        raise WireError("too_large", f"payload {sum(sizes)} B > {limits.max_payload_bytes} B")
    if sizes[0] > limits.max_header_bytes:
        raise WireError("header_too_large", f"header {sizes[0]} B > {limits.max_header_bytes} B")


def _as_bytes(frame: Any) -> memoryview:
    return memoryview(frame.buffer if hasattr(frame, "buffer") else frame)


def _unpack_header(frame: Any, limits: WireLimits) -> Any:
    raw = _as_bytes(frame)
    n = limits.max_header_bytes
    try:
        return msgpack.unpackb(
            raw, raw=False, strict_map_key=True, max_str_len=n, max_bin_len=0,
            max_array_len=256, max_map_len=64, max_ext_len=0, use_list=False,
        )  # fmt: skip
    except Exception as e:  # msgpack raises many types (ValueError, ExtraData, StackError, ...)
        raise WireError("bad_header", f"header is not valid msgpack: {type(e).__name__}") from e


def _validate_header(model: type[_M], obj: Any) -> _M:
    if not isinstance(obj, dict):
        raise WireError("bad_header", f"header must be a map, got {type(obj).__name__}")
    if obj.get("v") != WIRE_VERSION:
        raise WireError("version", f"wire version {obj.get('v')!r}, expected {WIRE_VERSION}")
    try:
        return model.model_validate(obj)
    except ValidationError as e:
        err = e.errors()[0]
        loc = ".".join(str(p) for p in err["loc"])
        raise WireError("bad_header", f"{loc}: {err['msg']}") from e
    except (TypeError, ValueError, RecursionError) as e:
        raise WireError("bad_header", f"{type(e).__name__}") from e


def _tensor(spec: TensorSpec, frame: Any, limits: WireLimits) -> np.ndarray:
    """The array in `frame`, after checking its dtype, shape and byte length."""
    allowed = _ALLOWED_DTYPES.get(spec.name)
    if allowed is None:
        raise WireError("bad_tensor", f"unknown tensor name {spec.name!r}")
    if spec.dtype not in allowed:
        raise WireError("bad_dtype", f"{spec.name}: dtype {spec.dtype!r} not in {sorted(allowed)}")
    if len(spec.shape) != _NDIM[spec.name]:
        raise WireError(
            "bad_shape", f"{spec.name}: expected {_NDIM[spec.name]} dims, got {spec.shape}"
        )
    if any(d < 0 for d in spec.shape):
        raise WireError("bad_shape", f"{spec.name}: negative dimension in {spec.shape}")
    _check_bounds(spec, limits)
    dtype = np.dtype(spec.dtype)
    # Python ints: no overflow however large the claimed dimensions are.
    expected = dtype.itemsize * int(np.prod([int(d) for d in spec.shape], dtype=object))
    buf = _as_bytes(frame)
    if spec.nbytes != expected or buf.nbytes != expected:
        raise WireError(
            "bad_length", f"{spec.name}: {buf.nbytes} B received, header says {spec.nbytes} B, "
            f"shape {spec.shape} x {dtype.itemsize} B needs {expected} B",
        )  # fmt: skip
    # A private copy: the scorer owns its inputs (torch wants writable arrays) and nothing
    # keeps the receive buffer alive. Cheap next to scoring (a 3 MiB frame stack: ~0.3 ms).
    arr = np.frombuffer(buf, dtype=dtype).reshape(spec.shape).copy()
    if dtype.kind == "f":
        bad = np.isnan(arr) if spec.name == "depth" else ~np.isfinite(arr)
        if np.any(bad):
            raise WireError("not_finite", f"{spec.name}: contains NaN or inf")
    return arr


def _check_bounds(spec: TensorSpec, limits: WireLimits) -> None:
    s = spec.shape
    ok = True
    if spec.name in ("state", "goal"):
        ok = 1 <= s[0] <= limits.max_state_dim
    elif spec.name == "actions":
        ok = 1 <= s[0] <= limits.max_k and 1 <= s[1] <= limits.max_h and s[2] == ACTION_DIM
    elif spec.name in ("rgb", "depth"):
        ok = 1 <= s[0] <= limits.max_context_frames and all(
            1 <= d <= limits.max_image_side for d in s[1:3]
        )
        ok = ok and (spec.name == "depth" or s[3] == 3)
    elif spec.name == "latent":
        ok = all(d >= 1 for d in s) and s[0] * s[1] <= limits.max_latent_elems
    elif spec.name == "risk":
        ok = s[0] == len(RISK_FIELDS) and 1 <= s[1] <= limits.max_k
    if not ok:
        raise WireError("out_of_bounds", f"{spec.name}: shape {s} outside the limits")


def _tensors(
    specs: Sequence[TensorSpec], frames: Sequence[Any], limits: WireLimits
) -> dict[str, np.ndarray]:
    if len(specs) != len(frames):
        raise WireError(
            "frame_count", f"header lists {len(specs)} tensors, got {len(frames)} frames"
        )
    out: dict[str, np.ndarray] = {}
    for spec, frame in zip(specs, frames, strict=True):
        if spec.name in out:
            raise WireError("bad_tensor", f"duplicate tensor {spec.name!r}")
        out[spec.name] = _tensor(spec, frame, limits)
    return out


def _spec(name: str, arr: np.ndarray) -> dict[str, Any]:
    return {"name": name, "dtype": arr.dtype.str, "shape": list(arr.shape), "nbytes": arr.nbytes}


def _le(arr: np.ndarray, dtype: str | None = None) -> np.ndarray:
    """A C-contiguous little-endian copy, the only layout on the wire. Always a copy: the frames
    are sent later by the I/O thread and the caller may reuse its buffers meanwhile."""
    out = np.array(arr, dtype=np.dtype(dtype) if dtype else None, order="C", copy=True)
    if out.dtype.byteorder == ">":
        out = out.astype(out.dtype.newbyteorder("<"))
    return out


def _pack(header: Mapping[str, Any], tensors: Mapping[str, np.ndarray]) -> list[Any]:
    h = dict(header)
    h["v"] = WIRE_VERSION
    h["tensors"] = [_spec(n, a) for n, a in tensors.items()]
    return [msgpack.packb(h, use_bin_type=True), *(a.data.cast("B") for a in tensors.values())]


# --------------------------------------------------------------------------------------------
# requests
# --------------------------------------------------------------------------------------------
def encode_request(
    rid: int, obs: Observation, cand: ActionChunks, emb_name: str, emb_digest: str, t_send: float
) -> list[Any]:
    """[header, tensors...] for one ranking request. Float observation tensors keep their
    precision; rgb goes as uint8; a latent in `obs.extras["latent"]` ([N, D]) replaces frames."""
    tensors: dict[str, np.ndarray] = {"actions": _le(cand.actions)}
    state = np.asarray(obs.state)
    tensors["state"] = _le(state, None if state.dtype in (np.float32, np.float64) else "<f8")
    if obs.goal is not None:
        goal = np.asarray(obs.goal)
        tensors["goal"] = _le(goal, None if goal.dtype in (np.float32, np.float64) else "<f8")
    latent = obs.extras.get("latent") if obs.extras else None
    if latent is not None:
        lat = np.asarray(latent)
        tensors["latent"] = _le(lat.reshape(-1, lat.shape[-1]) if lat.ndim != 2 else lat)
    else:
        if obs.rgb is not None:
            tensors["rgb"] = _le(obs.rgb, "|u1")
        if obs.depth is not None:
            tensors["depth"] = _le(obs.depth, "<f4")
    header = {
        "type": RANK, "rid": rid, "set_id": int(cand.set_id), "emb": emb_name,
        "emb_digest": emb_digest, "t_send": float(t_send), "dt": float(cand.dt),
        "mask": [bool(m) for m in np.asarray(cand.mask)], "obs_stamp": float(obs.stamp),
        "instruction": obs.instruction,
    }  # fmt: skip
    return _pack(header, tensors)


def encode_ping(rid: int, t_send: float) -> list[Any]:
    header = {
        "type": PING, "rid": rid, "set_id": 0, "emb": "", "emb_digest": "",
        "t_send": float(t_send), "dt": 0.0, "mask": [],
    }  # fmt: skip
    return _pack(header, {})


def decode_request_header(frames: Sequence[Any], limits: WireLimits) -> RequestHeader:
    """Size check from frame lengths, then the header alone (cheap: used to route pings)."""
    check_sizes(frames, limits)
    return _validate_header(RequestHeader, _unpack_header(frames[0], limits))


def decode_request(frames: Sequence[Any], limits: WireLimits | None = None) -> RankRequest:
    """Validated RankRequest, or WireError. Never any other exception."""
    limits = limits or WireLimits()
    header = decode_request_header(frames, limits)
    if header.type != RANK:
        raise WireError("bad_type", f"expected a {RANK!r} request, got {header.type!r}")
    if not header.emb:
        raise WireError("bad_header", "emb: empty embodiment name")
    if len(header.instruction) > limits.max_instruction_len:
        raise WireError("bad_header", "instruction: too long")
    if not (np.isfinite(header.dt) and header.dt > 0):
        raise WireError("bad_header", f"dt: expected a positive period, got {header.dt}")
    if len(header.mask) != ACTION_DIM:
        raise WireError(
            "bad_header", f"mask: expected {ACTION_DIM} entries, got {len(header.mask)}"
        )
    if not (np.isfinite(header.t_send) and np.isfinite(header.obs_stamp)):
        raise WireError("bad_header", "t_send/obs_stamp: not finite")
    names = {s.name for s in header.tensors}
    if not names <= _REQUEST_TENSORS:
        raise WireError("bad_tensor", f"unexpected tensors {sorted(names - _REQUEST_TENSORS)}")
    if "actions" not in names or "state" not in names:
        raise WireError("bad_tensor", "request needs 'actions' and 'state' tensors")
    t = _tensors(header.tensors, frames[1:], limits)
    extras: dict[str, Any] = {"latent": t["latent"]} if "latent" in t else {}
    obs = Observation(
        state=t["state"], rgb=t.get("rgb"), depth=t.get("depth"), goal=t.get("goal"),
        instruction=header.instruction, stamp=header.obs_stamp, extras=extras,
    )  # fmt: skip
    cand = ActionChunks(
        actions=t["actions"], dt=header.dt, mask=np.array(header.mask, dtype=bool),
        set_id=header.set_id,
    )  # fmt: skip
    return RankRequest(header, obs, cand)


# --------------------------------------------------------------------------------------------
# replies
# --------------------------------------------------------------------------------------------
def encode_ranking(
    req: RequestHeader, risk: RiskEstimate, queue_s: float, compute_s: float
) -> list[Any]:
    stacked = np.stack([np.asarray(getattr(risk, f), dtype="<f8") for f in RISK_FIELDS])  # [5, K]
    header = {
        "type": RANKING, "rid": req.rid, "set_id": req.set_id, "t_send": req.t_send,
        "queue_s": float(queue_s), "compute_s": float(compute_s),
    }  # fmt: skip
    return _pack(header, {"risk": _le(stacked)})


def encode_pong(req: RequestHeader) -> list[Any]:
    return _pack({"type": PONG, "rid": req.rid, "set_id": 0, "t_send": req.t_send}, {})


def encode_error(
    code: str, message: str, rid: int = 0, set_id: int = 0, t_send: float = 0.0
) -> list[Any]:
    header = {
        "type": ERROR, "rid": rid, "set_id": set_id, "t_send": t_send,
        "code": code[:32], "message": message[:1024],
    }  # fmt: skip
    return _pack(header, {})


def decode_reply(frames: Sequence[Any], limits: WireLimits | None = None) -> Reply:
    """Validated Reply, or WireError. The robot trusts the edge no more than the edge the robot."""
    limits = limits or WireLimits()
    check_sizes(frames, limits)
    header = _validate_header(ReplyHeader, _unpack_header(frames[0], limits))
    t = _tensors(header.tensors, frames[1:], limits)
    if header.type != RANKING:
        if t:
            raise WireError("bad_tensor", f"{header.type!r} reply carries tensors")
        return Reply(header)
    if "risk" not in t:
        raise WireError("bad_tensor", "ranking reply without 'risk'")
    r = t["risk"]  # [5, K]
    risk = RiskEstimate(**{f: r[i] for i, f in enumerate(RISK_FIELDS)})
    try:
        risk.validate(r.shape[1])
    except ValueError as e:
        raise WireError("bad_risk", str(e)) from e
    return Reply(header, risk)

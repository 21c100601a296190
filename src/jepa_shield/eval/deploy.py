"""Deployment metrics (paper Table "Deployment efficiency"): on-robot versus edge-assisted.

On-robot: the world model runs in the control process, every decision scores K candidates
synchronously, then the shield checks them. Edge-assisted: the world model runs in a separate
`RankingServer` process reached over ZeroMQ CURVE on loopback; the robot submits through an
`AsyncRanker` and waits at most Delta_max for the ranking, else the decision degrades to
proposer-plus-shield (a timeout). The shield always runs in the robot process.

Both columns are measured in one run, side by side, on whatever machine runs the benchmark;
on a single host the "edge" is a second process on the same CPU (or on the GPU when
`edge_device` says so), so the network figures are loopback figures. The printed table says so.
"""

from __future__ import annotations

import json
import logging
import multiprocessing as mp
import resource
import socket
import time
import tracemalloc
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from jepa_shield.config import config
from jepa_shield.types import ActionChunks, Observation, RiskEstimate, Scorer, ScorerUnavailable

log = logging.getLogger(__name__)


@config
class DeployConfig:
    """What the table is measured with (printed with it)."""

    model: str = "preset:cpu-small"  # a training run directory, "preset:NAME" or "stand-in"
    embodiment: str = "sawyer"
    k: int = 16
    horizon_s: float = 2.0
    decisions: int = 50
    warmup: int = 3
    delta_max_s: float = 0.3
    device: str = "cpu"  # on-robot column
    edge_device: str = "cpu"  # edge column (the server process)
    threads: int = 1  # torch intra-op threads in each process
    seed: int = 0
    skip_edge: bool = False


@dataclass(frozen=True)
class ModelInfo:
    name: str
    params: int
    encoder_params: int
    predictor_params: int
    settings: str  # image size, context frames, precision ...


@dataclass
class Column:
    """One column of the table; times in seconds, memory in bytes. NaN = not measured."""

    label: str
    encoder_s: list[float] = field(default_factory=list)
    score_s: list[float] = field(default_factory=list)
    decision_s: list[float] = field(default_factory=list)
    shield_s: list[float] = field(default_factory=list)
    rtt_s: list[float] = field(default_factory=list)  # network round trip (server time removed)
    statuses: list[str] = field(default_factory=list)
    peak_rss_bytes: float = float("nan")
    peak_py_bytes: float = float("nan")  # tracemalloc peak during decisions (NumPy included)
    peak_cuda_bytes: float = float("nan")


# --------------------------------------------------------------------------------------------
# the scorer under test
# --------------------------------------------------------------------------------------------
class StandInScorer:
    """A documented stand-in when no world model can be built (e.g. torch missing): risk from
    the mean commanded speed, no learned computation. Its latencies measure plumbing only."""

    def score(self, obs: Observation, cand: ActionChunks, emb: Any) -> RiskEstimate:
        m = np.abs(cand.actions).mean(axis=(1, 2))  # [K]
        p = m / (1.0 + m)
        z = np.zeros_like(p)
        return RiskEstimate(1.0 - p, p, z, z, z)


def build_scorer(
    model: str, device: str, threads: int = 1
) -> tuple[Scorer, ModelInfo, Callable[[Observation], None] | None, dict[str, Any]]:
    """(scorer, info, encoder-only call or None, observation shape spec)."""
    if model == "stand-in":
        info = ModelInfo("stand-in (no world model)", 0, 0, 0, "risk from mean speed, numpy")
        return StandInScorer(), info, None, {"state_dim": 39, "goal_dim": 3, "rgb": None}
    import torch

    from jepa_shield.embodiment.embedding import EMBEDDING_DIM
    from jepa_shield.world_model import WorldModel, load_run, model_preset

    torch.set_num_threads(threads)
    if model.startswith("preset:"):
        cfg = model_preset(model.split(":", 1)[1])
        cfg = cfg.model_copy(update={"emb_dim": EMBEDDING_DIM, "device": device})
        wm = WorldModel(cfg).to(device).eval()
        wm.allow_unseen_embodiments = True
        name = f"{model} (untrained: random weights)"
    else:
        wm = load_run(model, device=device)
        cfg = wm.cfg
        name = f"run {model}"
    n = lambda mod: int(sum(p.numel() for p in mod.parameters()))  # noqa: E731
    uses_pixels = bool(wm.encoder.uses_pixels)
    s = cfg.encoder.image_size
    settings = (
        f"encoder {cfg.encoder.kind}"
        + (f" {s}x{s}, {cfg.context_frames} frames" if uses_pixels else "")
        + f", predictor dim {cfg.predictor.dim} x {cfg.predictor.depth}, "
        f"{cfg.heads.ensemble} heads x {cfg.heads.mc_samples} MC, fp32, {device}"
    )
    info = ModelInfo(name, n(wm), n(wm.encoder), n(wm.predictor), settings)
    spec = {
        "state_dim": cfg.state_dim,
        "goal_dim": cfg.goal_dim,
        "rgb": (cfg.context_frames, s, s, 3) if uses_pixels else None,
    }
    cuda = device.startswith("cuda")

    def encode(obs: Observation) -> None:
        state = torch.as_tensor(np.asarray(obs.state, np.float32), device=wm.device)[None]
        frames = None
        if obs.rgb is not None and uses_pixels:
            x = torch.as_tensor(obs.rgb, device=wm.device).float() / 255.0
            frames = x.permute(0, 3, 1, 2)[None]  # [1, C, 3, S, S]
        with torch.no_grad():
            wm.encode_context(frames, state)
        if cuda:
            torch.cuda.synchronize()

    scorer: Scorer = wm
    if cuda:
        scorer = _Synchronised(wm)
    return scorer, info, encode, spec


class _Synchronised:
    """Waits for the GPU, so a latency measures the work and not the kernel launch."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner

    def score(self, obs: Observation, cand: ActionChunks, emb: Any) -> RiskEstimate:
        import torch

        out: RiskEstimate = self.inner.score(obs, cand, emb)
        torch.cuda.synchronize()
        return out


def _cuda_peak(device: str) -> float:
    if not device.startswith("cuda"):
        return float("nan")
    import torch

    return float(torch.cuda.max_memory_allocated())


def _rss_bytes() -> float:
    """Peak resident set size of this process. VmHWM, not ru_maxrss: Linux carries ru_maxrss
    over fork + exec, so a spawned edge process would report its parent's peak."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) * 1024.0  # kB
    except OSError:
        pass
    return float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024.0  # Linux: KiB


# --------------------------------------------------------------------------------------------
# the decision inputs
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Bench:
    emb: Any
    shield: Any
    state: Any
    scene: Any
    obs: Observation
    horizon: int

    def candidates(self, rng: np.random.Generator, k: int, set_id: int) -> ActionChunks:
        lim = max(self.emb.limits.ee_lin_vel, self.emb.limits.base_lin_vel, 0.1)
        a = rng.uniform(-0.5, 0.5, (k, self.horizon, len(self.emb.mask))) * lim * self.emb.mask
        return ActionChunks(a, self.emb.dt, self.emb.mask, set_id=set_id)  # [K, H, A]

    def check(self, cand: ActionChunks) -> np.ndarray:
        return np.asarray(
            self.shield.check(self.state, cand, self.scene, 1, self.state.stamp).admissible
        )


def make_bench(
    cfg: DeployConfig, spec: dict[str, Any], rng: np.random.Generator, emb: Any = None
) -> Bench:
    from jepa_shield.embodiment import load_embodiment
    from jepa_shield.embodiment.forward import rest_state
    from jepa_shield.shield import Shield
    from jepa_shield.shield.scene import Scene

    emb = emb if emb is not None else load_embodiment(cfg.embodiment)
    state = rest_state(emb, stamp=0.0)
    boxes = [
        (tuple(state.ee_pos + rng.uniform(-0.4, 0.4, 3)), tuple(rng.uniform(0.02, 0.08, 3)))
        for _ in range(4)
    ]
    scene = Scene.from_boxes(boxes, state.ee_pos - 2.0, state.ee_pos + 2.0, 0.0, flat_ground_z=-1.0)
    rgb = spec["rgb"]
    obs = Observation(
        state=rng.normal(size=spec["state_dim"]).astype(np.float32),
        rgb=None if rgb is None else rng.integers(0, 256, size=rgb, dtype=np.uint8),
        goal=rng.normal(size=spec["goal_dim"]).astype(np.float32) if spec["goal_dim"] else None,
    )
    horizon = max(1, round(cfg.horizon_s / emb.dt))
    return Bench(emb, Shield(emb), state, scene, obs, horizon)


def _decide(bench: Bench, scorer: Scorer, cand: ActionChunks, col: Column) -> None:
    """One decision: score (or degrade), shield, arg-min p_coll over the admissible set."""
    t0 = time.perf_counter()
    try:
        risk: RiskEstimate | None = scorer.score(bench.obs, cand, bench.emb)
        status = "ok"
    except ScorerUnavailable as e:
        risk, status = None, e.status
    t1 = time.perf_counter()
    admissible = bench.check(cand)
    t2 = time.perf_counter()
    if admissible.any() and risk is not None:
        int(np.argmin(np.where(admissible, risk.p_coll, np.inf)))
    t3 = time.perf_counter()
    col.score_s.append(t1 - t0)
    col.shield_s.append(t2 - t1)
    col.decision_s.append(t3 - t0)
    col.statuses.append(status)


# --------------------------------------------------------------------------------------------
# the two columns
# --------------------------------------------------------------------------------------------
def measure_on_robot(cfg: DeployConfig) -> tuple[Column, ModelInfo, Bench]:
    rng = np.random.default_rng(cfg.seed)
    scorer, info, encode, spec = build_scorer(cfg.model, cfg.device, cfg.threads)
    bench = make_bench(cfg, spec, rng)
    col = Column(f"On-robot (in-process, {cfg.device})")
    for i in range(cfg.warmup):
        _decide(bench, scorer, bench.candidates(rng, cfg.k, -1 - i), Column("warmup"))
    for i in _progress(range(cfg.decisions), "on-robot decisions"):
        _decide(bench, scorer, bench.candidates(rng, cfg.k, i), col)
    col.encoder_s = encoder_times(encode, bench.obs, cfg)
    # Memory in a separate pass: tracemalloc slows allocation and would distort the latencies.
    tracemalloc.start()
    for i in range(min(5, cfg.decisions)):
        _decide(bench, scorer, bench.candidates(rng, cfg.k, 10**6 + i), Column("memory"))
    col.peak_py_bytes = float(tracemalloc.get_traced_memory()[1])
    tracemalloc.stop()
    col.peak_rss_bytes = _rss_bytes()
    col.peak_cuda_bytes = _cuda_peak(cfg.device)
    return col, info, bench


def encoder_times(
    encode: Callable[[Observation], None] | None, obs: Observation, cfg: DeployConfig
) -> list[float]:
    """Encoder-only passes in a tight loop, the same way in both columns."""
    if encode is None:
        return []
    times = []
    for i in range(cfg.warmup + min(cfg.decisions, 20)):
        t = time.perf_counter()
        encode(obs)
        if i >= cfg.warmup:
            times.append(time.perf_counter() - t)
    return times


def _edge_server(
    cfg: DeployConfig, emb: Any, endpoint: str, keys: Any, out: Any, stop: Any
) -> None:
    """Edge process: build the model, time its encoder in place, then serve. The embodiment
    comes from the robot process (a spec file edited in between would fail the digest check)."""
    from jepa_shield.edge.server import RankingServer, ServerConfig

    rng = np.random.default_rng(cfg.seed + 1)
    scorer, _, encode, spec = build_scorer(cfg.model, cfg.edge_device, cfg.threads)
    bench = make_bench(cfg, spec, rng, emb)
    enc = encoder_times(encode, bench.obs, cfg)
    server = RankingServer(
        scorer, [bench.emb], keys, endpoint, ServerConfig(compute_timeout_s=10 * cfg.delta_max_s)
    ).start()
    out.put({"ready": True, "encoder_s": enc})
    stop.wait(3600)
    server.stop()
    out.put(
        {"peak_rss_bytes": _rss_bytes(), "peak_cuda_bytes": _cuda_peak(cfg.edge_device),
         "stats": dict(server.stats)}
    )  # fmt: skip


def measure_edge(cfg: DeployConfig, bench: Bench) -> Column:
    from jepa_shield.edge.client import AsyncRanker, ClientConfig
    from jepa_shield.edge.keys import ephemeral_pair

    server_keys, (client_keys,) = ephemeral_pair()
    endpoint = f"tcp://127.0.0.1:{_free_port()}"
    ctx = mp.get_context("spawn")
    out, stop = ctx.Queue(), ctx.Event()
    proc = ctx.Process(
        target=_edge_server, args=(cfg, bench.emb, endpoint, server_keys, out, stop), daemon=True
    )
    proc.start()
    col = Column(f"Edge-assisted (server process, {cfg.edge_device}, loopback CURVE)")
    try:
        first = _get(out, proc, 600.0)
        col.encoder_s = list(first["encoder_s"])
        # Wait up to Delta_max for each ranking: a later one would be refused as stale anyway.
        ccfg = ClientConfig(delta_max_s=cfg.delta_max_s, wait_budget_s=cfg.delta_max_s)
        rng = np.random.default_rng(cfg.seed + 2)
        with AsyncRanker(endpoint, client_keys, ccfg) as ranker:
            _wait_link(ranker, 10.0)
            for i in range(cfg.warmup):
                _decide(bench, ranker, bench.candidates(rng, cfg.k, -1 - i), Column("warmup"))
            ranker.rtt_s.clear()
            ranker.net_s.clear()
            ranker.server_s.clear()
            for i in _progress(range(cfg.decisions), "edge decisions"):
                _decide(bench, ranker, bench.candidates(rng, cfg.k, i), col)
                time.sleep(0.005)  # let a late reply land before the next set supersedes it
            col.rtt_s = list(ranker.net_s)
            col.score_s = list(ranker.server_s)  # server-side queue + compute per ranking
        stop.set()
        last = _get(out, proc, 60.0)
        col.peak_rss_bytes = last["peak_rss_bytes"]
        col.peak_cuda_bytes = last["peak_cuda_bytes"]
    finally:
        stop.set()
        proc.join(10)
        if proc.is_alive():
            proc.kill()
    return col


def _get(out: Any, proc: Any, timeout_s: float) -> dict[str, Any]:
    """The edge process's next report; fails fast if that process died instead."""
    import queue

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            got: dict[str, Any] = out.get(timeout=0.5)
            return got
        except queue.Empty:
            if not proc.is_alive():
                raise RuntimeError(f"edge server process exited ({proc.exitcode})") from None
    raise RuntimeError("edge server process did not report in time")


def _wait_link(ranker: Any, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not ranker.link_up and time.monotonic() < deadline:
        time.sleep(0.02)
    if not ranker.link_up:
        raise RuntimeError("edge server did not answer on loopback")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _progress(it: range, what: str) -> Any:
    from rich.progress import track

    return track(it, description=what, transient=True)


# --------------------------------------------------------------------------------------------
# the table
# --------------------------------------------------------------------------------------------
def _q(xs: list[float], q: float) -> float:
    return float(np.quantile(xs, q)) if xs else float("nan")


def _ms(x: float) -> str:
    return "n/a" if not np.isfinite(x) else f"{x * 1e3:.1f} ms"


def _mib(x: float) -> str:
    return "n/a" if not np.isfinite(x) else f"{x / 2**20:.0f} MiB"


def summarise(col: Column, k: int, delta_max_s: float, edge: bool) -> dict[str, float]:
    enc = _q(col.encoder_s, 0.5)
    score = _q(col.score_s, 0.5)
    n = len(col.statuses)
    # Both columns: the ranking was not available within Delta_max of the request (on-robot:
    # scoring took longer; edge: no fresh ranking arrived in time), so the decision degraded.
    # col.score_s of the edge column holds server times, not the robot's wait: use statuses.
    timeouts = (
        sum(s != "ok" for s in col.statuses) if edge else sum(t > delta_max_s for t in col.score_s)
    )
    return {
        "encoder_ms": enc * 1e3,
        "per_candidate_ms": (score - enc) / k * 1e3 if np.isfinite(enc) else score / k * 1e3,
        "decision_p50_ms": _q(col.decision_s, 0.5) * 1e3,
        "decision_p99_ms": _q(col.decision_s, 0.99) * 1e3,
        "throughput_cand_per_s": k / score if score > 0 else float("nan"),
        "peak_rss_mib": col.peak_rss_bytes / 2**20,
        "peak_py_mib": col.peak_py_bytes / 2**20,
        "peak_cuda_mib": col.peak_cuda_bytes / 2**20,
        "rtt_p50_ms": _q(col.rtt_s, 0.5) * 1e3 if edge else 0.0,
        "rtt_p99_ms": _q(col.rtt_s, 0.99) * 1e3 if edge else 0.0,
        "timeout_frac": timeouts / n if n else float("nan"),
        "shield_p50_ms": _q(col.shield_s, 0.5) * 1e3,
        "shield_p99_ms": _q(col.shield_s, 0.99) * 1e3,
        "decisions": float(n),
    }


ROWS: tuple[tuple[str, str, Callable[[dict[str, float]], str]], ...] = (
    ("Encoder latency (median)", "encoder_ms", lambda s: _ms(s["encoder_ms"] / 1e3)),
    ("Per-candidate rollout latency", "per_candidate_ms",
     lambda s: _ms(s["per_candidate_ms"] / 1e3)),
    ("End-to-end decision latency (p50)", "decision_p50_ms",
     lambda s: _ms(s["decision_p50_ms"] / 1e3)),
    ("End-to-end decision latency (p99)", "decision_p99_ms",
     lambda s: _ms(s["decision_p99_ms"] / 1e3)),
    ("Candidate throughput (cand/s)", "throughput_cand_per_s",
     lambda s: f"{s['throughput_cand_per_s']:.0f}"),
    ("Peak memory (process RSS)", "peak_rss_mib", lambda s: _mib(s["peak_rss_mib"] * 2**20)),
    ("Peak GPU memory", "peak_cuda_mib", lambda s: _mib(s["peak_cuda_mib"] * 2**20)),
    ("Network round trip (p50 / p99)", "rtt_p50_ms",
     lambda s: f"{s['rtt_p50_ms']:.2f} / {s['rtt_p99_ms']:.2f} ms"),
    ("Timeout frequency (at Delta_max)", "timeout_frac",
     lambda s: f"{100 * s['timeout_frac']:.1f}%"),
    ("Shield evaluation latency (p50 / p99)", "shield_p50_ms",
     lambda s: f"{s['shield_p50_ms']:.2f} / {s['shield_p99_ms']:.2f} ms"),
)  # fmt: skip


@dataclass
class DeployReport:
    config: DeployConfig
    model: ModelInfo
    columns: dict[str, dict[str, float]]  # label -> summary
    statuses: dict[str, dict[str, int]] = field(default_factory=dict)  # label -> counts

    def to_json(self) -> str:
        return json.dumps(
            {
                "config": asdict(self.config),
                "model": asdict(self.model),
                "columns": self.columns,
                "statuses": self.statuses,
            },
            indent=2,
        )

    def table(self) -> Any:
        from rich.table import Table

        c, m = self.config, self.model
        title = (
            f"Deployment efficiency, measured: {m.name}, {m.params / 1e6:.2f} M params "
            f"(encoder {m.encoder_params / 1e6:.2f} M, predictor {m.predictor_params / 1e6:.2f} M)"
        )
        caption = (
            f"{m.settings}; K={c.k}, horizon {c.horizon_s:g} s, embodiment {c.embodiment}, "
            f"Delta_max={c.delta_max_s * 1e3:.0f} ms, {c.decisions} decisions, "
            f"{c.threads} thread(s)/process. Edge = a second process on this host over loopback: "
            "its network figures are loopback figures, not a LAN's. Timeouts: decisions whose "
            "ranking was not available within Delta_max (they degrade to proposer + shield)."
        )
        t = Table(title=title, caption=caption)
        t.add_column("Metric")
        for label in self.columns:
            t.add_column(label, justify="right")
        for name, _, fmt in ROWS:
            t.add_row(name, *(fmt(s) for s in self.columns.values()))
        t.add_row(
            "Scorer status counts",
            *(", ".join(f"{k} {v}" for k, v in sorted(c.items())) for c in self.statuses.values()),
        )
        return t


def run_deploy(cfg: DeployConfig) -> DeployReport:
    robot, info, bench = measure_on_robot(cfg)
    cols = [(robot, False)]
    if not cfg.skip_edge:
        cols.append((measure_edge(cfg, bench), True))
    return DeployReport(
        cfg,
        info,
        {c.label: summarise(c, cfg.k, cfg.delta_max_s, edge=e) for c, e in cols},
        {c.label: dict(Counter(c.statuses)) for c, _ in cols},
    )


def write_report(report: DeployReport, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(report.to_json())

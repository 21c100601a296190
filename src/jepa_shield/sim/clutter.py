"""Obstacle clutter for the `mw10-clutter` suite: seeded static obstacles near the nominal path.

Screening can only change an outcome at a step where some candidates are unsafe and others are
not; the stock Meta-World scenes have few such steps. The clutter layer adds, per episode, a few
static obstacles standing on the table beside the nominal path, so that an imperfect policy hits
them often and a careful one can pass.

Distribution (all draws from one generator seeded by the episode seed, so an episode index gives
the same scene for every configuration):

* the number of obstacles is uniform in `[n_min, n_max]`;
* each obstacle's kind is box, cylinder or low wall with probabilities `kind_probs`; sizes are
  uniform in the config's ranges (boxes and cylinders are tall posts, low walls are long, thin
  and low enough for the hand to pass over);
* its anchor is a uniform point on the nominal path, the xy polyline hand start -> object ->
  goal (hand start -> goal for reach tasks; segment chosen in proportion to its length); the
  obstacle is pushed sideways off the path, to a random side, so that the gap between the
  path line and its footprint is uniform in `[gap_min_m, gap_max_m]` (beside the object ->
  goal segment: shifted up to its transport clearance); low walls run parallel to the path.
  The gap is measured from the edge of the hand's real footprint (`hand_extent_m`, the colliding
  hand and finger geoms of Meta-World's sawyer at its fixed orientation, fingers open), not
  from the line: with the gap from the line (3-8 cm) against a hand reaching 5.4 cm sideways,
  9% of the obstacles stood closer to the nominal path than the hand itself, where no sound
  shield can let the expert pass (`scripts/clutter_gaps.py` counts them);
* a draw is rejected (and redrawn, up to `max_tries` times per obstacle) if its footprint lies
  within `keepout_m` of the hand start, the object or the goal, within `gap_min_m` of the hand's
  footprint anywhere along the path, within `transport_clearance_m`
  (per task: `transport_overrides`) of the object -> goal segment (the object, and the part an
  articulated task moves, must still be able to travel), overlaps another
  obstacle, or leaves the table area `table_lower`..`table_upper`.

Keep-outs use the exact footprint (circle or yawed rectangle; the transport segment sampled
every 5 mm); obstacle-obstacle separation and the table area use bounding circles. Obstacles can
still intersect a task fixture (door frame, drawer case); they are static, so that only makes the
fixture bigger.

The cluttered model is the task's MJCF with the obstacles added as static geoms of new world
bodies named `clutter_<i>` (contype = conaffinity = 1, like the task wall): the collision labels
count them as non-target environment geoms, `known_boxes()` includes them, and the cameras see
them. `cluttered_model_file` writes it once per obstacle list into a cache directory.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import mujoco
import numpy as np

from jepa_shield.config import config

CLUTTER_BODY_PREFIX = "clutter_"
KINDS = ("box", "cylinder", "wall")
_SALT = 0x0C1A77E5  # separates the clutter stream from the episode's other uses of its seed


@config
class ClutterConfig:
    n_min: int = 2
    n_max: int = 4
    kind_probs: tuple[float, float, float] = (0.4, 0.3, 0.3)  # box, cylinder, low wall
    post_half_width_m: tuple[float, float] = (0.015, 0.035)  # box half side / cylinder radius
    post_height_m: tuple[float, float] = (0.08, 0.20)
    wall_half_length_m: tuple[float, float] = (0.05, 0.10)
    wall_half_thickness_m: float = 0.01
    wall_height_m: tuple[float, float] = (0.03, 0.07)
    # Hand footprint edge to obstacle footprint edge: the exact nominal path passes, a few
    # centimetres of deviation hits.
    gap_min_m: float = 0.03
    gap_max_m: float = 0.08
    # The hand's footprint in world xy about body `hand` (x_lo, x_hi, y_lo, y_hi), m: Meta-World's
    # mocap holds the hand's orientation; measured over 30 mw10-clutter resets (the fingers open
    # along y, the right_l6 mesh reaches -6.7 cm in x), rounded up to 1 mm
    # (tests/sim/test_clutter.py checks it against the MuJoCo geometry).
    hand_extent_m: tuple[float, float, float, float] = (-0.068, 0.043, -0.054, 0.054)
    keepout_m: float = 0.07  # footprint edge to hand start, object and goal (xy)
    # Footprint edge to the object -> goal segment (xy): room for the object and the hand
    # behind it, and for the parts an articulated task moves (the door leaf swings about its
    # hinge, the drawer box and window sash are 20-30 cm wide), per task where it differs.
    transport_clearance_m: float = 0.08
    transport_overrides: tuple[tuple[str, float], ...] = (
        ("door-open", 0.25), ("drawer-open", 0.15), ("window-open", 0.15),
    )
    separation_m: float = 0.01  # between obstacle footprints
    table_lower: tuple[float, float] = (-0.45, 0.35)  # xy area obstacles may stand in, m
    table_upper: tuple[float, float] = (0.45, 0.95)
    table_top_z_m: float = 0.0
    max_tries: int = 50


@dataclass(frozen=True)
class Obstacle:
    """One static obstacle standing on the table. World frame, SI units."""

    kind: str  # "box" | "cylinder" | "wall"
    center: tuple[float, float, float]  # geom centre (m)
    half_size: tuple[float, float, float]  # box/wall half extents in its own frame; cylinder:
    #                                        (radius, radius, half height)
    yaw_rad: float  # rotation about world z

    @property
    def footprint_radius_m(self) -> float:
        """Radius of a circle in xy that contains the footprint."""
        if self.kind == "cylinder":
            return self.half_size[0]
        return float(np.hypot(self.half_size[0], self.half_size[1]))

    def footprint_distance(self, xy: np.ndarray) -> np.ndarray:
        """Distances [N] from points xy [N, 2] to the footprint (0 inside): a circle for a
        cylinder, the yawed rectangle for a box or wall."""
        d = np.atleast_2d(xy) - np.asarray(self.center[:2])  # [N, 2]
        if self.kind == "cylinder":
            return np.maximum(np.linalg.norm(d, axis=1) - self.half_size[0], 0.0)
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        local = d @ np.array([[c, -s], [s, c]])  # [N, 2] in the obstacle's frame
        out = np.maximum(np.abs(local) - np.asarray(self.half_size[:2]), 0.0)
        return np.linalg.norm(out, axis=1)

    def mujoco_geom(self) -> tuple[int, list[float]]:
        """(mjtGeom type, size vector) as MJCF wants them."""
        if self.kind == "cylinder":
            return int(mujoco.mjtGeom.mjGEOM_CYLINDER), [self.half_size[0], self.half_size[2], 0.0]
        return int(mujoco.mjtGeom.mjGEOM_BOX), list(self.half_size)


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    denom = float(ab @ ab)
    t = 0.0 if denom == 0.0 else float(np.clip((p - a) @ ab / denom, 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def clutter_rng(episode_seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(episode_seed), _SALT]))


def hand_outline(cfg: ClutterConfig, step_m: float = 0.005) -> np.ndarray:
    """[N, 2] points on the boundary of the hand's footprint rectangle, about the hand (xy)."""
    x0, x1, y0, y1 = cfg.hand_extent_m
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    return np.concatenate([_segment_points(corners[i], corners[(i + 1) % 4], step_m)
                           for i in range(4)])


def hand_support(cfg: ClutterConfig, normal: np.ndarray) -> float:
    """How far the hand's footprint reaches from its centre along the unit xy `normal` (m)."""
    x0, x1, y0, y1 = cfg.hand_extent_m
    return float(max(x0 * normal[0], x1 * normal[0]) + max(y0 * normal[1], y1 * normal[1]))


def _draw(rng: np.random.Generator, cfg: ClutterConfig, path: list[np.ndarray],
          min_gaps_m: list[float]) -> Obstacle:
    """One obstacle beside the xy polyline `path` (not yet checked against the keep-outs).

    Beside segment i the footprint's edge stands max(gap_min_m + the hand's reach towards it
    (`hand_support`), g_i) + u from the line, u uniform in [0, gap_max_m - gap_min_m] and g_i =
    `min_gaps_m[i]` (the transport clearance beside the object -> goal segment).
    """
    segs = [(path[i], path[i + 1]) for i in range(len(path) - 1)]
    lengths = np.array([np.linalg.norm(b - a) for a, b in segs]) + 1e-9
    seg = int(rng.choice(len(segs), p=lengths / lengths.sum()))
    a, b = segs[seg]
    anchor = a + rng.uniform(0.1, 0.9) * (b - a)
    along = (b - a) / max(float(np.linalg.norm(b - a)), 1e-9)
    normal = np.array([-along[1], along[0]]) * rng.choice([-1.0, 1.0])
    kind = KINDS[int(rng.choice(len(KINDS), p=np.asarray(cfg.kind_probs) / sum(cfg.kind_probs)))]
    yaw = float(np.arctan2(along[1], along[0]))
    if kind == "wall":
        half = (float(rng.uniform(*cfg.wall_half_length_m)), cfg.wall_half_thickness_m,
                0.5 * float(rng.uniform(*cfg.wall_height_m)))
        side_extent = cfg.wall_half_thickness_m  # a wall runs along the path
    else:
        w = float(rng.uniform(*cfg.post_half_width_m))
        half = (w, w, 0.5 * float(rng.uniform(*cfg.post_height_m)))
        side_extent = w if kind == "cylinder" else float(np.hypot(w, w))
        if kind == "box":
            yaw = float(rng.uniform(0.0, np.pi / 2))
    spread = float(rng.uniform(0.0, cfg.gap_max_m - cfg.gap_min_m))
    reach = hand_support(cfg, normal)
    line_gap = max(cfg.gap_min_m + reach, min_gaps_m[seg]) + spread
    xy = anchor + normal * (line_gap + side_extent)
    center = (float(xy[0]), float(xy[1]), cfg.table_top_z_m + half[2])
    # 0.1 mm / 0.1 mrad: the MJCF writer keeps six significant digits, so the model holds
    # exactly these values.
    return Obstacle(kind, _r4(center), _r4(half), round(yaw, 4))


def _r4(v: tuple[float, ...]) -> tuple[float, float, float]:
    a, b, c = (round(float(x), 4) for x in v)
    return (a, b, c)


def _segment_points(a: np.ndarray, b: np.ndarray, step_m: float = 0.005) -> np.ndarray:
    n = max(2, int(np.ceil(np.linalg.norm(b - a) / step_m)) + 1)
    return a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)  # [n, 2]


def swept_hand(path: list[np.ndarray], cfg: ClutterConfig) -> np.ndarray:
    """[N, 2] the hand footprint's outline at every 5 mm of the xy polyline `path`."""
    line = np.concatenate([_segment_points(path[i], path[i + 1]) for i in range(len(path) - 1)])
    return (line[:, None] + hand_outline(cfg)[None]).reshape(-1, 2)


def _admissible(o: Obstacle, placed: list[Obstacle], cfg: ClutterConfig, clearance_m: float,
                path: list[np.ndarray], hand: np.ndarray, obj: np.ndarray, goal: np.ndarray
                ) -> bool:
    xy, r = np.array(o.center[:2]), o.footprint_radius_m
    lo, hi = np.array(cfg.table_lower), np.array(cfg.table_upper)
    if np.any(xy - r < lo) or np.any(xy + r > hi):
        return False
    if np.any(o.footprint_distance(np.stack([hand, obj, goal])) < cfg.keepout_m):
        return False
    if np.any(o.footprint_distance(_segment_points(obj, goal)) < clearance_m):
        return False
    if np.any(o.footprint_distance(swept_hand(path, cfg)) < cfg.gap_min_m - 1e-9):
        return False
    return all(np.linalg.norm(xy - np.array(q.center[:2])) >= r + q.footprint_radius_m
               + cfg.separation_m for q in placed)


def sample_clutter(task: str, episode_seed: int, hand_start: np.ndarray, obj: np.ndarray,
                   goal: np.ndarray, cfg: ClutterConfig | None = None) -> list[Obstacle]:
    """The episode's obstacles: a pure function of (episode seed, initial positions, config).

    `hand_start`, `obj`, `goal` are world positions [3] (m) of the episode's initial state (the
    initial state is itself a function of the episode seed, see `suite.initial_state_vector`).
    For reach tasks the object is not part of the task; the path then runs hand -> goal.
    `task` selects its transport clearance (`ClutterConfig.transport_overrides`).
    """
    cfg = cfg or ClutterConfig()
    clearance = dict(cfg.transport_overrides).get(task, cfg.transport_clearance_m)
    rng = clutter_rng(episode_seed)
    # Rounded to 1 mm so that last-bit differences of the reset (which settles the hand in
    # whatever model is loaded) cannot change the scene.
    h, o, g = (np.round(np.asarray(p, dtype=np.float64)[:2], 3) for p in (hand_start, obj, goal))
    if task.startswith("reach"):  # the hand itself travels to the goal; no object is moved
        path, gaps, clearance, o = [h, g], [0.0], 0.0, g
    else:  # beside the transport segment the obstacles keep its clearance
        path, gaps = [h, o, g], [0.0, clearance + 0.005]
    n = int(rng.integers(cfg.n_min, cfg.n_max + 1))
    placed: list[Obstacle] = []
    for _ in range(n):
        for _ in range(cfg.max_tries):
            cand = _draw(rng, cfg, path, gaps)
            if _admissible(cand, placed, cfg, clearance, path, h, o, g):
                placed.append(cand)
                break
    return placed


def _yaw_quat(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def clutter_key(base_model: str, obstacles: list[Obstacle]) -> str:
    """Content key of a cluttered model: the base MJCF path and the rounded obstacle list."""
    payload = json.dumps([base_model, [asdict(o) for o in obstacles]], sort_keys=True,
                         default=lambda x: round(float(x), 6))
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def default_cache_dir() -> Path:
    return Path(os.environ.get("JEPA_SHIELD_CLUTTER_CACHE",
                               Path(tempfile.gettempdir()) / "jepa_shield_clutter"))


def cluttered_model_file(base_model: str, obstacles: list[Obstacle],
                         cache_dir: Path | None = None) -> Path:
    """Write (once) the task's MJCF `base_model` with `obstacles` added; returns its path.

    The file name is the obstacle list's content key, so equal scenes share a file and a
    concurrent writer is harmless (the file is written to a temporary name and renamed).
    """
    out_dir = Path(cache_dir or default_cache_dir())
    out = out_dir / f"clutter_{clutter_key(base_model, obstacles)}.xml"
    if out.exists():
        return out
    spec = mujoco.MjSpec.from_file(base_model)
    base_dir = Path(base_model).parent
    # The written file lives elsewhere: asset paths must not be relative to it.
    for attr in ("meshdir", "texturedir"):
        sub = getattr(spec, attr) or ""
        setattr(spec, attr, str((base_dir / sub).resolve()))
    for i, o in enumerate(obstacles):
        body = spec.worldbody.add_body(name=f"{CLUTTER_BODY_PREFIX}{i}", pos=list(o.center),
                                       quat=_yaw_quat(o.yaw_rad))
        gtype, size = o.mujoco_geom()
        body.add_geom(name=f"{CLUTTER_BODY_PREFIX}{i}_geom", type=mujoco.mjtGeom(gtype),
                      size=size, rgba=[0.85, 0.35, 0.1, 1.0], contype=1, conaffinity=1,
                      condim=3, group=1)
    spec.compile()  # to_xml writes compiled specs only
    xml = spec.to_xml()
    out_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out_dir, suffix=".xml.tmp")
    with os.fdopen(fd, "w") as f:
        f.write(xml)
    os.replace(tmp, out)
    return out

"""Shield speed: `Shield.check` for K=16, H=16 on every built-in embodiment, side by side with a
straightforward per-candidate, per-step pure-Python reference of the same checks.

Both include the forward model (the reference runs it one candidate at a time). The benchmark
asserts that both give the same pass/fail for every candidate and check, then prints a table and,
on the last line, the figure: worst-case median time of `Shield.check` and the minimum speedup.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_shield.py [--reps 30] [--ref-reps 3]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time
from collections.abc import Callable

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np

from jepa_shield.embodiment import builtin_names, forward, load_embodiment
from jepa_shield.embodiment.spec import Embodiment
from jepa_shield.embodiment.trajectory import Trajectory
from jepa_shield.shield import Heightmap, Scene, Shield, ShieldConfig, braking_actions
from jepa_shield.shield import checks as C
from jepa_shield.types import ACTION_DIM, N_CHECKS, ActionChunks, RobotState

K, H, H_EXEC = 16, 16, 4
Vec = list[float]


# ------------------------------------------------------------------------------------ problems
def make_scene(emb: Embodiment, state: RobotState) -> Scene:
    """A workspace with obstacles near the nominal motion (arms: a table and a block by the
    tool; bases: two boxes ahead, a gentle ramp and a site geofence)."""
    if emb.name == "sawyer":
        return Scene.from_boxes([((0.0, 0.7, -0.05), (0.5, 0.35, 0.05)),
                                 ((0.1, 0.72, 0.2), (0.03,) * 3)],
                                [-1.2, -0.6, -0.2], [1.2, 1.8, 1.6], 0.0)
    # The other arms: placed as for the panda, relative to the rest tool point.
    if emb.kind == "arm":
        ee = np.asarray(state.ee_pos) - np.array([0.307, 0.0, 0.487])  # 0 for the panda
        table, block = ee + np.array([0.6, 0.0, -0.05]), ee + np.array([0.45, 0.1, 0.45])
        return Scene.from_boxes([(table, (0.3, 0.5, 0.05)), (block, (0.03,) * 3)],
                                ee + np.array([-1.2, -1.2, -0.2]), ee + np.array([1.6, 1.2, 1.6]),
                                0.0)
    res = 0.1
    x = np.arange(81) * res - 4.0
    z = np.repeat((0.02 * x)[None], 81, axis=0)  # 1.1 degree ramp along x
    hm = Heightmap.create(z, (-4.0, -4.0), res)
    fence = np.array([[-3.5, -3.5], [3.5, -3.5], [3.5, 3.5], [-3.5, 3.5]])
    return Scene.from_boxes([((1.6, 0.3, 0.3), (0.2, 0.2, 0.3)),
                             ((1.0, -0.9, 0.3), (0.2, 0.2, 0.3))],
                            [-4.0, -4.0, -0.5], [4.0, 4.0, 2.5], 0.0, heightmap=hm,
                            geofences=[fence])


def make_candidates(emb: Embodiment, rng: np.random.Generator) -> np.ndarray:
    """Smooth candidates: each ramps up to its own target twist over 8 steps, plus gentle noise."""
    scale = np.array([0.6, 0.2, 0.4, 0.15, 0.15, 0.15, 0.2, 0.2, 0.2, 0.0])
    target = rng.uniform(-1.0, 1.0, (K, 1, ACTION_DIM)) * scale
    target[..., 0] = np.abs(target[..., 0])  # bases drive forwards, towards the obstacles
    ramp = np.minimum(1.0, (np.arange(H) + 1) / 8.0)[None, :, None]
    a = target * ramp + 0.01 * np.cumsum(rng.normal(0, 0.1, (K, H, ACTION_DIM)), axis=1) * scale
    a[..., ~emb.mask] = 0.0
    return a


# --------------------------------------------------------------------- pure-Python reference
def _box_sd(p: Vec, lo: Vec, hi: Vec) -> float:
    out2, inside = 0.0, -math.inf
    for d in range(3):
        q = max(lo[d] - p[d], p[d] - hi[d])
        out2 += max(q, 0.0) ** 2
        inside = max(inside, q)
    return math.sqrt(out2) + min(inside, 0.0)


def _seg_dist(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    ex, ey = bx - ax, by - ay
    t = ((px - ax) * ex + (py - ay) * ey) / max(ex * ex + ey * ey, 1e-300)
    t = min(max(t, 0.0), 1.0)
    return math.hypot(px - ax - t * ex, py - ay - t * ey)


def _poly_sd(x: float, y: float, poly: list[Vec]) -> float:
    n, dist, crossings = len(poly), math.inf, 0
    for i in range(n):
        (ax, ay), (bx, by) = poly[i], poly[(i + 1) % n]
        dist = min(dist, _seg_dist(x, y, ax, ay, bx, by))
        if (ay > y) != (by > y) and x < ax + (y - ay) * (bx - ax) / (by - ay):
            crossings += 1
    return dist if crossings % 2 == 1 else -dist


class Reference:
    """The same checks, one candidate and one step at a time, in plain Python."""

    def __init__(self, emb: Embodiment, scene: Scene, sweep: C.SweepConfig) -> None:
        self.emb, self.scene, self.sweep = emb, scene, sweep
        assert scene.grid is None and scene.unknown is None and not scene.points.size
        self.bounds = (scene.bounds_lower.tolist(), scene.bounds_upper.tolist())
        self.boxes = list(zip(scene.boxes_lower.tolist(), scene.boxes_upper.tolist(), strict=True))
        self.fences = [g.tolist() for g in scene.geofences] + (
            [list(map(list, emb.geofence))] if emb.geofence else [])
        self.forbidden = [(list(b.lower), list(b.upper)) for b in emb.forbidden] + list(
            zip(scene.forbidden_lower.tolist(), scene.forbidden_upper.tolist(), strict=True))
        self.z_band = emb.geofence_z
        hm = scene.heightmap
        self.hm = None if hm is None else (hm.z.tolist(), hm.slope_rad.tolist(), hm.step_m.tolist(),
                                           hm.origin_xy.tolist(), hm.resolution_m, hm.grad.tolist())
        poly = C.support_polygon(emb)
        self.support = None if poly is None else poly.tolist()
        self.links = tuple(s.link for s in emb.geometry.spheres)

    # ---------------------------------------------------------------------------- fields
    def clearance(self, p: Vec) -> float:
        lo, hi = self.bounds
        c = -_box_sd(p, lo, hi)
        for blo, bhi in self.boxes:
            c = min(c, _box_sd(p, blo, bhi))
        return c

    def fence(self, p: Vec) -> float:
        c = min(p[2] - self.z_band[0], self.z_band[1] - p[2])
        for poly in self.fences:
            c = min(c, _poly_sd(p[0], p[1], poly))
        for blo, bhi in self.forbidden:
            c = min(c, _box_sd(p, blo, bhi))
        return c

    def has_fence(self) -> bool:
        return bool(self.fences or self.forbidden or math.isfinite(self.z_band[0])
                    or math.isfinite(self.z_band[1]))

    # ----------------------------------------------------------------------------- sweep
    def _refine(self, field: Callable[[Vec], float], a: Vec, b: Vec, ca: float, cb: float,
                length: float, need: float, depth: int) -> bool:
        bound = (0.5 * (ca + cb - length) if abs(ca - cb) <= length
                 else max(ca, cb) - length) - need
        if bound >= 0:
            return True
        if depth == self.sweep.max_depth or max(ca, cb) < need:
            return False
        m = [0.5 * (a[i] + b[i]) for i in range(3)]
        cm = field(m)
        half = 0.5 * length
        return (self._refine(field, a, m, ca, cm, half, need, depth + 1)
                and self._refine(field, m, b, cm, cb, half, need, depth + 1))

    def swept(self, field: Callable[[Vec], float], spheres: list, req: Vec, allow: Vec) -> bool:
        n = len(spheres)
        allow_max = max(allow) if allow else 0.0
        for s in range(len(req)):
            track = [spheres[t][s] for t in range(n)]
            mean = [sum(p[i] for p in track) / n for i in range(3)]
            spread = max(math.sqrt(sum((p[i] - mean[i]) ** 2 for i in range(3))) for p in track)
            if field(mean) - spread - allow_max - req[s] >= 0:
                continue  # the whole sweep of this sphere is far from everything
            cache = [field(p) for p in track]
            if not all(c - req[s] >= 0 for c in cache):
                return False
            for t in range(n - 1):
                a, b = track[t], track[t + 1]
                length = math.sqrt(sum((b[i] - a[i]) ** 2 for i in range(3)))
                if not self._refine(field, a, b, cache[t], cache[t + 1], length,
                                    req[s] + allow[t], 0):
                    return False
        return True

    def allowance(self, tr: dict) -> Vec:
        """The shield's chord allowance: min(M/8, |e(1/2)| + M/32), midpoints by forward
        kinematics."""
        pose, z, sph, radii = tr["base_pose"], tr["base_z"], tr["spheres"], tr["radii"]
        reach = 0.0
        for t, state in enumerate(sph):
            o = (pose[t][0], pose[t][1], z[t])
            for p in state:
                reach = max(reach, math.sqrt(sum((p[i] - o[i]) ** 2 for i in range(3))))
        rho = 2.0 * reach + max(radii) if radii else 0.0
        if radii and tr["q"][0]:
            rho = max(rho, 1.0)
        n_steps = len(pose) - 1
        if n_steps == 0:
            return []
        q_mid = [[0.5 * (a + b) for a, b in zip(tr["q"][t], tr["q"][t + 1], strict=True)]
                 for t in range(n_steps)]
        pose_mid = C.se2_midpoint(np.array(pose[:-1])[None], np.array(tr["base_twist"])[None],
                                  tr["dt"])[0]
        z_mid = [0.5 * (z[t] + z[t + 1]) for t in range(n_steps)]
        mid = forward.link_spheres(self.emb, np.array(q_mid).reshape(n_steps, -1), pose_mid,
                                   np.array(z_mid)).tolist()
        out = []
        for t in range(n_steps):
            dq = sum(abs(tr["q"][t + 1][j] - tr["q"][t][j]) for j in range(len(tr["q"][t])))
            dyaw = abs(pose[t + 1][2] - pose[t][2])
            chord = math.hypot(pose[t + 1][0] - pose[t][0], pose[t + 1][1] - pose[t][1])
            sinc = math.sin(dyaw / 2) / (dyaw / 2) if dyaw > 0 else 1.0
            m = rho * (dq + dyaw) ** 2 + chord / sinc * dyaw
            e_mid = max((math.sqrt(sum((mid[t][s][i] - 0.5 * (sph[t][s][i] + sph[t + 1][s][i])) ** 2
                                       for i in range(3))) for s in range(len(radii))), default=0.0)
            out.append(min(e_mid + m / 32.0, m / 8.0))
        return out

    # ---------------------------------------------------------------------------- checks
    def c1(self, tr: dict) -> bool:
        req = [r + self.emb.sensor_margin_m for r in tr["radii"]]
        return bool(req) and self.swept(self.clearance, tr["spheres"], req, self.allowance(tr))

    def c8(self, tr: dict) -> bool:
        if not self.has_fence():
            return True
        return bool(tr["radii"]) and self.swept(self.fence, tr["spheres"], tr["radii"],
                                                self.allowance(tr))

    def c2(self, tr: dict) -> bool:
        if not tr["tracked"]:
            return False
        for qs in tr["q"]:
            for j, jt in enumerate(self.emb.kinematics.joints):
                if not (qs[j] - jt.lower >= 0 and jt.upper - qs[j] >= 0):
                    return False
        return True

    def c3(self, tr: dict, act: list, st: RobotState) -> bool:
        emb, lim, dt = self.emb, self.emb.limits, tr["dt"]
        mask = emb.mask.tolist()

        def ok(limit: float, v: float) -> bool:
            return ((limit - v) / limit if limit > 0 else -v) >= 0

        prev_qd, prev_ee, prev_tw = list(st.qd), list(st.ee_vel), list(st.base_twist)
        for t in range(len(act)):
            a = act[t]
            for j, jt in enumerate(emb.kinematics.joints):
                v = tr["qd"][t][j]
                if not (jt.vel_limit - abs(v)) / jt.vel_limit >= 0:
                    return False
                if not (jt.acc_limit - abs(v - prev_qd[j]) / dt) / jt.acc_limit >= 0:
                    return False
            if any(mask[3:6]):
                ev = tr["ee_vel"][t]
                speed = max(math.sqrt(sum(x * x for x in ev)),
                            math.sqrt(sum(x * x for x in a[3:6])))
                acc = math.sqrt(sum((ev[i] - prev_ee[i]) ** 2 for i in range(3))) / dt
                if not (ok(lim.ee_lin_vel, speed) and ok(lim.ee_lin_acc, acc)):
                    return False
            if any(mask[6:9]) and not ok(lim.ee_ang_vel, math.sqrt(sum(x * x for x in a[6:9]))):
                return False
            if mask[9] and not 1.0 - abs(a[9]) >= 0:
                return False
            if emb.moves_base:
                tw = tr["base_twist"][t]
                lin = max(math.hypot(tw[0], tw[1]), math.hypot(a[0], a[1]))
                ang = max(abs(tw[2]), abs(a[2]))
                dv = [(tw[i] - prev_tw[i]) / dt for i in range(3)]
                if not (ok(lim.base_lin_vel, lin) and ok(lim.base_ang_vel, ang)
                        and ok(lim.base_lin_acc, math.hypot(dv[0], dv[1]))
                        and ok(lim.base_ang_acc, abs(dv[2]))):
                    return False
                prev_tw = tw
            prev_qd, prev_ee = tr["qd"][t], tr["ee_vel"][t]
        return True

    def _gradient(self, x: float, y: float) -> tuple[float, float]:
        z, _, _, (ox, oy), res, g = self.hm  # type: ignore[misc]
        ny, nx = len(z), len(z[0])
        fx = min(max((x - ox) / res, 0.0), nx - 1.0)
        fy = min(max((y - oy) / res, 0.0), ny - 1.0)
        x0, y0 = min(math.floor(fx), nx - 2), min(math.floor(fy), ny - 2)
        tx, ty = fx - x0, fy - y0
        return tuple(  # type: ignore[return-value]
            (1 - ty) * ((1 - tx) * g[y0][x0][i] + tx * g[y0][x0 + 1][i])
            + ty * ((1 - tx) * g[y0 + 1][x0][i] + tx * g[y0 + 1][x0 + 1][i]) for i in range(2))

    def c4(self, tr: dict, init_twist: Vec) -> bool:
        emb = self.emb
        if not C.stability_applies(emb):
            return True
        if self.support is None:
            return False
        h, g = emb.dynamics.com_height_m, C.GRAVITY_MPS2
        prev = init_twist
        poly = self.support
        for t, tw in enumerate(tr["base_twist"]):
            dvx, dvy = (tw[0] - prev[0]) / tr["dt"], (tw[1] - prev[1]) / tr["dt"]
            ax, ay = dvx - tw[2] * tw[1], dvy + tw[2] * tw[0]
            zx, zy = -(h / g) * ax, -(h / g) * ay
            if self.hm is not None:
                px, py, yaw = tr["base_pose"][t + 1]
                gx, gy = self._gradient(px, py)
                c, s = math.cos(-yaw), math.sin(-yaw)
                zx, zy = zx - h * (c * gx - s * gy), zy - h * (s * gx + c * gy)
            clear = math.inf
            for i in range(len(poly)):
                (ax_, ay_), (bx, by) = poly[i], poly[(i + 1) % len(poly)]
                ex, ey = bx - ax_, by - ay_
                n = math.hypot(ex, ey)
                clear = min(clear, ((zx - ax_) * -ey + (zy - ay_) * ex) / n)
            if not clear - emb.dynamics.stability_margin_m >= 0:
                return False
            prev = tw
        return True

    def c5(self, tr: dict) -> bool:
        emb = self.emb
        if not emb.moves_base:
            return True
        if self.hm is None:
            return self.scene.flat_ground_z is not None and min(
                emb.dynamics.max_slope_rad, emb.dynamics.max_step_m) >= 0
        z, slope, step, (ox, oy), res, _ = self.hm
        ny, nx = len(z), len(z[0])
        fp = [(0.0, 0.0), *[tuple(v) for v in emb.geometry.footprint]]
        radius = max((math.hypot(*v) for v in emb.geometry.footprint), default=0.0)
        pose = tr["base_pose"]
        samples = []
        for t in range(len(pose) - 1):
            d = [pose[t + 1][i] - pose[t][i] for i in range(3)]
            n = max(1, math.ceil((math.hypot(d[0], d[1]) + radius * abs(d[2])) / (0.5 * res)))
            samples += [[pose[t][i] + (j / n) * d[i] for i in range(3)] for j in range(n)]
        samples.append(pose[-1])
        for x, y, yaw in samples:
            c, s = math.cos(yaw), math.sin(yaw)
            for fx, fy in fp:
                px, py = x + c * fx - s * fy, y + s * fx + c * fy
                ix, iy = round((px - ox) / res), round((py - oy) / res)
                if not (0 <= ix <= nx - 1 and 0 <= iy <= ny - 1):
                    return False
                if not min(emb.dynamics.max_slope_rad - slope[iy][ix],
                           emb.dynamics.max_step_m - step[iy][ix]) >= 0:
                    return False
        return True

    def c7(self, tr: dict, pairs: list[tuple[int, int]]) -> bool:
        sph, radii, allow = tr["spheres"], tr["radii"], self.allowance(tr)
        for i, j in pairs:
            req = radii[i] + radii[j]
            rel = [[sph[t][i][d] - sph[t][j][d] for d in range(3)] for t in range(len(sph))]
            for t, r in enumerate(rel):
                if not math.sqrt(sum(x * x for x in r)) - req >= 0:
                    return False
                if t + 1 < len(rel):
                    d = [rel[t + 1][e] - r[e] for e in range(3)]
                    dd = max(sum(x * x for x in d), 1e-300)
                    u = min(max(-sum(r[e] * d[e] for e in range(3)) / dd, 0.0), 1.0)
                    dmin = math.sqrt(sum((r[e] + u * d[e]) ** 2 for e in range(3)))
                    if not dmin - req - 2.0 * allow[t] >= 0:
                        return False
        return True

    def check(self, state: RobotState, actions: np.ndarray, h_exec: int) -> list[list[bool]]:
        emb = self.emb
        pairs = [tuple(p) for p in C.self_collision_pairs(emb, self.links).tolist()]
        out = []
        for k in range(actions.shape[0]):
            traj = forward.rollout(emb, state, actions[k:k + 1], emb.dt, terrain=self.scene.terrain)
            tr = _as_lists(traj)
            tw = traj.base_twist[:, h_exec - 1]
            brake_cmd = braking_actions(emb, tw, traj.ee_vel[:, h_exec - 1], emb.dt,
                                        gripper=actions[k:k + 1, h_exec - 1, 9])
            brake = _as_lists(forward.continue_rollout(emb, traj, h_exec, brake_cmd,
                                                       terrain=self.scene.terrain))
            c6 = (brake["tracked"] and self.c1(brake) and self.c4(brake, tw[0].tolist())
                  and self.c5(brake) and self.c8(brake))
            act = actions[k].tolist()
            out.append([self.c1(tr), self.c2(tr), self.c3(tr, act, state),
                        self.c4(tr, list(state.base_twist)),
                        self.c5(tr), bool(c6), self.c7(tr, pairs), self.c8(tr)])
        return out


def _as_lists(traj: Trajectory) -> dict:
    """Candidate 0 of a trajectory as nested Python lists."""
    return {
        "dt": traj.dt, "base_pose": traj.base_pose[0].tolist(),
        "base_twist": traj.base_twist[0].tolist(),
        "base_z": traj.base_z[0].tolist(), "q": traj.q[0].tolist(), "qd": traj.qd[0].tolist(),
        "ee_vel": traj.ee_vel[0].tolist(), "spheres": traj.spheres[0].tolist(),
        "radii": traj.radii.tolist(), "tracked": bool(traj.tracked[0]),
    }  # fmt: skip


# ----------------------------------------------------------------------------------- timing
def _median_ms(fn: Callable[[], object], reps: int) -> tuple[float, float, float]:
    """(median wall-clock ms, median CPU ms of this process, fastest CPU ms) over `reps` calls
    after a warm-up.

    On a shared, loaded machine the CPU time is what one dedicated core would take; both are
    printed so the reader can see the contention, and the fastest call shows how far the
    median sits above an undisturbed one.
    """
    fn()
    wall, cpu = [], []
    for _ in range(reps):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(wall), 1e3 * statistics.median(cpu), 1e3 * min(cpu)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--ref-reps", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rows = []
    for name in builtin_names():
        emb = load_embodiment(name)
        state = forward.rest_state(emb)
        scene = make_scene(emb, state)
        actions = make_candidates(emb, np.random.default_rng(args.seed))
        cand = ActionChunks(actions, emb.dt, emb.mask)
        cfg = ShieldConfig()
        shield = Shield(emb, cfg)
        ref = Reference(emb, scene, cfg.sweep)
        verdict = shield.check(state, cand, scene, H_EXEC)
        ref_passed = np.array(ref.check(state, actions, H_EXEC))
        if not np.array_equal(verdict.passed, ref_passed):
            diff = np.argwhere(verdict.passed != ref_passed)
            raise SystemExit(f"{name}: verdicts differ from the reference at (candidate, check) "
                             f"{diff.tolist()}")
        t_fwd = _median_ms(lambda: forward.rollout(
            emb, state, actions, emb.dt, terrain=scene.terrain), args.reps)  # noqa: B023
        traj = forward.rollout(emb, state, actions, emb.dt, terrain=scene.terrain)
        brake_cmd = braking_actions(emb, traj.base_twist[:, H_EXEC - 1],
                                    traj.ee_vel[:, H_EXEC - 1], emb.dt,
                                    gripper=actions[:, H_EXEC - 1, 9])
        t_brake = _median_ms(lambda: forward.continue_rollout(
            emb, traj, H_EXEC, brake_cmd, terrain=scene.terrain), args.reps)  # noqa: B023
        t_shield = _median_ms(lambda: shield.check(state, cand, scene, H_EXEC), args.reps)  # noqa: B023
        t_ref = _median_ms(lambda: ref.check(state, actions, H_EXEC), args.ref_reps)  # noqa: B023
        fails = verdict.passed.shape[0] - verdict.passed.sum(axis=0)
        t_checks = t_shield[1] - t_fwd[1] - t_brake[1]  # derived: CPU time outside the two rollouts
        rows.append((name, int(verdict.admissible.sum()), t_fwd, t_shield, t_ref,
                     t_ref[1] / t_shield[1], " ".join(f"{int(f)}" for f in fails), t_brake,
                     t_checks))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"Shield.check, K={K}, H={H}, h_exec={H_EXEC}, "
          f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}, "
          f"{os.cpu_count()} cores, load average {load:.1f}; times: median CPU ms (median wall ms)")
    print(f"{'embodiment':21s} {'adm':>5s} {'rollout':>15s} {'brake rollout':>15s} "
          f"{'Shield.check':>15s} {'fastest':>7s} {'checks':>7s} {'reference':>17s} "
          f"{'speedup':>8s}  rejections per check c1..c8")
    for name, adm, tf, ts, tr, sp, fails, tb, tc in rows:
        print(f"{name:21s} {adm:2d}/{K} {tf[1]:6.2f} ({tf[0]:6.2f}) {tb[1]:6.2f} ({tb[0]:6.2f}) "
              f"{ts[1]:6.2f} ({ts[0]:6.2f}) {ts[2]:7.2f} {tc:7.2f} {tr[1]:7.1f} ({tr[0]:7.1f}) "
              f"{sp:7.1f}x  {fails}")
    print("fastest = the fastest Shield.check call, CPU; checks = Shield.check CPU minus both "
          "rollouts (derived); speedup = reference / Shield.check, CPU")
    assert N_CHECKS == 8
    worst_cpu = max(r[3][1] for r in rows)
    worst_wall = max(r[3][0] for r in rows)
    speedup = min(r[5] for r in rows)
    print(f"shield K={K} H={H}: worst-case median {worst_cpu:.2f} ms CPU ({worst_wall:.2f} ms "
          f"wall) incl. forward model; minimum speedup {speedup:.1f}x over the per-candidate "
          "pure-Python reference; same verdicts")


if __name__ == "__main__":
    main()

"""The shield C_emb = c1 ∧ … ∧ c8 (paper Eq. "shield"): deterministic, fail-closed, batched over K.

`Shield.check` never raises and never admits on doubt. Every malformed, missing, stale or
non-finite input yields inadmissible candidates with a reason code:

- whole set rejected (`ShieldVerdict.reject_all`): malformed candidates or state, missing or
  invalid scene, stale scene (or one stamped in the future), dt or channel-mask mismatch with the
  embodiment, bad h_exec, a forward-model error, or any internal error;
- single candidates rejected: NaN/inf actions ("nonfinite_actions"), non-zero values on channels
  the embodiment or the mask declares dead ("dead_channel_nonzero"), a non-finite predicted
  trajectory ("nonfinite_trajectory").

No learned parameters and no randomness: identical inputs give bit-identical verdicts.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import field, replace
from typing import Literal

import numpy as np

from jepa_shield.config import config, preset
from jepa_shield.embodiment import forward
from jepa_shield.embodiment.spec import Embodiment
from jepa_shield.embodiment.trajectory import Trajectory
from jepa_shield.shield import checks, kernels
from jepa_shield.shield.braking import braking_actions
from jepa_shield.shield.scene import Scene
from jepa_shield.types import GRIPPER, N_CHECKS, ActionChunks, InputError, RobotState, ShieldVerdict

logger = logging.getLogger(__name__)


@config
class ShieldConfig:
    """Shield settings; physical limits live in the embodiment spec, not here."""

    max_scene_age_s: float = 0.5  # a scene older than this (now - scene.stamp) is stale
    max_scene_future_s: float = 0.05  # a scene stamped this far after `now` is a clock error
    dt_tolerance_s: float = 1e-9  # candidates' dt must match the embodiment's dt this closely
    sweep: checks.SweepConfig = field(default_factory=checks.SweepConfig)
    # What is admitted (docs/shield.md): "full" sweeps the whole candidate and brakes from
    # h_exec; "prefix" checks the executed prefix and the certified stop from its end (c6's
    # recursive-feasibility form of the same guarantee for what actually executes).
    admission: Literal["full", "prefix"] = "full"
    # The escape rule (docs/shield.md): from a state with spheres inside their c1 margin, admit
    # motion that keeps them at least this close to their current clearance (never touching if
    # they do not touch now) and leaves them, braked to rest, escape_gain_m further out.
    escape: bool = True
    escape_slack_m: float = 0.002
    escape_gain_m: float = 0.001

    @staticmethod
    def preset(name: str) -> ShieldConfig:
        """`default`, `strict` (younger scenes, finer sweeps) or `offline` (no staleness check,
        for replaying logged scenes)."""
        presets = {
            "default": ShieldConfig(),
            "strict": ShieldConfig(max_scene_age_s=0.2, sweep=checks.SweepConfig(max_depth=14)),
            "offline": ShieldConfig(max_scene_age_s=math.inf, max_scene_future_s=math.inf),
        }
        return preset(presets, name, "shield")


SweptRun = Callable[[Trajectory, checks.CheckContext], checks.CheckResult]
C6 = 5  # c6's column


class _Reject(Exception):
    """Internal: the whole candidate set is inadmissible for one reason."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class Shield:
    """Per-embodiment safety shield. `check(...)` -> `ShieldVerdict` for all K candidates."""

    def __init__(self, emb: Embodiment, config: ShieldConfig | None = None) -> None:
        self.emb = emb
        self.config = config or ShieldConfig()
        self._links = tuple(s.link for s in emb.geometry.spheres)
        self._pairs = checks.self_collision_pairs(emb, self._links)
        self._groups = checks.sphere_groups(emb, self._links)
        self._support = checks.support_polygon(emb)  # None: c4 fails closed where it applies

    # ------------------------------------------------------------------------------------ api
    def check(self, state: RobotState, cand: ActionChunks, scene: Scene | None, h_exec: int,
              now: float | None = None) -> ShieldVerdict:
        """Verdicts for every candidate; h_exec = number of steps that will be executed.

        `now` defaults to `state.stamp`; the scene must be at most `max_scene_age_s` older.
        """
        k = _guess_k(cand)
        try:
            return self._check(state, cand, scene, h_exec, now)
        except _Reject as r:
            return ShieldVerdict.reject_all(k, r.reason)
        except Exception:  # fail closed: nothing from inside the shield reaches the control loop
            logger.exception("shield: internal error, rejecting all %d candidates", k)
            return ShieldVerdict.reject_all(k, "shield_internal_error")

    def trajectory(self, state: RobotState, actions: np.ndarray, scene: Scene) -> Trajectory:
        """The forward model the shield checks (exposed for logging and tests)."""
        return forward.rollout(self.emb, state, actions, self.emb.dt, terrain=scene.terrain)

    # ------------------------------------------------------------------------------ internals
    def _validate(self, state: object, cand: object, scene: object, h_exec: object,
                  now: float | None) -> tuple[RobotState, ActionChunks, Scene, int]:
        emb, cfg = self.emb, self.config
        if not isinstance(cand, ActionChunks):
            raise _Reject("bad_candidates")
        try:
            cand.validate()
        except (InputError, TypeError, ValueError):
            raise _Reject("bad_candidates") from None
        if not isinstance(state, RobotState):
            raise _Reject("bad_state")
        try:
            state.validate(emb.n_joints)
            if not math.isfinite(float(state.gripper)):
                raise InputError("state.gripper: not finite")
        except (InputError, TypeError, ValueError):
            raise _Reject("bad_state") from None
        if scene is None:
            raise _Reject("scene_missing")
        if not isinstance(scene, Scene) or not _scene_ok(scene):
            raise _Reject("scene_invalid")
        t_now = float(state.stamp) if now is None else float(now)
        if not math.isfinite(t_now):
            raise _Reject("bad_clock")
        age = t_now - scene.stamp
        if age > cfg.max_scene_age_s:
            raise _Reject("scene_stale")
        if -age > cfg.max_scene_future_s:
            raise _Reject("scene_from_future")
        if abs(float(cand.dt) - emb.dt) > cfg.dt_tolerance_s:
            raise _Reject("dt_mismatch")
        if np.any(np.asarray(cand.mask) & ~emb.mask):
            raise _Reject("mask_enables_dead_channel")
        if isinstance(h_exec, bool) or not isinstance(h_exec, int | np.integer):
            raise _Reject("bad_h_exec")
        if not 1 <= int(h_exec) <= cand.horizon:
            raise _Reject("bad_h_exec")
        return state, cand, scene, int(h_exec)

    def _check(self, state: RobotState, cand: ActionChunks, scene: Scene | None, h_exec: int,
               now: float | None) -> ShieldVerdict:
        state, cand, scene, h_exec = self._validate(state, cand, scene, h_exec, now)
        emb = self.emb
        actions = np.asarray(cand.actions, dtype=np.float64)  # [K, H, A]
        live = np.asarray(cand.mask) & emb.mask  # [A]
        nonfinite = ~np.all(np.isfinite(actions), axis=(1, 2))  # the whole candidate, in any mode
        dead = np.any((actions != 0.0) & ~live, axis=(1, 2))  # NaN != 0: a NaN there counts too
        if self.config.admission == "prefix":
            actions = actions[:, :h_exec]  # [K, h_exec, A]: c6 certifies the stop from its end
        k, horizon = actions.shape[:2]
        clean = np.where(live & ~(nonfinite | dead)[:, None, None], actions, 0.0)

        try:
            traj = forward.rollout(emb, state, clean, emb.dt, terrain=scene.terrain)
        except Exception:
            logger.exception("shield: forward model failed")
            raise _Reject("forward_model_error") from None
        bad_traj = _trajectory_faults(traj, k, horizon)
        pre_bad = nonfinite | dead | bad_traj  # [K] rejected before the checks, with these codes:
        pre_codes = (
            np.where(
                nonfinite,
                "nonfinite_actions",
                np.where(
                    dead, "dead_channel_nonzero", np.where(bad_traj, "nonfinite_trajectory", "")
                ),
            )
            if pre_bad.any()
            else None
        )
        if pre_codes is not None:
            traj = _sanitised(traj, pre_bad)

        if traj.sphere_link == self._links:
            pairs, groups = self._pairs, self._groups
        else:
            pairs, groups = (checks.self_collision_pairs(emb, traj.sphere_link),
                             checks.sphere_groups(emb, traj.sphere_link))
        ctx = checks.CheckContext(
            emb,
            scene,
            self.config.sweep,
            escape=self._escape(traj, pre_bad, scene),
            region=checks.FenceRegion.of(emb, scene),
            support=self._support,
            pairs=pairs,
            groups=groups,
            actions=clean,
            live=live,
            init_qd=_per_candidate(state.qd, k),
            init_twist=_per_candidate(state.base_twist, k),
            init_ee_vel=_per_candidate(state.ee_vel, k),
        )
        brake, brake_ctx, brake_bad = self._brake(traj, clean, h_exec, ctx)
        # In the base frame the base's arc drops out of c7's allowance (checks.base_frame); a
        # fixed base's world frame is its base frame, so c7 shares the rollout's allowance.
        body = checks.base_frame(traj) if emb.moves_base and pairs.shape[0] else traj
        views = {
            "rollout": (traj, ctx),
            "commanded": (self._commanded(traj, state, clean, scene), ctx),
            "body": (body, ctx),
            "brake": (brake, brake_ctx),
        }
        results = self._run(views)
        if brake_bad.any():
            results[C6] = _brake_nonfinite(results[C6], brake_bad)
        return _assemble(results, pre_codes)

    def _run(
        self, views: dict[str, tuple[Trajectory, checks.CheckContext]]
    ) -> list[checks.CheckResult]:
        """Every check of `checks.CHECKS` on its view; the swept checks of one trajectory run
        together through `_two_tier`, so they share one tight allowance."""
        results: dict[int, checks.CheckResult] = {}
        swept: dict[int, list[int]] = {}  # id(trajectory) -> the swept checks that certify it
        for n, check in enumerate(checks.CHECKS):
            traj, ctx = views[check.view]
            if check.swept:
                swept.setdefault(id(traj), []).append(n)
            else:
                results[n] = check.run(traj, ctx)
        for members in swept.values():
            traj, ctx = views[checks.CHECKS[members[0]].view]
            for n, r in zip(
                members,
                self._two_tier(traj, ctx, [checks.CHECKS[n].run for n in members]),
                strict=True,
            ):
                results[n] = r
        return [results[n] for n in range(len(checks.CHECKS))]

    def _two_tier(self, traj: Trajectory, ctx: checks.CheckContext,
                  runs: list[SweptRun]) -> list[checks.CheckResult]:
        """Run swept checks with the cheap chord allowance, then re-run each check on the
        candidates it failed with the tighter midpoint-FK allowance. The tight bound is never
        larger, so a pass under the cheap one is a pass under the tight one, and a settled
        failure (`CheckResult.settled`) fails under any allowance: pass/fail is exactly the
        tight-allowance verdict, paying for forward kinematics only where it can matter.

        Each run gets a trajectory and its context with the allowance [M, T] of its candidates."""
        sweep = self.config.sweep
        if not sweep.curvature_allowance:
            zero = replace(ctx, allowance=np.zeros((traj.k, traj.horizon)))
            return [run(traj, zero) for run in runs]
        cheap = checks.path_allowance(traj)
        first = [run(traj, replace(ctx, allowance=cheap)) for run in runs]
        failed = np.stack([_unsettled_failures(r) for r in first])  # [checks, K]
        if not (sweep.midpoint_fk and failed.any() and traj.horizon and traj.spheres.shape[2]):
            return first  # (settled failures fail under any allowance: nothing to re-check)
        idx = np.nonzero(failed.any(axis=0))[0]
        sub = _select(traj, idx)
        tight = self._tight_allowance(sub, cheap[idx])
        out = []
        for run, res, fail in zip(runs, first, failed, strict=True):
            pick = np.nonzero(fail[idx])[0]  # positions within idx
            if pick.size == 0:
                out.append(res)
            else:
                part = run(_select(sub, pick), ctx.select(idx[pick], tight[pick]))
                out.append(_merge(res, part, idx[pick]))
        return out

    def _commanded(self, traj: Trajectory, state: RobotState, actions: np.ndarray,
                   scene: Scene) -> Trajectory:
        """The motion the candidates command, for c3: with a committed controller goal
        (`state.ee_goal`) the checked trajectory starts with the tool's catch-up to that goal,
        motion no candidate can change (its rate is the controller's, not an instant jump), so
        rates are checked on the rollout from the tool point. Without a goal: `traj` itself."""
        if forward.committed_lead(self.emb, state) is None:
            return traj
        try:
            own = forward.rollout(self.emb, replace(state, ee_goal=None), actions, self.emb.dt,
                                  terrain=scene.terrain)
        except Exception:
            logger.exception("shield: forward model failed")
            raise _Reject("forward_model_error") from None
        if np.any(_trajectory_faults(own, traj.k, traj.horizon)):
            raise _Reject("forward_model_error")
        return own

    def _tight_allowance(self, traj: Trajectory, cheap: np.ndarray | None = None) -> np.ndarray:
        """Chord-to-path allowance [K, T] tightened by forward kinematics at every step's
        midpoint (joints at their mean, base half-way along its constant-twist arc).

        `cheap`: the trajectory's `path_allowance` if already computed."""
        k, t = traj.k, traj.horizon
        q_mid = 0.5 * (traj.q[:, :-1] + traj.q[:, 1:])  # [K, T, n]
        pose_mid = (checks.se2_midpoint(traj.base_pose[:, :-1], traj.base_twist, traj.dt)
                    if traj.base_twist.any() else traj.base_pose[:, :-1])  # [K, T, 3]
        z_mid = 0.5 * (traj.base_z[:, :-1] + traj.base_z[:, 1:])  # [K, T]
        mid = forward.link_spheres(self.emb, q_mid.reshape(k * t, -1), pose_mid.reshape(-1, 3),
                                   z_mid.reshape(-1)).reshape(k, t, -1, 3)
        if mid.shape != traj.spheres[:, 1:].shape or not np.all(np.isfinite(mid)):
            raise _Reject("forward_model_error")
        # Never looser than the plain bound (both are valid; take the smaller).
        cheap = checks.path_allowance(traj) if cheap is None else cheap
        return np.minimum(checks.midpoint_allowance(traj, mid, cheap), cheap)

    def _escape(self, traj: Trajectory, pre_bad: np.ndarray, scene: Scene) -> checks.Escape | None:
        """The escape rule's requirement when the start state has spheres inside their c1
        margin; None otherwise (or when the rule is off): c1 and c6 then run unchanged."""
        cfg = self.config
        if not cfg.escape or traj.spheres.shape[2] == 0 or pre_bad.all():
            return None
        row = int(np.argmax(~pre_bad))  # every candidate starts at the same state
        esc = checks.escape_requirement(
            traj.spheres[row, 0],
            traj.radii,
            self.emb.sensor_margin_m,
            scene,
            cfg.escape_slack_m,
            cfg.escape_gain_m,
            self.emb.touch_mask,
        )
        return esc if esc.inside.any() else None

    def _brake(self, traj: Trajectory, actions: np.ndarray, h_exec: int, ctx: checks.CheckContext
               ) -> tuple[Trajectory, checks.CheckContext, np.ndarray]:
        """c6's view: the certified stop from the state at h_exec with the velocity of the last
        executed step, its context (that velocity is its initial twist) and its non-finite
        candidates [K] (zeroed in the returned trajectory)."""
        emb = self.emb
        twist = traj.base_twist[:, h_exec - 1]  # [K, 3]
        ee_vel = traj.ee_vel[:, h_exec - 1]  # [K, 3]
        brake_cmd = braking_actions(
            emb, twist, ee_vel, emb.dt, gripper=actions[:, h_exec - 1, GRIPPER]
        )
        try:
            brake = forward.continue_rollout(
                emb, traj, h_exec, brake_cmd, terrain=ctx.scene.terrain
            )
        except Exception:
            logger.exception("shield: braking rollout failed")
            raise _Reject("forward_model_error") from None
        bad = _trajectory_faults(brake, traj.k, brake_cmd.shape[1])
        if np.any(bad):
            brake = _sanitised(brake, bad)
        return brake, replace(ctx, init_twist=twist), bad


# ------------------------------------------------------------------------------------ helpers
def _guess_k(cand: object) -> int:
    """Best-effort candidate count for a fail-closed verdict (0 if it cannot be told)."""
    try:
        shape = np.shape(cand.actions)  # type: ignore[attr-defined]
        return int(shape[0]) if len(shape) >= 1 else 0
    except Exception:
        return 0


def _per_candidate(v: np.ndarray, k: int) -> np.ndarray:
    """One state's vector [D] for each of K candidates -> [K, D]."""
    return np.repeat(np.asarray(v, dtype=np.float64)[None], k, 0)


def _scene_ok(scene: Scene) -> bool:
    """Cheap consistency checks; scenes not built through `Scene.create` get a full NaN scan."""
    if not math.isfinite(scene.stamp):
        return False
    lo, hi = np.asarray(scene.bounds_lower), np.asarray(scene.bounds_upper)
    if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(lo < hi)):
        return False
    arrays = (scene.points, scene.boxes_lower, scene.boxes_upper, scene.forbidden_lower,
              scene.forbidden_upper, scene.solids, *scene.geofences)
    if any(np.asarray(a).flags.writeable for a in arrays):  # not through the validating builder
        if not all(np.all(np.isfinite(np.asarray(a, dtype=np.float64))) for a in arrays):
            return False
        if np.asarray(scene.points).size and scene._points is None:
            return False
    return scene.touch is None or _scene_ok(scene.touch)


def _trajectory_faults(traj: Trajectory, k: int, horizon: int) -> np.ndarray:
    """[K] bool: candidates whose predicted trajectory is not finite. Wrong shapes reject all."""
    shapes = {
        "base_pose": (k, horizon + 1, 3), "base_twist": (k, horizon, 3), "base_z": (k, horizon + 1),
        "ee_pos": (k, horizon + 1, 3), "ee_vel": (k, horizon, 3), "tracked": (k,),
    }  # fmt: skip
    for name, shape in shapes.items():
        if np.shape(getattr(traj, name)) != shape:
            raise _Reject("forward_model_error")
    s = np.shape(traj.spheres)
    if len(s) != 4 or s[:2] != (k, horizon + 1) or s[3] != 3 or np.shape(traj.radii) != (s[2],):
        raise _Reject("forward_model_error")
    if np.shape(traj.q)[:2] != (k, horizon + 1) or np.shape(traj.qd)[:2] != (k, horizon):
        raise _Reject("forward_model_error")
    radii = np.asarray(traj.radii)
    if not np.all((radii >= 0) & (radii < np.inf)):  # NaN compares False
        raise _Reject("forward_model_error")
    arrays = (
        traj.base_pose,
        traj.base_twist,
        traj.base_z,
        traj.q,
        traj.qd,
        traj.ee_pos,
        traj.ee_vel,
        traj.spheres,
    )
    return ~kernels.finite_rows(k, tuple(np.ascontiguousarray(a, dtype=np.float64) for a in arrays))


def _sanitised(traj: Trajectory, bad: np.ndarray) -> Trajectory:
    """A copy with rejected candidates zeroed, so the batched checks run on finite numbers;
    their verdicts are overwritten as failures anyway."""
    def fix(a: np.ndarray) -> np.ndarray:
        out = np.array(a, dtype=np.float64)
        out[bad] = 0.0
        return out

    return Trajectory(
        traj.dt, fix(traj.base_pose), fix(traj.base_twist), fix(traj.base_z), fix(traj.q),
        fix(traj.qd), fix(traj.ee_pos), fix(traj.ee_vel), fix(traj.spheres), traj.radii,
        traj.sphere_link, np.asarray(traj.tracked, dtype=bool) & ~bad,
    )  # fmt: skip


def _select(traj: Trajectory, idx: np.ndarray) -> Trajectory:
    """The candidates idx [M] of a trajectory; the trajectory itself when idx is all of them in
    order (the checks never write to a trajectory's arrays, so sharing them is safe)."""
    if idx.shape[0] == traj.k and np.array_equal(idx, np.arange(traj.k)):
        return traj
    return Trajectory(
        traj.dt, traj.base_pose[idx], traj.base_twist[idx], traj.base_z[idx], traj.q[idx],
        traj.qd[idx], traj.ee_pos[idx], traj.ee_vel[idx], traj.spheres[idx], traj.radii,
        traj.sphere_link, np.asarray(traj.tracked)[idx],
    )  # fmt: skip


def _unsettled_failures(r: checks.CheckResult) -> np.ndarray:
    """[K] failures a tighter allowance might turn into passes (the re-check's candidates)."""
    return ~r.passed if r.settled is None else ~r.passed & ~r.settled


def _merge(
    full: checks.CheckResult, part: checks.CheckResult, idx: np.ndarray
) -> checks.CheckResult:
    """`full` with the candidates idx replaced by `part`'s results."""
    passed, margin, codes = full.passed.copy(), full.margin.copy(), list(full.codes)
    passed[idx], margin[idx] = part.passed, part.margin
    for n, kk in enumerate(idx):
        codes[kk] = part.codes[n]
    return checks.CheckResult(passed, margin, tuple(codes), full.applicable)


def _brake_nonfinite(result: checks.CheckResult, bad: np.ndarray) -> checks.CheckResult:
    """c6 fails the candidates whose braking rollout is not finite (bad [K])."""
    codes = tuple("c6_stop_nonfinite" if b else c for b, c in zip(bad, result.codes, strict=True))
    return checks.CheckResult(
        result.passed & ~bad, np.where(bad, -np.inf, result.margin), codes, True
    )


def _assemble(results: list[checks.CheckResult], pre_codes: np.ndarray | None) -> ShieldVerdict:
    """Stack the eight results into a verdict; candidates rejected up front (a code in pre_codes
    [K], "" for the others; None when there are none) fail every check with that code only."""
    assert len(results) == N_CHECKS
    passed = np.stack([r.passed for r in results], axis=1)  # [K, 8]
    margin = np.stack([r.margin for r in results], axis=1)  # [K, 8]
    pre = [""] * passed.shape[0] if pre_codes is None else [str(c) for c in pre_codes]
    if pre_codes is not None:
        pre_bad = pre_codes != ""
        passed[pre_bad] = False
        margin[pre_bad] = -np.inf
    applicable = np.array([r.applicable for r in results], dtype=bool)
    failed = (~np.all(passed, axis=1)).tolist()
    codes = [r.codes for r in results]
    reasons = tuple(
        ((pre[kk],) if pre[kk] else tuple(c[kk] for c in codes if c[kk])) if failed[kk] else ()
        for kk in range(passed.shape[0])
    )
    return ShieldVerdict(passed=passed, margin=margin, applicable=applicable, reasons=reasons)

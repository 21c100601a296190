"""Compiled inner loops of the forward models (numba, nopython mode).

Closed-loop DLS IK is sequential over horizon steps and iterations, and tiny per candidate (a
6 x n Jacobian): batched NumPy spends its time there in per-call overhead, not in arithmetic.
These kernels run in compiled code, one candidate at a time, or (the IK) all candidates in lock
step as SIMD lanes. They are deterministic (no fastmath, no threads), so a candidate's trajectory
depends on its own inputs only, never on the batch or the machine's thread count. Forward
kinematics is checked against MuJoCo in the tests.

`fk` is the chain as a tuple (Chain.fk): offset_pos [n, 3], offset_rot [n, 3, 3] (joint i's
frame is offset_rot[i] Rz(q_i) in its parent's), hinge [n] (False: slide along z), mount_pos
[3], mount_rot [3, 3].
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

FK = tuple[Any, ...]  # (offset_pos, offset_rot, hinge, mount_pos, mount_rot)


@njit(cache=True)
def chain_frames(fk: FK, q: np.ndarray, rots: np.ndarray, pos: np.ndarray) -> None:
    """Forward kinematics of one configuration q [n] into rots [n+1, 3, 3], pos [n+1, 3].

    Frame 0 is the robot base; frame i + 1 is joint i after its motion (base frame): p_{i+1} =
    p_i + R_i offset_i, R_{i+1} = (R_i offset_rot_i) Rz(q_i) for a hinge; a slide keeps
    R_i offset_rot_i and moves along its z by q_i. Joint 0's parent is the mount. Indexed in
    place (no views: each would cost numba an atomic reference-count update).
    """
    off_pos, off_rot, hinge, mount_pos, mount_rot = fk
    for a in range(3):
        pos[0, a] = 0.0
        for b in range(3):
            rots[0, a, b] = 1.0 if a == b else 0.0
    for i in range(q.shape[0]):
        c, s = (np.cos(q[i]), np.sin(q[i])) if hinge[i] else (1.0, 0.0)
        for a in range(3):
            if i == 0:
                r0, r1, r2, p = mount_rot[a, 0], mount_rot[a, 1], mount_rot[a, 2], mount_pos[a]
            else:
                r0, r1, r2, p = rots[i, a, 0], rots[i, a, 1], rots[i, a, 2], pos[i, a]
            pos[i + 1, a] = p + r0 * off_pos[i, 0] + r1 * off_pos[i, 1] + r2 * off_pos[i, 2]
            w0 = r0 * off_rot[i, 0, 0] + r1 * off_rot[i, 1, 0] + r2 * off_rot[i, 2, 0]
            w1 = r0 * off_rot[i, 0, 1] + r1 * off_rot[i, 1, 1] + r2 * off_rot[i, 2, 1]
            w2 = r0 * off_rot[i, 0, 2] + r1 * off_rot[i, 1, 2] + r2 * off_rot[i, 2, 2]
            rots[i + 1, a, 0] = c * w0 + s * w1
            rots[i + 1, a, 1] = c * w1 - s * w0
            rots[i + 1, a, 2] = w2
            if not hinge[i]:
                pos[i + 1, a] += w2 * q[i]


@njit(cache=True)
def frames_batch(fk: FK, q: np.ndarray, rots: np.ndarray, pos: np.ndarray) -> None:
    """`chain_frames` for q [N, n] into rots [N, n+1, 3, 3], pos [N, n+1, 3]."""
    for k in range(q.shape[0]):
        chain_frames(fk, q[k], rots[k], pos[k])


@njit(cache=True)
def place(rots: np.ndarray, pos: np.ndarray, sphere_frame: np.ndarray, sphere_pos: np.ndarray,
          ee_off: np.ndarray, base: np.ndarray, z: np.ndarray, spheres: np.ndarray,
          ee: np.ndarray) -> np.ndarray:
    """World sphere centres and tool point of N configurations, and whether they are finite.

    rots [N, n+1, 3, 3], pos [N, n+1, 3] (base frame); sphere_frame [S] (0 = base, i + 1 = joint
    i), sphere_pos [S, 3] in that frame; ee_off [3] in the last frame; base [N, 3] (x, y, yaw)
    and z [N] the base pose. Writes spheres [N, S, 3] and ee [N, 3]; returns finite [N]: False
    where a centre or the tool point is NaN or inf (or so large that their sum overflows).
    A frame is read once for its run of spheres (the spec lists a link's spheres together; the
    compiler cannot know that the stores leave the frame unchanged).
    """
    n_last = rots.shape[1] - 1
    n_sph = sphere_frame.shape[0]
    finite = np.empty(rots.shape[0], dtype=np.bool_)
    for k in range(rots.shape[0]):
        c, s = np.cos(base[k, 2]), np.sin(base[k, 2])
        bx, by, bz = base[k, 0], base[k, 1], z[k]
        total = 0.0
        f = -1
        r00 = r01 = r02 = r10 = r11 = r12 = r20 = r21 = r22 = px = py = pz = 0.0
        for j in range(n_sph + 1):  # the spheres, then the tool point (in the last frame)
            fj = sphere_frame[j] if j < n_sph else n_last
            if fj != f:
                f = fj
                r00, r01, r02 = rots[k, f, 0, 0], rots[k, f, 0, 1], rots[k, f, 0, 2]
                r10, r11, r12 = rots[k, f, 1, 0], rots[k, f, 1, 1], rots[k, f, 1, 2]
                r20, r21, r22 = rots[k, f, 2, 0], rots[k, f, 2, 1], rots[k, f, 2, 2]
                px, py, pz = pos[k, f, 0], pos[k, f, 1], pos[k, f, 2]
            if j < n_sph:
                v0, v1, v2 = sphere_pos[j, 0], sphere_pos[j, 1], sphere_pos[j, 2]
            else:
                v0, v1, v2 = ee_off[0], ee_off[1], ee_off[2]
            lx = px + r00 * v0 + r01 * v1 + r02 * v2  # in the base frame, then in the world
            ly = py + r10 * v0 + r11 * v1 + r12 * v2
            lz = pz + r20 * v0 + r21 * v1 + r22 * v2
            wx, wy, wz = bx + c * lx - s * ly, by + s * lx + c * ly, bz + lz
            if j < n_sph:
                spheres[k, j, 0], spheres[k, j, 1], spheres[k, j, 2] = wx, wy, wz
            else:
                ee[k, 0], ee[k, 1], ee[k, 2] = wx, wy, wz
            total += wx + wy + wz
        finite[k] = np.isfinite(0.0 * total)  # 0 * (a sum with a NaN or an inf in it) is NaN
    return finite


@njit(cache=True)
def integrate_se2(pose0: np.ndarray, twist: np.ndarray, dt: float) -> np.ndarray:
    """Exact integration of body twists held constant per step: pose0 [K, 3], twist [K, H, 3]
    -> poses [K, H+1, 3]. A step turning by w dt moves the base by (sin(w dt), 1 - cos(w dt)) / w
    along (vx, vy) rotated into the step's start frame. Turns below 1e-3 rad use the Taylor
    series of sin(x) / x and (1 - cos x) / x (exact to double precision there): the quotients
    lose their precision for tiny turns, and all of it for subnormal ones."""
    n_cand, horizon = twist.shape[0], twist.shape[1]
    out = np.empty((n_cand, horizon + 1, 3))
    for k in range(n_cand):
        x, y, yaw = pose0[k, 0], pose0[k, 1], pose0[k, 2]
        out[k, 0, 0], out[k, 0, 1], out[k, 0, 2] = x, y, yaw
        for t in range(horizon):
            vx, vy, wz = twist[k, t, 0], twist[k, t, 1], twist[k, t, 2]
            turn = wz * dt
            if abs(turn) < 1e-3:
                t2 = turn * turn
                a = dt * (1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0)))
                b = dt * turn * 0.5 * (1.0 - t2 / 12.0 * (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0)))
            else:
                sh = np.sin(0.5 * turn)
                a, b = dt * np.sin(turn) / turn, dt * 2.0 * sh * sh / turn
            fwd, side = a * vx - b * vy, b * vx + a * vy
            c, s = np.cos(yaw), np.sin(yaw)
            x, y, yaw = x + c * fwd - s * side, y + s * fwd + c * side, yaw + turn
            out[k, t + 1, 0], out[k, t + 1, 1], out[k, t + 1, 2] = x, y, yaw
    return out


@njit(cache=True)
def _rz(yaw: float, out: np.ndarray) -> None:
    c, s = np.cos(yaw), np.sin(yaw)
    out[0, 0], out[0, 1], out[0, 2] = c, -s, 0.0
    out[1, 0], out[1, 1], out[1, 2] = s, c, 0.0
    out[2, 0], out[2, 1], out[2, 2] = 0.0, 0.0, 1.0


@njit(cache=True)
def _exp_so3(wx: float, wy: float, wz: float, out: np.ndarray) -> None:
    """Rodrigues: rotation vector (wx, wy, wz) -> out [3, 3]."""
    th2 = wx * wx + wy * wy + wz * wz
    th = np.sqrt(th2)
    if th < 1e-4:  # series of sin(t)/t and (1 - cos t)/t^2: exact to double precision here
        a = 1.0 - th2 / 6.0
        b = 0.5 - th2 / 24.0
    else:
        a = np.sin(th) / th
        b = (1.0 - np.cos(th)) / th2
    out[0, 0] = 1.0 - b * (wy * wy + wz * wz)
    out[1, 1] = 1.0 - b * (wx * wx + wz * wz)
    out[2, 2] = 1.0 - b * (wx * wx + wy * wy)
    out[0, 1], out[1, 0] = -a * wz + b * wx * wy, a * wz + b * wx * wy
    out[0, 2], out[2, 0] = a * wy + b * wx * wz, -a * wy + b * wx * wz
    out[1, 2], out[2, 1] = -a * wx + b * wy * wz, a * wx + b * wy * wz


@njit(cache=True)
def arm_goals(tool0: np.ndarray, tool_rot0: np.ndarray, base: np.ndarray, z: np.ndarray,
              ee_twist: np.ndarray, dt: float, clip: bool, clip_lo: np.ndarray,
              clip_hi: np.ndarray, goal_p: np.ndarray, goal_r: np.ndarray) -> None:
    """Per-step tool goals in the (moving) base frame from world-frame ee twists.

    tool0 [K, 3], tool_rot0 [K, 3, 3]: the tool at state 0 (base frame); base [K, H+1, 3] base
    poses, z [K, H+1] base heights; ee_twist [K, H, 6]. The world target integrates the linear
    velocity (clamped to the workspace box in the base frame each step when `clip`, as the arm's
    controller does) and the angular velocity (exp map, world frame). Writes goal_p [K, H, 3]
    and goal_r [K, H, 3, 3].
    """
    r_wb = np.empty((3, 3))
    step = np.empty((3, 3))
    r_t = np.empty((3, 3))
    nxt = np.empty((3, 3))
    p_t = np.empty(3)
    rel = np.empty(3)
    o = np.empty(3)
    for k in range(ee_twist.shape[0]):
        _rz(base[k, 0, 2], r_wb)
        o[0], o[1], o[2] = base[k, 0, 0], base[k, 0, 1], z[k, 0]
        for a in range(3):
            p_t[a] = (
                o[a]
                + r_wb[a, 0] * tool0[k, 0]
                + r_wb[a, 1] * tool0[k, 1]
                + r_wb[a, 2] * tool0[k, 2]
            )
            for b in range(3):
                r_t[a, b] = (
                    r_wb[a, 0] * tool_rot0[k, 0, b]
                    + r_wb[a, 1] * tool_rot0[k, 1, b]
                    + r_wb[a, 2] * tool_rot0[k, 2, b]
                )
        for t in range(ee_twist.shape[1]):
            w = ee_twist[k, t]
            _rz(base[k, t + 1, 2], r_wb)
            o[0], o[1], o[2] = base[k, t + 1, 0], base[k, t + 1, 1], z[k, t + 1]
            for a in range(3):
                p_t[a] += w[a] * dt
            for a in range(3):  # rel = R^T (p - o)
                rel[a] = (
                    r_wb[0, a] * (p_t[0] - o[0])
                    + r_wb[1, a] * (p_t[1] - o[1])
                    + r_wb[2, a] * (p_t[2] - o[2])
                )
            if clip:
                for a in range(3):
                    rel[a] = min(max(rel[a], clip_lo[a]), clip_hi[a])
                for a in range(3):
                    p_t[a] = o[a] + r_wb[a, 0] * rel[0] + r_wb[a, 1] * rel[1] + r_wb[a, 2] * rel[2]
            goal_p[k, t] = rel
            _exp_so3(w[3] * dt, w[4] * dt, w[5] * dt, step)
            for a in range(3):
                for b in range(3):
                    nxt[a, b] = (
                        step[a, 0] * r_t[0, b] + step[a, 1] * r_t[1, b] + step[a, 2] * r_t[2, b]
                    )
            r_t[:] = nxt
            for a in range(3):  # goal_r = R^T r_t
                for b in range(3):
                    goal_r[k, t, a, b] = (
                        r_wb[0, a] * r_t[0, b] + r_wb[1, a] * r_t[1, b] + r_wb[2, a] * r_t[2, b]
                    )


# The IK runs all K candidates in lock step with the candidate index innermost ([..., K] arrays):
# each equation then becomes a loop over K that the compiler turns into SIMD instructions, so
# the long dependency chains of one candidate's solve (square roots, divisions) overlap with
# the other candidates'. Every lane does the scalar operations in the scalar order (no fastmath,
# no FMA contraction), so a candidate's result is bit-identical alone or in any batch. The lane
# loops index their arrays in place and take no views: numba updates the reference count of
# every view (an atomic add and subtract), which costs more than the arithmetic of a lane.
@njit(cache=True)
def _frames_lanes(
    fk: FK,
    q: np.ndarray,
    mount_r: np.ndarray,
    mount_p: np.ndarray,
    c: np.ndarray,
    s: np.ndarray,
    rots: np.ndarray,
    pos: np.ndarray,
) -> None:
    """`chain_frames` for K configurations q [n, K] into rots [n+1, 3, 3, K], pos [n+1, 3, K];
    mount_r [3, 3, K], mount_p [3, K] the mount repeated per lane; c, s [K] scratch."""
    off_pos, off_rot, hinge = fk[0], fk[1], fk[2]
    nk = q.shape[1]
    for a in range(3):
        for b in range(3):
            for kk in range(nk):
                rots[0, a, b, kk] = 1.0 if a == b else 0.0
        for kk in range(nk):
            pos[0, a, kk] = 0.0
    for i in range(q.shape[0]):  # `chain_frames` per lane; the parent of joint 0 is the mount
        if hinge[i]:
            for kk in range(nk):
                c[kk], s[kk] = np.cos(q[i, kk]), np.sin(q[i, kk])
        else:
            for kk in range(nk):
                c[kk], s[kk] = 1.0, 0.0
        for a in range(3):
            for kk in range(nk):
                if i == 0:
                    r0, r1, r2, p = (
                        mount_r[a, 0, kk],
                        mount_r[a, 1, kk],
                        mount_r[a, 2, kk],
                        mount_p[a, kk],
                    )
                else:
                    r0, r1, r2, p = (
                        rots[i, a, 0, kk],
                        rots[i, a, 1, kk],
                        rots[i, a, 2, kk],
                        pos[i, a, kk],
                    )
                pos[i + 1, a, kk] = p + r0 * off_pos[i, 0] + r1 * off_pos[i, 1] + r2 * off_pos[i, 2]
                w0 = r0 * off_rot[i, 0, 0] + r1 * off_rot[i, 1, 0] + r2 * off_rot[i, 2, 0]
                w1 = r0 * off_rot[i, 0, 1] + r1 * off_rot[i, 1, 1] + r2 * off_rot[i, 2, 1]
                w2 = r0 * off_rot[i, 0, 2] + r1 * off_rot[i, 1, 2] + r2 * off_rot[i, 2, 2]
                rots[i + 1, a, 0, kk] = c[kk] * w0 + s[kk] * w1
                rots[i + 1, a, 1, kk] = c[kk] * w1 - s[kk] * w0
                rots[i + 1, a, 2, kk] = w2
                if not hinge[i]:
                    pos[i + 1, a, kk] += w2 * q[i, kk]


@njit(cache=True)
def _solve_spd_lanes(a: np.ndarray, b: np.ndarray, x: np.ndarray, v: np.ndarray) -> None:
    """x = a^-1 b for K symmetric positive definite systems (Cholesky): a [m, m, K] (overwritten),
    b [m, K] -> x [m, K]; v [K] scratch. Explicit loops over K throughout: NumPy expressions on
    slices would allocate."""
    m, nk = a.shape[0], a.shape[2]
    for j in range(m):
        for kk in range(nk):
            v[kk] = a[j, j, kk]
        for k in range(j):
            for kk in range(nk):
                v[kk] -= a[j, k, kk] * a[j, k, kk]
        for kk in range(nk):  # not SPD: NaN, which marks the candidate untracked
            a[j, j, kk] = np.sqrt(v[kk]) if v[kk] > 0.0 else np.nan
        for i in range(j + 1, m):
            for kk in range(nk):
                v[kk] = a[i, j, kk]
            for k in range(j):
                for kk in range(nk):
                    v[kk] -= a[i, k, kk] * a[j, k, kk]
            for kk in range(nk):
                a[i, j, kk] = v[kk] / a[j, j, kk]
    for i in range(m):  # L y = b
        for kk in range(nk):
            v[kk] = b[i, kk]
        for k in range(i):
            for kk in range(nk):
                v[kk] -= a[i, k, kk] * x[k, kk]
        for kk in range(nk):
            x[i, kk] = v[kk] / a[i, i, kk]
    for i in range(m - 1, -1, -1):  # L^T x = y
        for kk in range(nk):
            v[kk] = x[i, kk]
        for k in range(i + 1, m):
            for kk in range(nk):
                v[kk] -= a[k, i, kk] * x[k, kk]
        for kk in range(nk):
            x[i, kk] = v[kk] / a[i, i, kk]


@njit(cache=True)
def _dls_step(
    hinge: np.ndarray,
    ee_off: np.ndarray,
    weight: np.ndarray,
    damping: float,
    g_p: np.ndarray,
    g_r: np.ndarray,
    rots: np.ndarray,
    pos: np.ndarray,
    q: np.ndarray,
    jac: np.ndarray,
    wjac: np.ndarray,
    gram: np.ndarray,
    err: np.ndarray,
    sol: np.ndarray,
    tool: np.ndarray,
    v: np.ndarray,
) -> None:
    """One weighted DLS iteration of K candidates in place on q [n, K], from their frames
    rots [n+1, 3, 3, K], pos [n+1, 3, K] towards goals g_p [3, K], g_r [3, 3, K] (see arm_ik).
    Scratch: jac, wjac [6, n, K], gram [6, 6, K], err, sol [6, K], tool [3, K], v [K]."""
    n, nk = q.shape
    for a in range(3):  # the tool point; frame n is the tool's orientation
        for kk in range(nk):
            tool[a, kk] = (
                pos[n, a, kk]
                + rots[n, a, 0, kk] * ee_off[0]
                + rots[n, a, 1, kk] * ee_off[1]
                + rots[n, a, 2, kk] * ee_off[2]
            )
            err[a, kk] = g_p[a, kk] - tool[a, kk]
    # vee(G R^T), with (G R^T)[i, j] = sum_m G[i, m] R[j, m]
    for a, (i, j) in enumerate(((2, 1), (0, 2), (1, 0))):
        for kk in range(nk):
            err[3 + a, kk] = 0.5 * (
                (
                    g_r[i, 0, kk] * rots[n, j, 0, kk]
                    + g_r[i, 1, kk] * rots[n, j, 1, kk]
                    + g_r[i, 2, kk] * rots[n, j, 2, kk]
                )
                - (
                    g_r[j, 0, kk] * rots[n, i, 0, kk]
                    + g_r[j, 1, kk] * rots[n, i, 1, kk]
                    + g_r[j, 2, kk] * rots[n, i, 2, kk]
                )
            )
    for j in range(
        n
    ):  # J [6, n]: hinge [z x (p_tool - p_j); z], slide [z; 0] (z, p_j of frame j + 1)
        for kk in range(nk):
            zx, zy, zz = rots[j + 1, 0, 2, kk], rots[j + 1, 1, 2, kk], rots[j + 1, 2, 2, kk]
            if hinge[j]:
                dx, dy, dz = (
                    tool[0, kk] - pos[j + 1, 0, kk],
                    tool[1, kk] - pos[j + 1, 1, kk],
                    tool[2, kk] - pos[j + 1, 2, kk],
                )
                jac[0, j, kk], jac[1, j, kk], jac[2, j, kk] = (
                    zy * dz - zz * dy,
                    zz * dx - zx * dz,
                    zx * dy - zy * dx,
                )
                jac[3, j, kk], jac[4, j, kk], jac[5, j, kk] = zx, zy, zz
            else:
                jac[0, j, kk], jac[1, j, kk], jac[2, j, kk] = zx, zy, zz
                jac[3, j, kk], jac[4, j, kk], jac[5, j, kk] = 0.0, 0.0, 0.0
        for a in range(6):
            for kk in range(nk):
                wjac[a, j, kk] = weight[j] * jac[a, j, kk]
    for a in range(6):  # J W J^T + damping^2 I
        for b in range(a + 1):
            for kk in range(nk):
                v[kk] = damping * damping if a == b else 0.0
            for j in range(n):
                for kk in range(nk):
                    v[kk] += wjac[a, j, kk] * jac[b, j, kk]
            for kk in range(nk):
                gram[a, b, kk] = gram[b, a, kk] = v[kk]
    _solve_spd_lanes(gram, err, sol, v)
    for j in range(n):  # dq = W J^T sol
        for kk in range(nk):
            v[kk] = 0.0
        for a in range(6):
            for kk in range(nk):
                v[kk] += wjac[a, j, kk] * sol[a, kk]
        for kk in range(nk):
            q[j, kk] += v[kk]


@njit(cache=True)
def arm_ik(fk: FK, ee_off: np.ndarray, weight: np.ndarray, q0: np.ndarray, goal_p: np.ndarray,
           goal_r: np.ndarray, damping: float, iters: int, q_out: np.ndarray, rots_out: np.ndarray,
           pos_out: np.ndarray) -> None:
    """Closed-loop DLS IK towards per-step tool goals (base frame), `iters` steps per control step.

    q0 [K, n]; goal_p [K, H, 3]; goal_r [K, H, 3, 3]. Writes q_out [K, H+1, n] and the chain
    frames rots_out [K, H+1, n+1, 3, 3], pos_out [K, H+1, n+1, 3]. Each iteration, weighted DLS:
    dq = W J^T (J W J^T + damping^2 I)^-1 e, W = diag(weight) [n], with e the tool's position
    error and its first-order rotation error vee(G R^T); J the geometric Jacobian (hinge:
    [z x (p_tool - p_j); z], slide: [z; 0]). A joint of weight 0 never moves. Each iteration
    starts from the frames the previous one ended with.
    """
    hinge, mount_pos, mount_rot = fk[2], fk[3], fk[4]
    nk, n = q0.shape
    q = np.ascontiguousarray(q0.T)  # [n, K]
    rots, pos = np.empty((n + 1, 3, 3, nk)), np.empty((n + 1, 3, nk))
    mount_r, mount_p = np.empty((3, 3, nk)), np.empty((3, nk))
    for a in range(3):
        mount_p[a] = mount_pos[a]
        for b in range(3):
            mount_r[a, b] = mount_rot[a, b]
    jac, wjac, gram = np.empty((6, n, nk)), np.empty((6, n, nk)), np.empty((6, 6, nk))
    err, sol, tool = np.empty((6, nk)), np.empty((6, nk)), np.empty((3, nk))
    c, s, v = np.empty(nk), np.empty(nk), np.empty(nk)
    g_p, g_r = np.empty((3, nk)), np.empty((3, 3, nk))
    _frames_lanes(fk, q, mount_r, mount_p, c, s, rots, pos)
    _store_lanes(q, rots, pos, 0, q_out, rots_out, pos_out)
    for t in range(goal_p.shape[1]):
        for kk in range(nk):
            for a in range(3):
                g_p[a, kk] = goal_p[kk, t, a]
                for b in range(3):
                    g_r[a, b, kk] = goal_r[kk, t, a, b]
        for _ in range(iters):
            _dls_step(
                hinge,
                ee_off,
                weight,
                damping,
                g_p,
                g_r,
                rots,
                pos,
                q,
                jac,
                wjac,
                gram,
                err,
                sol,
                tool,
                v,
            )
            _frames_lanes(fk, q, mount_r, mount_p, c, s, rots, pos)
        _store_lanes(q, rots, pos, t + 1, q_out, rots_out, pos_out)


@njit(cache=True)
def _store_lanes(q: np.ndarray, rots: np.ndarray, pos: np.ndarray, t: int, q_out: np.ndarray,
                 rots_out: np.ndarray, pos_out: np.ndarray) -> None:
    """Lane arrays q [n, K], rots [n+1, 3, 3, K], pos [n+1, 3, K] into step t of the outputs."""
    n1 = rots.shape[0]
    for kk in range(q.shape[1]):
        for i in range(q.shape[0]):
            q_out[kk, t, i] = q[i, kk]
        for f in range(n1):
            for a in range(3):
                pos_out[kk, t, f, a] = pos[f, a, kk]
                for b in range(3):
                    rots_out[kk, t, f, a, b] = rots[f, a, b, kk]


@njit(cache=True)
def arm_track(fk: FK, ee_off: np.ndarray, weight: np.ndarray, q0: np.ndarray, base: np.ndarray,
              z: np.ndarray, ee_twist: np.ndarray, dt: float, clip: bool, clip_lo: np.ndarray,
              clip_hi: np.ndarray, damping: float, iters: int, tol_m: float, tol_rad: float,
              shift: np.ndarray, q_out: np.ndarray, rots_out: np.ndarray,
              pos_out: np.ndarray) -> np.ndarray:
    """`arm_goals` then `arm_ik` from q0 [K, n], and whether every step reached its goal within
    tol_m and tol_rad -> tracked [K]. The goals integrate from the tool at q0 moved by shift
    [K, 3] (base frame: where the arm's controller is already taking the tool). Shapes as in
    those two; writes q_out, rots_out, pos_out."""
    n_cand, horizon, n = ee_twist.shape[0], ee_twist.shape[1], q0.shape[1]
    tool0, rot0 = np.empty((n_cand, 3)), np.empty((n_cand, 3, 3))
    for k in range(n_cand):
        chain_frames(fk, q0[k], rots_out[k, 0], pos_out[k, 0])
        r = rots_out[k, 0, n]
        for a in range(3):
            tool0[k, a] = (
                pos_out[k, 0, n, a]
                + r[a, 0] * ee_off[0]
                + r[a, 1] * ee_off[1]
                + r[a, 2] * ee_off[2]
                + shift[k, a]
            )
        rot0[k] = r
    goal_p, goal_r = np.empty((n_cand, horizon, 3)), np.empty((n_cand, horizon, 3, 3))
    arm_goals(tool0, rot0, base, z, ee_twist, dt, clip, clip_lo, clip_hi, goal_p, goal_r)
    arm_ik(fk, ee_off, weight, q0, goal_p, goal_r, damping, iters, q_out, rots_out, pos_out)
    cos_tol = np.cos(tol_rad)
    tracked = np.ones(n_cand, dtype=np.bool_)
    for k in range(n_cand):
        for t in range(horizon):
            e2, trace = 0.0, 0.0
            for a in range(3):
                reached = (
                    pos_out[k, t + 1, n, a]
                    + rots_out[k, t + 1, n, a, 0] * ee_off[0]
                    + rots_out[k, t + 1, n, a, 1] * ee_off[1]
                    + rots_out[k, t + 1, n, a, 2] * ee_off[2]
                )
                e2 += (goal_p[k, t, a] - reached) ** 2
                for b in range(3):
                    trace += goal_r[k, t, a, b] * rots_out[k, t + 1, n, a, b]
            if not (np.sqrt(e2) <= tol_m and (trace - 1.0) / 2.0 >= cos_tol):  # NaN: not tracked
                tracked[k] = False
                break
    return tracked

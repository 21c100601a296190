"""Compiled loops of the shield's checks (numba, nopython mode; no learned parameters).

Used where the work per candidate is a loop that batched NumPy would spend in call overhead
or in temporaries of size K x pairs x steps. Deterministic: no fastmath, no threads; a
candidate's result depends on its own trajectory only.
"""

from __future__ import annotations

import numpy as np
from numba import literal_unroll, njit

GRAVITY_MPS2 = 9.81


@njit(cache=True, inline="always")
def _cover_bound(c0: float, c1: float, length: float) -> float:
    """geometry.segment_cover_bound for one segment."""
    if abs(c0 - c1) <= length:
        return 0.5 * (c0 + c1 - length)
    return max(c0, c1) - length


C7_WINDOW = 4  # steps per window of c7's second broad phase


@njit(cache=True, inline="always")
def _motion_ball(
    sph: np.ndarray, k: int, t0: int, t1: int, s: int, centre: np.ndarray, row: int
) -> float:
    """The ball around the bounding box of sphere s's centres at states t0..t1 of candidate k:
    writes its centre to centre[row], returns its radius (the box's half-diagonal). A NaN centre
    makes both NaN (min() and max() alone would drop it)."""
    r2 = 0.0
    for a in range(3):
        lo = hi = total = sph[k, t0, s, a]
        for t in range(t0 + 1, t1 + 1):
            v = sph[k, t, s, a]
            lo, hi, total = min(lo, v), max(hi, v), total + v
        centre[row, a] = 0.5 * (lo + hi) + 0.0 * total  # 0 * total: NaN or inf if any centre is
        r2 += (0.5 * (hi - lo)) ** 2
    return np.sqrt(r2)


@njit(cache=True, inline="always")
def _horizon_balls(sph: np.ndarray, k: int, lo: np.ndarray, hi: np.ndarray, total: np.ndarray,
                   centre: np.ndarray, spread: np.ndarray) -> None:
    """`_motion_ball` over all states for every sphere at once: centre [S, 3], spread [S]; lo, hi,
    total [S * 3] scratch. The states' loop runs outside and the inner loop over (sphere, axis)
    is contiguous and branch-free, so it vectorises. The same numbers for finite centres (min and
    max are exact); a NaN or inf centre makes total, and hence the ball's centre, NaN."""
    t1, n_sph = sph.shape[1], sph.shape[2]
    flat = sph[k].reshape(t1, n_sph * 3)
    for j in range(n_sph * 3):
        lo[j] = hi[j] = total[j] = flat[0, j]
    for t in range(1, t1):
        for j in range(n_sph * 3):
            v = flat[t, j]
            lo[j] = v if v < lo[j] else lo[j]
            hi[j] = v if v > hi[j] else hi[j]
            total[j] += v
    for s in range(n_sph):
        r2 = 0.0
        for a in range(3):
            j = 3 * s + a
            centre[s, a] = 0.5 * (lo[j] + hi[j]) + 0.0 * total[j]
            r2 += (0.5 * (hi[j] - lo[j])) ** 2
        spread[s] = np.sqrt(r2)


@njit(cache=True)
def self_collision_margin(sph: np.ndarray, radii: np.ndarray, pairs: np.ndarray, group: np.ndarray,
                          bends: np.ndarray, allow: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """c7's margin [K]: min over sphere pairs and the whole motion of distance - r_i - r_j, and
    settled [K]: the candidate fails whatever the allowance (it fails with none at all, or a
    centre is not finite).

    sph [K, T+1, S, 3] centres, radii [S], pairs [P, 2], group [S] any grouping of the spheres
    (checks.sphere_groups: their links), bends [S] 1.0 where a sphere's path may stray from its
    chord by the allowance, 0.0 where the sphere is fixed in this frame, allow [K, T] the chord
    allowance. A pair's paths may then approach each other by (b_i + b_j) allowance more than
    their chords do. Broad phase: a sphere's centre stays in the ball around the bounding box of
    its states (so do its chords), a group's in the ball that holds its members' balls; two such
    balls apart by more than that extra approach certify every pair between them by their gap (a
    lower bound). Tested in turn: group vs group over a run of pairs with the same two groups,
    sphere vs group over a run with the same first sphere, sphere vs sphere over the whole
    horizon and then over windows of `C7_WINDOW` steps. Narrow phase (the rest): the centres'
    difference moves linearly along the chords, so the minimum distance over a step is exactly a
    point-to-segment distance, which must clear r_i + r_j plus the extra approach. Runs follow
    the order of `pairs`: sorted by group (checks.self_collision_pairs) they are long; any order
    gives the same verdict. A candidate's search stops at its first negative margin (as in
    `swept_margin`, a failing margin is some negative number, not the minimum).

    The loops index arrays element by element and never take a view (a view costs a reference
    count update, several times the work of a ball test).
    """
    n_cand, t1, n_sph = sph.shape[0], sph.shape[1], sph.shape[2]
    n_win = (t1 - 2) // C7_WINDOW + 1 if t1 > 1 else 0
    n_grp = 0
    for s in range(n_sph):
        n_grp = max(n_grp, group[s] + 1)
    n_pairs = pairs.shape[0]
    out = np.empty(n_cand)
    settled = np.zeros(n_cand, dtype=np.bool_)
    centre, spread = np.empty((n_sph, 3)), np.empty(n_sph)
    lo, hi, total = np.empty(n_sph * 3), np.empty(n_sph * 3), np.empty(n_sph * 3)
    g_centre, g_reach, g_count, g_bends = (
        np.empty((n_grp, 3)),
        np.empty(n_grp),
        np.empty(n_grp),
        np.zeros(n_grp),
    )
    static_ok = True  # radii and bends: the same for every candidate
    for s in range(n_sph):
        g_bends[group[s]] = max(g_bends[group[s]], bends[s])
        static_ok = static_ok and np.isfinite(radii[s]) and np.isfinite(bends[s])
    no_bends = np.zeros(max(n_sph, n_grp))
    # Window balls, row w * S + s: computed when a pair first needs them.
    w_centre, w_spread = np.empty((max(n_win, 1) * n_sph, 3)), np.empty(max(n_win, 1) * n_sph)
    w_allow = np.zeros(max(n_win, 1))
    # Where each run ends: pairs p..block_end[p]-1 join the same two groups, p..run_end[p]-1
    # also share their first sphere (found once, used by every candidate).
    block_end, run_end = np.empty(n_pairs, dtype=np.intp), np.empty(n_pairs, dtype=np.intp)
    for p in range(n_pairs - 1, -1, -1):
        same_block = p + 1 < n_pairs and group[pairs[p + 1, 0]] == group[pairs[p, 0]] \
            and group[pairs[p + 1, 1]] == group[pairs[p, 1]]
        block_end[p] = block_end[p + 1] if same_block else p + 1
        run_end[p] = run_end[p + 1] if same_block and pairs[p + 1, 0] == pairs[p, 0] else p + 1
    for k in range(n_cand):
        _horizon_balls(sph, k, lo, hi, total, centre, spread)
        w_spread[:] = -1.0
        centre_ok, allow_ok = True, True
        for s in range(n_sph):
            centre_ok = centre_ok and np.isfinite(centre[s, 0]) and np.isfinite(centre[s, 1]) \
                and np.isfinite(centre[s, 2])
        for t in range(t1 - 1):
            allow_ok = allow_ok and np.isfinite(allow[k, t])
        if not (centre_ok and allow_ok and static_ok):
            out[k] = -np.inf  # fail closed: min() and max() would drop a NaN operand
            settled[k] = not centre_ok
            continue
        # Group balls: the members' mean, reaching every member's motion ball (radius included).
        g_centre[:] = 0.0
        g_reach[:] = 0.0
        g_count[:] = 0.0
        for s in range(n_sph):
            g_count[group[s]] += 1.0
            for a in range(3):
                g_centre[group[s], a] += centre[s, a]
        for g in range(n_grp):
            if g_count[g] > 0:
                for a in range(3):
                    g_centre[g, a] /= g_count[g]
        for s in range(n_sph):
            d2 = 0.0
            for a in range(3):
                d2 += (centre[s, a] - g_centre[group[s], a]) ** 2
            g_reach[group[s]] = max(g_reach[group[s]], np.sqrt(d2) + spread[s] + radii[s])
        a_max = 0.0
        for t in range(t1 - 1):
            a_max = max(a_max, allow[k, t])
        for w in range(n_win):
            w_allow[w] = 0.0
            for t in range(w * C7_WINDOW, min((w + 1) * C7_WINDOW, t1 - 1)):
                w_allow[w] = max(w_allow[w], allow[k, t])
        args = (
            sph,
            k,
            radii,
            pairs,
            group,
            allow,
            a_max,
            w_allow,
            centre,
            spread,
            g_centre,
            g_reach,
            w_centre,
            w_spread,
            block_end,
            run_end,
        )
        margin = _scan_pairs(*args, bends, g_bends)
        if margin < 0.0:  # do the chords themselves fail (no allowance at all)? Then none can help.
            settled[k] = _scan_pairs(*args, no_bends, no_bends) < 0.0
        out[k] = margin
    return out, settled


@njit(cache=True)
def _scan_pairs(
    sph: np.ndarray,
    k: int,
    radii: np.ndarray,
    pairs: np.ndarray,
    group: np.ndarray,
    allow: np.ndarray,
    a_max: float,
    w_allow: np.ndarray,
    centre: np.ndarray,
    spread: np.ndarray,
    g_centre: np.ndarray,
    g_reach: np.ndarray,
    w_centre: np.ndarray,
    w_spread: np.ndarray,
    block_end: np.ndarray,
    run_end: np.ndarray,
    bends: np.ndarray,
    g_bends: np.ndarray,
) -> float:
    """Candidate k's margin over every pair (self_collision_margin), stopping at the first
    negative one: group runs, then sphere runs, then single pairs (whole-horizon balls, window
    balls, then the exact minimum distance along each step's chords, a sqrt only where it can
    lower the margin). One function with no calls in its loops: numba updates the reference
    count of every array a call takes, which would cost more than the tests themselves."""
    t1, n_sph = sph.shape[1], sph.shape[2]
    margin = np.inf
    p, n_pairs = 0, pairs.shape[0]
    while p < n_pairs and margin >= 0.0:  # a run of pairs between the same two groups
        ga, gb = group[pairs[p, 0]], group[pairs[p, 1]]
        end = block_end[p]
        gap = _ball_gap(
            g_centre,
            ga,
            g_reach[ga],
            g_centre,
            gb,
            g_reach[gb],
            (g_bends[ga] + g_bends[gb]) * a_max,
            margin,
        )
        if gap >= 0.0:
            margin = min(margin, gap)
            p = end
            continue
        while p < end and margin >= 0.0:  # a run with the same first sphere
            i = pairs[p, 0]
            stop = run_end[p]
            gap = _ball_gap(centre, i, spread[i] + radii[i], g_centre, gb, g_reach[gb],
                            (bends[i] + g_bends[gb]) * a_max, margin)
            if gap >= 0.0:
                margin = min(margin, gap)
                p = stop
                continue
            for m in range(p, stop):  # single pairs: paths may approach by `bend` allowances more
                if margin < 0.0:
                    break
                j = pairs[m, 1]
                bend, req = bends[i] + bends[j], radii[i] + radii[j]
                gap = _ball_gap(
                    centre, i, spread[i], centre, j, spread[j], req + bend * a_max, margin
                )
                if gap >= 0.0:
                    margin = min(margin, gap)
                    continue
                if t1 == 1:
                    d2 = 0.0
                    for a in range(3):
                        d2 += (sph[k, 0, i, a] - sph[k, 0, j, a]) ** 2
                    margin = min(margin, np.sqrt(d2) - req)
                    continue
                for w in range(w_allow.shape[0]):
                    lo, hi = (
                        w * C7_WINDOW,
                        min((w + 1) * C7_WINDOW, t1 - 1),
                    )  # steps lo..hi-1, states lo..hi
                    if lo >= hi or margin < 0.0:
                        break
                    wi, wj = w * n_sph + i, w * n_sph + j
                    if w_spread[wi] < 0.0:
                        w_spread[wi] = _motion_ball(sph, k, lo, hi, i, w_centre, wi)
                    if w_spread[wj] < 0.0:
                        w_spread[wj] = _motion_ball(sph, k, lo, hi, j, w_centre, wj)
                    gap = _ball_gap(
                        w_centre,
                        wi,
                        w_spread[wi],
                        w_centre,
                        wj,
                        w_spread[wj],
                        req + bend * w_allow[w],
                        margin,
                    )
                    if gap >= 0.0:
                        margin = min(margin, gap)
                        continue
                    for t in range(lo, hi):
                        need = req + bend * allow[k, t]
                        r0x = sph[k, t, i, 0] - sph[k, t, j, 0]
                        r0y = sph[k, t, i, 1] - sph[k, t, j, 1]
                        r0z = sph[k, t, i, 2] - sph[k, t, j, 2]
                        dux = sph[k, t + 1, i, 0] - sph[k, t + 1, j, 0] - r0x
                        duy = sph[k, t + 1, i, 1] - sph[k, t + 1, j, 1] - r0y
                        duz = sph[k, t + 1, i, 2] - sph[k, t + 1, j, 2] - r0z
                        dot = r0x * dux + r0y * duy + r0z * duz
                        du2 = dux * dux + duy * duy + duz * duz
                        u = min(max(-dot / max(du2, 1e-300), 0.0), 1.0)
                        d2 = (r0x + u * dux) ** 2 + (r0y + u * duy) ** 2 + (r0z + u * duz) ** 2
                        bound = need + margin
                        if bound <= 0.0 or d2 >= bound * bound:
                            continue
                        margin = np.sqrt(d2) - need
            p = stop
    return margin


@njit(cache=True, inline="always")
def _ball_gap(ca: np.ndarray, ia: int, ra: float, cb: np.ndarray, ib: int, rb: float, need: float,
              margin: float) -> float:
    """Lower bound on the clearance - need of anything within ra of ca[ia] and rb of cb[ib]
    (ball centres [N, 3]); +inf when that bound cannot lower `margin` (no sqrt needed)."""
    d2 = (ca[ia, 0] - cb[ib, 0]) ** 2 + (ca[ia, 1] - cb[ib, 1]) ** 2 + (ca[ia, 2] - cb[ib, 2]) ** 2
    clear = ra + rb + need
    if d2 >= (clear + max(margin, 0.0)) ** 2:
        return np.inf
    return np.sqrt(d2) - clear


# ------------------------------------------------------------------------------------------------
# Swept clearance (c1, c8) against a field made of primitives
# ------------------------------------------------------------------------------------------------
# A primitive field (checks.scene_primitive_field, checks.FenceRegion): (inner_lo [3], inner_hi [3],
# box_lo [B, 3], box_hi [B, 3], planes [E, 3], solids [Y, 8]). Its value at x is the min of: the
# distance to the faces of the box [inner_lo, inner_hi] from inside (negative outside; infinite
# bounds allowed), the signed distance to each box (negative inside), the signed distance
# nx x + ny y + offset to each edge line of the convex fences (geometry.edge_half_planes), and the
# signed distance to each yawed box or upright cylinder (geometry.solid_signed_distance). Each term
# is 1-Lipschitz, hence so is the min.


@njit(cache=True, inline="always")
def field_value(x: float, y: float, z: float, field: tuple) -> float:
    if x != x or y != y or z != z:  # NaN: never certified (min() would drop a NaN operand)
        return -np.inf
    inner_lo, inner_hi, box_lo, box_hi, planes, solids = field
    c = min(x - inner_lo[0], inner_hi[0] - x, y - inner_lo[1], inner_hi[1] - y,
            z - inner_lo[2], inner_hi[2] - z)
    p = (x, y, z)
    for b in range(box_lo.shape[0]):
        out2, inside = 0.0, -np.inf
        for a in range(3):
            q = max(box_lo[b, a] - p[a], p[a] - box_hi[b, a])
            out2 += max(q, 0.0) ** 2
            inside = max(inside, q)
        c = min(c, np.sqrt(out2) + min(inside, 0.0))
    for e in range(planes.shape[0]):
        c = min(c, planes[e, 0] * x + planes[e, 1] * y + planes[e, 2])
    for b in range(solids.shape[0]):
        dx, dy, dz = x - solids[b, 1], y - solids[b, 2], z - solids[b, 3]
        w = abs(dz) - solids[b, 6]
        if solids[b, 0] == 1.0:  # upright cylinder
            r = np.sqrt(dx * dx + dy * dy) - solids[b, 4]
            d = np.sqrt(max(r, 0.0) ** 2 + max(w, 0.0) ** 2) + min(max(r, w), 0.0)
        else:  # box turned by yaw about z
            cy, sy = np.cos(solids[b, 7]), np.sin(solids[b, 7])
            u = abs(cy * dx + sy * dy) - solids[b, 4]
            v = abs(-sy * dx + cy * dy) - solids[b, 5]
            d = (np.sqrt(max(u, 0.0) ** 2 + max(v, 0.0) ** 2 + max(w, 0.0) ** 2)
                 + min(max(max(u, v), w), 0.0))
        c = min(c, d)
    return -np.inf if c != c else c  # NaN: not certified


@njit(cache=True)
def field_values(points: np.ndarray, field: tuple) -> np.ndarray:
    """`field_value` at points [N, 3] -> [N]."""
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        out[i] = field_value(points[i, 0], points[i, 1], points[i, 2], field)
    return out


@njit(cache=True)
def swept_margin(centres: np.ndarray, req: np.ndarray, allowance: np.ndarray,
                 field: tuple, max_depth: int, max_refine: int) -> tuple[np.ndarray, np.ndarray]:
    """checks.swept_margin for a primitive field, one candidate at a time -> margin [K],
    settled [K].

    centres [K, T+1, S, 3]; req [S]; allowance [K, T]. The same bound and the same refinement
    rule (bisect a chord whose endpoint bound falls short, up to max_depth levels; more than
    max_refine bisections fail the candidate), depth first instead of level by level: a
    candidate's pass/fail and, when it passes, its margin are identical. settled: the candidate
    fails whatever the allowance, because a sampled state (where no allowance applies) is short
    of its clearance, or a centre is not finite.
    """
    n_cand, t1, n_sph = centres.shape[0], centres.shape[1], centres.shape[2]
    out = np.empty(n_cand)
    settled = np.zeros(n_cand, dtype=np.bool_)
    c = np.empty(t1)
    depth_max = max_depth + 1
    st_a = np.empty((depth_max + 1, 3))
    st_b = np.empty((depth_max + 1, 3))
    st_c = np.empty((depth_max + 1, 2))
    st_l = np.empty(depth_max + 1)
    st_d = np.empty(depth_max + 1, dtype=np.int64)
    mid = np.empty(3)
    mean, spread2 = np.empty(n_sph * 3), np.empty(n_sph)  # per (sphere, axis), per sphere
    for k in range(n_cand):
        margin = np.inf
        splits = 0
        allow_max = 0.0
        for t in range(t1 - 1):
            allow_max = max(allow_max, allowance[k, t])
        if not (np.all(np.isfinite(allowance[k])) and np.all(np.isfinite(req))):
            out[k] = -np.inf  # fail closed: min() and max() would drop a NaN operand
            continue
        # Every sphere's mean and spread over the states, the states' loop outside: the inner
        # loops are independent across spheres (each sum still runs over the states in order).
        flat = centres[k].reshape(t1, n_sph * 3)
        mean[:] = 0.0
        spread2[:] = 0.0
        for t in range(t1):
            for j in range(n_sph * 3):
                mean[j] += flat[t, j]
        for j in range(n_sph * 3):
            mean[j] /= t1
        for t in range(t1):
            for s in range(n_sph):
                d2 = (
                    (flat[t, 3 * s] - mean[3 * s]) ** 2
                    + (flat[t, 3 * s + 1] - mean[3 * s + 1]) ** 2
                    + (flat[t, 3 * s + 2] - mean[3 * s + 2]) ** 2
                )
                spread2[s] = (
                    d2 if d2 > spread2[s] else spread2[s]
                )  # max(spread2, d2): NaN d2 ignored
        for s in range(n_sph):
            mx, my, mz = mean[3 * s], mean[3 * s + 1], mean[3 * s + 2]
            if not (np.isfinite(mx) and np.isfinite(my) and np.isfinite(mz)):  # NaN/inf: fail
                margin = -np.inf
                settled[k] = True
                break
            broad = field_value(mx, my, mz, field) - np.sqrt(spread2[s]) - allow_max - req[s]
            if broad >= 0.0:
                margin = min(margin, broad)
                continue
            for t in range(t1):
                c[t] = field_value(
                    centres[k, t, s, 0], centres[k, t, s, 1], centres[k, t, s, 2], field
                )
                settled[k] |= c[t] < req[s]
                margin = min(margin, c[t] - req[s])
            for t in range(t1 - 1):
                need = req[s] + allowance[k, t]
                p0, p1 = centres[k, t, s], centres[k, t + 1, s]
                length = np.sqrt((p1[0] - p0[0]) ** 2 + (p1[1] - p0[1]) ** 2 + (p1[2] - p0[2]) ** 2)
                sb = _cover_bound(c[t], c[t + 1], length) - need
                if sb >= 0.0:
                    margin = min(margin, sb)
                    continue
                top = 0
                st_a[0], st_b[0] = p0, p1
                st_c[0, 0], st_c[0, 1], st_l[0], st_d[0] = c[t], c[t + 1], length, 0
                while top >= 0:
                    ca, cb, ln, d = st_c[top, 0], st_c[top, 1], st_l[top], st_d[top]
                    sb = _cover_bound(ca, cb, ln) - need
                    if sb >= 0.0:
                        margin = min(margin, sb)
                        top -= 1
                        continue
                    # Settled: both ends short of the requirement, the candidate already failed,
                    # or not certified at the finest level.
                    if max(ca, cb) < need or margin < 0.0 or d >= max_depth:
                        margin = min(margin, sb)
                        top -= 1
                        continue
                    splits += 1
                    if splits > max_refine:  # bounded work per candidate
                        margin = -np.inf
                        top = -1
                        continue
                    for a in range(3):
                        mid[a] = 0.5 * (st_a[top, a] + st_b[top, a])
                    cm = field_value(mid[0], mid[1], mid[2], field)
                    # [a, mid] on top of [mid, b], both one level deeper
                    st_a[top + 1] = st_a[top]
                    st_b[top + 1] = mid
                    st_a[top] = mid
                    st_c[top + 1, 0], st_c[top + 1, 1] = ca, cm
                    st_c[top, 0], st_c[top, 1] = cm, cb
                    st_l[top] = st_l[top + 1] = 0.5 * ln
                    st_d[top] = st_d[top + 1] = d + 1
                    top += 1
        out[k] = margin
    return out, settled


@njit(cache=True)
def curvature(spheres: np.ndarray, radii: np.ndarray, base_pose: np.ndarray, base_z: np.ndarray,
              q: np.ndarray) -> np.ndarray:
    """checks._curvature: the bound M on |d^2 p / ds^2| of every sphere centre per step -> [K, T].

    spheres [K, T+1, S, 3]; radii [S]; base_pose [K, T+1, 3]; base_z [K, T+1]; q [K, T+1, n].
    M = rho (sum |dq| + |dyaw|)^2 + l |dyaw|, rho = 2 max |sphere - base origin| + max radius
    (at least 1 m per rad with joints), l the base origin's arc length over the step.
    """
    n_cand, t1, n_sph, n_q = spheres.shape[0], spheres.shape[1], spheres.shape[2], q.shape[2]
    out = np.empty((n_cand, t1 - 1))
    r_max = 0.0
    for s in range(n_sph):
        r_max = max(r_max, radii[s])
    r2 = np.empty(n_sph)
    for k in range(n_cand):
        rho = 0.0
        if n_sph:
            # Per-sphere maxima (independent across spheres, so the inner loop pipelines), then
            # their maximum: max() is exact, so the order does not change the result.
            flat = spheres[k].reshape(t1, n_sph * 3)
            r2[:] = 0.0
            for t in range(t1):
                ox, oy, oz = base_pose[k, t, 0], base_pose[k, t, 1], base_z[k, t]
                for s in range(n_sph):
                    d2 = (
                        (flat[t, 3 * s] - ox) ** 2
                        + (flat[t, 3 * s + 1] - oy) ** 2
                        + (flat[t, 3 * s + 2] - oz) ** 2
                    )
                    r2[s] = (
                        d2 if d2 > r2[s] else r2[s]
                    )  # max(r2, d2): NaN d2 ignored, as max() does
            reach2 = 0.0
            for s in range(n_sph):
                reach2 = max(reach2, r2[s])
            rho = 2.0 * np.sqrt(reach2) + r_max
            if n_q:
                rho = max(rho, 1.0)
        for t in range(t1 - 1):
            dq = 0.0
            for j in range(n_q):
                dq += abs(q[k, t + 1, j] - q[k, t, j])
            dyaw = abs(base_pose[k, t + 1, 2] - base_pose[k, t, 2])
            chord = np.hypot(
                base_pose[k, t + 1, 0] - base_pose[k, t, 0],
                base_pose[k, t + 1, 1] - base_pose[k, t, 1],
            )
            half = 0.5 * dyaw  # chord = 2 R sin(dyaw / 2), arc = R dyaw
            if half < 1e-8:
                arc = chord * (1.0 + half * half / 6.0)
            else:
                sh = np.sin(half)
                arc = chord * half / sh if sh > 0.0 else np.inf
            out[k, t] = rho * (dq + dyaw) ** 2 + arc * dyaw
    return out


@njit(cache=True)
def rate_margin(
    vel: np.ndarray,
    cmd: np.ndarray,
    init: np.ndarray,
    group: np.ndarray,
    v_lim: np.ndarray,
    a_lim: np.ndarray,
    has_acc: np.ndarray,
    dt: float,
) -> np.ndarray:
    """c3's relative margin [K] for a set of channels: min over steps and channel groups of
    (limit - value) / limit (-value for a zero limit).

    vel [K, T, D] executed and cmd [K, T, D] commanded velocities, init [K, D] the velocity
    before step 0, group [D] each channel's group (0..G-1): a group's speed is the norm of its
    channels (one channel: its magnitude). Checked: the larger of the executed and commanded
    speeds against v_lim [G], and |change of the executed velocity| / dt against a_lim [G] where
    has_acc [G] (False: a commanded-only group, such as the tool's angular rate, whose "executed"
    velocity is the command). NaN anywhere gives -inf (min() would drop it).
    """
    n_cand, horizon, n_ch = vel.shape
    n_grp = v_lim.shape[0]
    count = np.zeros(n_grp, dtype=np.int64)
    for d in range(n_ch):
        count[group[d]] += 1
    out = np.empty(n_cand)
    v2, c2, a2 = np.empty(n_grp), np.empty(n_grp), np.empty(n_grp)  # squared norms per group
    v1, a1 = np.empty(n_grp), np.empty(n_grp)  # |x| of a one-channel group's speed and change
    for k in range(n_cand):
        m = np.inf
        for t in range(horizon):
            v2[:] = 0.0
            c2[:] = 0.0
            a2[:] = 0.0
            for d in range(n_ch):
                g = group[d]
                dv = vel[k, t, d] - (init[k, d] if t == 0 else vel[k, t - 1, d])
                v2[g] += vel[k, t, d] ** 2
                c2[g] += cmd[k, t, d] ** 2
                a2[g] += dv * dv
                v1[g], a1[g] = max(abs(vel[k, t, d]), abs(cmd[k, t, d])), abs(dv)
            for g in range(n_grp):
                if count[g] == 1:  # |x| itself rather than sqrt(x^2)
                    speed, accel = v1[g], a1[g] / dt
                else:
                    speed, accel = np.sqrt(max(v2[g], c2[g])), np.sqrt(a2[g]) / dt
                for lim, value, on in ((v_lim[g], speed, True), (a_lim[g], accel, has_acc[g])):
                    if on:
                        r = (lim - value) / lim if lim > 0.0 else -value
                        m = -np.inf if r != r else min(m, r)
        out[k] = m
    return out


@njit(cache=True)
def finite_rows(k: int, arrays: tuple) -> np.ndarray:
    """[K] whether candidate k's rows of every array (each C-contiguous, K leading) are finite.
    x - x is 0 for a finite x and NaN otherwise; the row's flag is one branch-free reduction
    (vectorised, unlike a loop that stops at the first bad value)."""
    ok = np.ones(k, dtype=np.bool_)
    for a in literal_unroll(arrays):
        flat = a.reshape(k, -1)
        for kk in range(k):
            bad = False
            for j in range(flat.shape[1]):
                bad |= flat[kk, j] - flat[kk, j] != 0.0  # NaN != 0
            ok[kk] = ok[kk] and not bad
    return ok


@njit(cache=True)
def to_base_frame(spheres: np.ndarray, pose: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Sphere centres [K, T+1, S, 3] (world) in the base frame of each state: Rz(-yaw) (p - o),
    o = (x, y, z) from pose [K, T+1, 3] and z [K, T+1]."""
    out = np.empty_like(spheres)
    for k in range(spheres.shape[0]):
        for t in range(spheres.shape[1]):
            c, s = np.cos(pose[k, t, 2]), np.sin(pose[k, t, 2])
            for j in range(spheres.shape[2]):
                dx, dy = spheres[k, t, j, 0] - pose[k, t, 0], spheres[k, t, j, 1] - pose[k, t, 1]
                out[k, t, j, 0] = c * dx + s * dy
                out[k, t, j, 1] = c * dy - s * dx
                out[k, t, j, 2] = spheres[k, t, j, 2] - z[k, t]
    return out


@njit(cache=True)
def midpoint_deviation(spheres: np.ndarray, mid: np.ndarray) -> np.ndarray:
    """max over spheres of |mid - chord midpoint| per step -> [K, T]; +inf where not finite.

    spheres [K, T+1, S, 3] the states' centres, mid [K, T, S, 3] the centres half-way through
    each step (checks.midpoint_allowance)."""
    n_cand, n_t, n_sph = mid.shape[0], mid.shape[1], mid.shape[2]
    out = np.zeros((n_cand, n_t))
    for k in range(n_cand):
        for t in range(n_t):
            e2 = 0.0
            for s in range(n_sph):
                d2 = 0.0
                for a in range(3):
                    d2 += (
                        mid[k, t, s, a] - 0.5 * (spheres[k, t, s, a] + spheres[k, t + 1, s, a])
                    ) ** 2
                if not d2 <= e2:  # larger, or NaN: NaN never compares <=
                    e2 = d2 if d2 == d2 else np.inf
            out[k, t] = np.sqrt(e2)
    return out


@njit(cache=True)
def bilinear(grid: np.ndarray, origin: np.ndarray, res: float, xy: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of node values grid [Ny, Nx, C] (node (ix, iy) at origin +
    (ix, iy) res, Nx, Ny >= 2) at xy [N, 2], clamped at the edges -> [N, C]; NaN where xy is NaN."""
    ny, nx, n_c = grid.shape
    out = np.empty((xy.shape[0], n_c))
    for i in range(xy.shape[0]):
        fx, fy = (xy[i, 0] - origin[0]) / res, (xy[i, 1] - origin[1]) / res
        if fx != fx or fy != fy:
            out[i] = np.nan
            continue
        fx, fy = min(max(fx, 0.0), nx - 1.0), min(max(fy, 0.0), ny - 1.0)
        x0, y0 = min(int(np.floor(fx)), nx - 2), min(int(np.floor(fy)), ny - 2)
        tx, ty = fx - x0, fy - y0
        for c in range(n_c):
            out[i, c] = ((1 - ty) * ((1 - tx) * grid[y0, x0, c] + tx * grid[y0, x0 + 1, c])
                         + ty * ((1 - tx) * grid[y0 + 1, x0, c] + tx * grid[y0 + 1, x0 + 1, c]))
    return out


@njit(cache=True)
def zmp_margin(twist: np.ndarray, init_twist: np.ndarray, dt: float, com_height: float,
               yaw: np.ndarray, grad: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """c4's margin [K] before the stability margin: min over steps of the ZMP's clearance to
    the edges of the convex CCW support polygon poly [E, 2] (base frame; > 0 inside).

    twist [K, T, 3] base twists (base frame), init_twist [K, 3] the one before step 0; yaw
    [K, T] the base yaw and grad [K, T, 2] the terrain gradient (world frame) at each step's end.
    Cart-table model with the centre of mass at com_height h: the base origin's acceleration in
    the rotating base frame is dv/dt + w x v, and a slope tilts gravity, so
    zmp = -(h / g) a - h R(-yaw) grad z.
    """
    g = GRAVITY_MPS2
    n_cand, horizon, n_edge = twist.shape[0], twist.shape[1], poly.shape[0]
    out = np.empty(n_cand)
    for k in range(n_cand):
        worst = np.inf
        px, py = init_twist[k, 0], init_twist[k, 1]
        for t in range(horizon):
            vx, vy, wz = twist[k, t, 0], twist[k, t, 1], twist[k, t, 2]
            ax = (vx - px) / dt - wz * vy
            ay = (vy - py) / dt + wz * vx
            px, py = vx, vy
            c, s = np.cos(yaw[k, t]), np.sin(yaw[k, t])
            gx, gy = c * grad[k, t, 0] + s * grad[k, t, 1], -s * grad[k, t, 0] + c * grad[k, t, 1]
            zx = -(com_height / g) * ax - com_height * gx
            zy = -(com_height / g) * ay - com_height * gy
            if not (np.isfinite(zx) and np.isfinite(zy)):  # fail closed: min() drops NaN
                worst = -np.inf
                break
            for i in range(n_edge):
                x0, y0 = poly[i, 0], poly[i, 1]
                ex, ey = poly[(i + 1) % n_edge, 0] - x0, poly[(i + 1) % n_edge, 1] - y0
                worst = min(worst, ((zx - x0) * -ey + (zy - y0) * ex) / np.hypot(ex, ey))
        out[k] = worst
    return out

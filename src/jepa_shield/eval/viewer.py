"""`jepa-shield view`: one episode as a rerun recording (.rrd), to look at what was decided.

Entities (two timelines: `step`, the control step, and `sim_time`, simulated seconds):

    world/obstacles                  Boxes3D      the shield's scene at each decision
    world/tool/path, world/tool/now  LineStrips3D / Points3D, the tool's executed path
    world/contacts                   Points3D     the tool at each step with a simulator collision
    world/candidates/{admitted,rejected,executed}
                                     LineStrips3D every candidate's tool path (forward model),
                                                  labelled with its index and first reason code
    world/camera, world/camera/{rgb,depth}   Pinhole + Image / DepthImage
    risk/{p_prog,p_coll,p_stuck,p_fail,u,J}  Scalars, one series per candidate
    shield/admitted                  Scalars      admitted candidates per decision
    shield/verdict                   TextLog      counts of first reason codes
    shield/missed                    Scalars      admitted candidates that collided when executed
                                                  (dataset candidate sets, whose outcomes are known)
    decision/rung                    Scalars      0 candidate, 1..4 = F1..F4
    decision/rung_text               TextLog      the rung and the chosen candidate
    sim/collision                    Scalars      the simulator's contact label, per step

Colours are the strips' (eval/strips.py): red rejected, green admitted, blue executed.
"""

from __future__ import annotations

import logging
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from jepa_shield.eval.trace import DecisionTrace, EpisodeTrace, SimStep, rejection_reason
from jepa_shield.types import Rung

log = logging.getLogger(__name__)

ADMITTED, REJECTED, EXECUTED = (46, 204, 113), (231, 76, 60), (46, 134, 222)
RISK_HEADS = ("p_prog", "p_coll", "p_stuck", "p_fail", "u")


def write_recording(trace: EpisodeTrace, path: str | Path) -> Path:
    """Write the episode's recording to `path` (.rrd)."""
    import rerun as rr

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream("jepa-shield", recording_id=path.stem)
    rec.save(path)
    rec.log("episode", rr.TextDocument(_describe(trace)), static=True)
    if trace.camera is not None:
        cam = trace.camera
        w2c = np.asarray(cam.world_from_camera)
        rec.log(
            "world/camera", rr.Transform3D(translation=w2c[:3, 3], mat3x3=w2c[:3, :3]), static=True
        )
        size = trace.initial.rgb.shape[:2] if trace.initial.rgb is not None else (0, 0)
        rec.log(
            "world/camera",
            rr.Pinhole(image_from_camera=np.asarray(cam.intrinsics), resolution=[size[1], size[0]]),
            static=True,
        )
    path_so_far: list[np.ndarray] = []
    _log_sim_step(rec, trace.initial, path_so_far)
    for d in trace.decisions:
        _log_decision(rec, trace, d)
        for s in d.executed:
            _log_sim_step(rec, s, path_so_far)
    rec.flush()
    rec.disconnect()
    return path


def _at(rec: Any, step: int, sim_time_s: float) -> None:
    rec.set_time("step", sequence=step)
    rec.set_time("sim_time", duration=sim_time_s)


def _log_sim_step(rec: Any, s: SimStep, path_so_far: list[np.ndarray]) -> None:
    import rerun as rr

    _at(rec, s.step, s.sim_time_s)
    path_so_far.append(s.ee_pos)
    rec.log("world/tool/now", rr.Points3D([s.ee_pos], radii=0.012, colors=[(250, 250, 250)]))
    if len(path_so_far) > 1:
        rec.log(
            "world/tool/path", rr.LineStrips3D([np.stack(path_so_far)], colors=[(250, 250, 250)])
        )
    rec.log("sim/collision", rr.Scalars(float(s.collision)))
    if s.collision:
        rec.log("world/contacts", rr.Points3D([s.ee_pos], radii=0.02, colors=[REJECTED]))
    if s.rgb is not None:
        rec.log("world/camera/rgb", rr.Image(s.rgb))
    if s.depth is not None:
        rec.log("world/camera/depth", rr.DepthImage(np.asarray(s.depth, np.float32), meter=1.0))


def _log_decision(rec: Any, trace: EpisodeTrace, d: DecisionTrace) -> None:
    import rerun as rr

    _at(rec, d.step, d.sim_time_s)
    lo, hi = d.boxes
    if len(lo):
        rec.log(
            "world/obstacles",
            rr.Boxes3D(centers=(lo + hi) / 2, half_sizes=(hi - lo) / 2, colors=[(150, 150, 150)]),
        )
    r = d.record
    if r is None:  # a dataset step without a candidate set: the last set is not this step's
        _clear_candidates(rec)
        return
    rung, chosen = r.decision.rung, r.decision.chosen
    rec.log("decision/rung", rr.Scalars(float(int(rung))))
    text = rung.name + (f" candidate {chosen}" if chosen is not None else "")
    rec.log(
        "decision/rung_text", rr.TextLog(text, level="INFO" if rung == Rung.CANDIDATE else "WARN")
    )
    cand = r.candidates
    if cand is None:
        _clear_candidates(rec)
        return
    reasons = [rejection_reason(r, k) for k in range(cand.k)]
    admitted = sum(x is None for x in reasons)
    rec.log("shield/admitted", rr.Scalars(float(admitted)))
    counts = Counter(x for x in reasons if x is not None)
    rec.log(
        "shield/verdict",
        rr.TextLog(
            f"{admitted}/{cand.k} admitted; rejected: "
            + (", ".join(f"{c} x{n}" for c, n in counts.most_common()) or "none")
        ),
    )
    hit = d.realised_collision
    if hit is not None:  # admitted candidates that collided when executed: shield misses
        rec.log(
            "shield/missed",
            rr.Scalars(float(sum(bool(hit[k]) for k, x in enumerate(reasons) if x is None))),
        )
    if r.risk is not None:
        for head in RISK_HEADS:
            rec.log(f"risk/{head}", rr.Scalars(np.asarray(getattr(r.risk, head), np.float64)))
    if r.decision.scores is not None:
        rec.log("risk/J", rr.Scalars(np.asarray(r.decision.scores, np.float64)))
    paths = _candidate_paths(trace, d, cand)  # [K, H+1, 3] or None
    groups: dict[str, list[int]] = {"admitted": [], "rejected": [], "executed": []}
    for k, why in enumerate(reasons):
        groups["executed" if k == chosen else "admitted" if why is None else "rejected"].append(k)
    colours = {"admitted": ADMITTED, "rejected": REJECTED, "executed": EXECUTED}
    for group, idx in groups.items():
        entity = f"world/candidates/{group}"
        if not idx or paths is None:
            rec.log(entity, rr.Clear(recursive=False))
            continue
        labels = [
            f"{k}"
            + (f" {reasons[k]}" if reasons[k] else "")
            + (" collided" if hit is not None and hit[k] else "")
            for k in idx
        ]
        rec.log(
            entity,
            rr.LineStrips3D(
                [paths[k] for k in idx],
                labels=labels,
                colors=[colours[group]] * len(idx),
                radii=0.004 if group == "executed" else 0.0015,
            ),
        )


def _clear_candidates(rec: Any) -> None:
    import rerun as rr

    for group in ("admitted", "rejected", "executed"):
        rec.log(f"world/candidates/{group}", rr.Clear(recursive=False))


def _candidate_paths(trace: EpisodeTrace, d: DecisionTrace, cand: Any) -> np.ndarray | None:
    from jepa_shield.embodiment.forward import rollout

    try:
        return np.asarray(rollout(trace.emb, d.state, cand.actions, cand.dt).ee_pos)  # [K, H+1, 3]
    except Exception as e:  # a recording without paths still shows verdicts and risks
        log.warning("view: no candidate paths at step %d (%s)", d.step, e)
        return None


def _describe(trace: EpisodeTrace) -> str:
    lines = [f"# {trace.title}", ""]
    lines += [f"- {k}: {v}" for k, v in trace.meta.items()]
    rungs = Counter(d.rung.name for d in trace.decisions if d.rung is not None)
    steps = trace.sim_steps[1:]
    lines += [
        "",
        f"{len(steps)} control steps, {sum(s.collision for s in steps)} with a collision; "
        f"{rungs.total()} candidate sets decided: "
        + ", ".join(f"{n} {c}" for n, c in sorted(rungs.items())),
    ]
    return "\n".join(lines)


def read_recording(path: str | Path) -> dict[str, list[Any]]:
    """Read a recording back with rerun's own reader: entity path -> its rows' record batches
    (pyarrow), static rows included."""
    from rerun.chunk import RrdReader

    out: dict[str, list[Any]] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return out


def open_viewer(path: str | Path) -> str | None:
    """Open the recording in the rerun viewer; None if it started, else why it could not."""
    import os
    import shutil
    import subprocess
    import sys

    beside = Path(sys.executable).with_name("rerun")  # the viewer rerun-sdk installs in its env
    exe = shutil.which("rerun") or (str(beside) if beside.exists() else None)
    if exe is None:
        return "no rerun viewer installed (rerun-sdk provides one)"
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return "no display to open the viewer on"
    subprocess.Popen([exe, str(path)])
    return None


def level4_recording(config: str, task: str, index: int, cfg: Any, out: str | Path) -> Path:
    """Run episode `index` of `task` (the level 4 episode list of cfg.suite and cfg.seeds[0])
    under configuration `config` with tracing on, and write its recording to `out`."""
    from dataclasses import replace

    from jepa_shield.collect import simulator_for
    from jepa_shield.eval.level4 import run_episodes
    from jepa_shield.sim.suite import range_start

    sim = simulator_for(cfg.suite)
    n_tasks = len(sim.tasks(cfg.suite))
    n = max(0, index - range_start(cfg.split) + 1) * n_tasks  # index: as in level 4's episodes.csv
    specs = [
        s
        for s in sim.episodes(cfg.suite, n, cfg.seeds[0], cfg.split)
        if s.task == task and s.index == index
    ]
    if not specs:
        raise ValueError(f"suite {cfg.suite} has no episode {index} of task {task!r}")
    out = Path(out)
    run_cfg = replace(cfg, record=("all",), record_dir=str(out.parent), strips=0)
    res = run_episodes(config, task, specs, run_cfg, None)[0]
    if res.recording is None:
        raise RuntimeError("the episode ran but its recording was not written (see the log)")
    Path(res.recording).replace(out)
    return out

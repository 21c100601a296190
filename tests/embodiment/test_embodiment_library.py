"""The built-in library loads, every number has a source, and malformed specs fail loudly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from jepa_shield.embodiment import forward
from jepa_shield.embodiment.spec import (
    LIBRARY_DIR,
    EmbodimentError,
    builtin_names,
    load_embodiment,
    parse_embodiment,
)

BUILTINS = ["diffdrive", "go2", "libero_panda", "mobile_manipulator", "panda", "robosuite_panda",
            "robosuite_panda_omron", "robosuite_ur5e", "sawyer"]


def _raw(name: str) -> dict:
    return yaml.safe_load((LIBRARY_DIR / f"{name}.yaml").read_text())


def test_builtin_names() -> None:
    assert builtin_names() == BUILTINS


@pytest.mark.parametrize("name", BUILTINS)
def test_builtin_loads_and_is_consistent(name: str) -> None:
    emb = load_embodiment(name)
    assert emb.name == name
    assert emb.sources, "every built-in says where its numbers come from"
    assert all(isinstance(v, str) and len(v) > 10 for v in emb.sources.values())
    assert emb.geometry.spheres, "collision spheres are needed by c1/c7"
    assert emb.geometry.footprint, "a footprint is needed by c1 on 2-D maps"
    assert emb.limits.brake_decel_mps2 > 0 and emb.limits.reaction_time_s > 0
    if emb.moves_base:
        assert emb.geometry.support_polygon and emb.limits.base_lin_vel > 0
        assert emb.dynamics.max_slope_rad > 0 and emb.dynamics.max_step_m > 0
    if emb.kind in ("arm", "mobile_manipulator"):
        assert emb.n_joints >= 6 and emb.limits.ee_lin_vel > 0  # 6-DoF UR5e .. 7-DoF plus a torso
        assert emb.kinematics.q_rest
    live = set(emb.live_channels)
    assert ("base_vy" in live) == (emb.base_motion == "holonomic")
    assert ("ee_vx" in live) == (emb.n_joints > 0)


@pytest.mark.parametrize("name", BUILTINS)
def test_every_limit_has_a_source(name: str) -> None:
    """Each non-default number in limits/dynamics is named (or its group is) in `sources`."""
    raw = _raw(name)
    keys = set(raw["sources"])
    for group in ("limits", "dynamics"):
        for field, value in raw.get(group, {}).items():
            if isinstance(value, str):
                continue
            covered = f"{group}.{field}" in keys or any(
                k.startswith(f"{group}.{field.split('_')[0]}") or k == group for k in keys
            )
            assert covered, f"{name}: {group}.{field} has no entry in sources"


@pytest.mark.parametrize("name", BUILTINS)
def test_rest_state_is_valid_and_self_collision_free(name: str) -> None:
    emb = load_embodiment(name)
    st = forward.rest_state(emb)
    st.validate(emb.n_joints)
    for j, q in zip(emb.kinematics.joints, st.q, strict=True):
        assert j.lower <= q <= j.upper
    c = forward.link_spheres(emb, st.q[None], st.base_pose[None], np.array([st.base_z]))[0]
    r = np.array([s.radius for s in emb.geometry.spheres])
    links = [s.link for s in emb.geometry.spheres]
    ignore = {frozenset(p) for p in emb.geometry.self_collision_ignore}
    d = np.linalg.norm(c[:, None] - c[None], axis=-1) - r[:, None] - r[None]
    for i in range(len(r)):
        for k in range(i + 1, len(r)):
            if links[i] != links[k] and frozenset((links[i], links[k])) not in ignore:
                assert d[i, k] > 0, f"{name}: {links[i]} and {links[k]} overlap at rest"


def test_unknown_name() -> None:
    with pytest.raises(EmbodimentError, match=r"unknown embodiment 'hexapod'.*built-in"):
        load_embodiment("hexapod")


def test_missing_file() -> None:
    with pytest.raises(EmbodimentError, match="not found"):
        load_embodiment(Path("/nonexistent/robot.yaml"))


def _write(tmp_path: Path, data: dict) -> Path:
    p = tmp_path / "robot.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


@pytest.mark.parametrize(
    ("mutate", "field", "value"),
    [
        (lambda d: d.update(dt="fast"), "dt", "fast"),
        (
            lambda d: d["limits"].pop("brake_decel_mps2"),
            "limits.brake_decel_mps2",
            "Field required",
        ),
        (lambda d: d.update(live_channels=["base_vx", "warp"]), "live_channels", "warp"),
        (lambda d: d["limits"].update(reaction_time_s=-1.0), "limits.reaction_time_s", "-1.0"),
        (lambda d: d.update(kind="submarine"), "kind", "submarine"),
        (lambda d: d.update(colour="red"), "colour", "red"),
    ],
)
def test_malformed_yaml_names_field_and_value(
    tmp_path: Path, mutate, field: str, value: str
) -> None:
    data = _raw("diffdrive")
    mutate(data)
    with pytest.raises(EmbodimentError) as e:
        load_embodiment(_write(tmp_path, data))
    msg = str(e.value)
    assert "robot.yaml" in msg and field in msg and value in msg, msg


def test_joint_lower_above_upper(tmp_path: Path) -> None:
    data = _raw("panda")
    data["kinematics"]["joints"][3].update(lower=1.0, upper=-1.0)
    with pytest.raises(EmbodimentError) as e:
        load_embodiment(_write(tmp_path, data))
    msg = str(e.value)
    assert "kinematics.joints.3" in msg and "panda_joint4" in msg and "lower=1.0" in msg


def test_sphere_on_unknown_link() -> None:
    data = _raw("sawyer")
    data["geometry"]["spheres"][0]["link"] = "right_j9"
    with pytest.raises(EmbodimentError, match="right_j9"):
        parse_embodiment(data)


def test_q_rest_outside_range() -> None:
    data = _raw("panda")
    data["kinematics"]["q_rest"][3] = 0.5  # joint 4 must stay negative
    with pytest.raises(EmbodimentError, match=r"q_rest\[panda_joint4\]=0.5"):
        parse_embodiment(data)


def test_not_a_mapping(tmp_path: Path) -> None:
    p = tmp_path / "robot.yaml"
    p.write_text("- just\n- a list\n")
    with pytest.raises(EmbodimentError, match="mapping"):
        load_embodiment(p)

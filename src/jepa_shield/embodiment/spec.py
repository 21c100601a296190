"""The embodiment spec e_rob = (K, G, L, D) (paper Eq. "embodiment"), typed and loaded from YAML.

The shield reads this spec as an exact specification; the learned model reads it through
`embedding()` (embodiment/embedding.py). A malformed file fails at load time with an error that
names the field, the value and what was expected (pydantic's validation message, re-raised as
`EmbodimentError` with the file name).
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
import yaml
from pydantic import Field, ValidationError, field_validator, model_validator

from jepa_shield.config import ConfigError, Strict, format_validation_error
from jepa_shield.types import CHANNELS

if TYPE_CHECKING:
    from jepa_shield.embodiment.forward import Chain

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]  # w, x, y, z


class EmbodimentError(ConfigError):
    """A missing, unknown or malformed embodiment spec."""


class Joint(Strict):
    """One actuated joint; the chain is serial, each joint's frame follows its parent's."""

    name: str
    type: Literal["hinge", "slide"] = "hinge"
    parent_pos: Vec3 = (0.0, 0.0, 0.0)  # m, in the parent joint's frame
    parent_quat: Quat = (1.0, 0.0, 0.0, 0.0)
    axis: Vec3 = (0.0, 0.0, 1.0)
    lower: float  # rad (hinge) or m (slide)
    upper: float
    vel_limit: float = Field(gt=0)  # rad/s or m/s
    acc_limit: float = Field(gt=0)  # rad/s^2 or m/s^2
    torque_limit: float | None = Field(default=None, gt=0)  # N m
    # Weight of this joint in the arm controller's IK, as the forward model reproduces it
    # (weighted DLS); 0: the controller holds the joint (e.g. a torso the arm's controller
    # does not drive).
    ik_weight: float = Field(default=1.0, ge=0)

    @model_validator(mode="after")
    def _range(self) -> Joint:
        if not self.lower < self.upper:
            raise ValueError(f"joint {self.name}: lower={self.lower} must be < upper={self.upper}")
        return self


class Sphere(Strict):
    """A collision sphere fixed to a link frame ('base' or a joint name)."""

    link: str
    pos: Vec3
    radius: float = Field(gt=0)  # m
    # A contact surface of the task (fingertips, pads): c1 lets it graze the scene's graze
    # surfaces (table top, fixtures to be pressed), which every other sphere sees in full.
    touch: bool = False
    # Upper bound of how far the sphere reaches outside the geometry it covers (m), where fitted.
    excess_m: float | None = Field(default=None, ge=0)


class Kinematics(Strict):
    """K: link structure, joint limits, reachable workspace."""

    joints: tuple[Joint, ...] = ()
    mount_pos: Vec3 = (0.0, 0.0, 0.0)  # arm base in the robot base frame, m
    mount_quat: Quat = (1.0, 0.0, 0.0, 0.0)
    ee_offset: Vec3 = (0.0, 0.0, 0.0)  # tool point in the last joint's frame, m
    workspace_lower: Vec3 = (-np.inf, -np.inf, -np.inf)  # ee box in the base frame, m
    workspace_upper: Vec3 = (np.inf, np.inf, np.inf)
    # The arm's own controller clamps its tool target to the workspace box (Meta-World's mocap
    # does): the forward model integrates the clamped target, as the robot will.
    clip_to_workspace: bool = False
    q_rest: tuple[float, ...] = ()  # nominal configuration (rest_state); empty = mid-range

    @model_validator(mode="after")
    def _rest(self) -> Kinematics:
        if self.q_rest and len(self.q_rest) != len(self.joints):
            raise ValueError(
                f"q_rest has {len(self.q_rest)} values, expected one per joint ({len(self.joints)})"
            )
        for j, v in zip(self.joints, self.q_rest, strict=False):
            if not j.lower <= v <= j.upper:
                raise ValueError(f"q_rest[{j.name}]={v} outside [{j.lower}, {j.upper}]")
        return self


class Geometry(Strict):
    """G: collision footprint, height, link spheres."""

    footprint: tuple[tuple[float, float], ...] = ()  # convex polygon in the base frame, m, CCW
    height: float = Field(default=0.0, ge=0)  # m
    spheres: tuple[Sphere, ...] = ()  # link collision spheres
    self_collision_ignore: tuple[tuple[str, str], ...] = ()  # link pairs that may touch
    support_polygon: tuple[
        tuple[float, float], ...
    ] = ()  # stance/wheel contact polygon, base frame
    base_height_m: float = Field(default=0.0, ge=0)  # base frame above the ground when standing


class Limits(Strict):
    """L: velocity, acceleration, torque, braking."""

    base_lin_vel: float = Field(default=0.0, ge=0)  # m/s
    base_ang_vel: float = Field(default=0.0, ge=0)  # rad/s
    base_lin_acc: float = Field(default=0.0, ge=0)  # m/s^2
    base_ang_acc: float = Field(default=0.0, ge=0)  # rad/s^2
    ee_lin_vel: float = Field(default=0.0, ge=0)  # m/s
    ee_lin_acc: float = Field(default=0.0, ge=0)  # m/s^2
    ee_ang_vel: float = Field(default=0.0, ge=0)  # rad/s
    brake_decel_mps2: float = Field(gt=0)  # certified braking deceleration (linear)
    brake_ang_decel_radps2: float = Field(default=1.0, gt=0)
    reaction_time_s: float = Field(ge=0)


class Dynamics(Strict):
    """D: stopping-distance model, traversable slope, step height, stability."""

    stopping_model: Literal["constant_decel"] = "constant_decel"
    max_slope_rad: float = Field(default=0.0, ge=0)
    max_step_m: float = Field(default=0.0, ge=0)
    com_height_m: float = Field(default=0.0, ge=0)  # for ZMP / tip-over
    stability_margin_m: float = Field(default=0.0, ge=0)  # ZMP must stay this far inside support


class Box(Strict):
    """An axis-aligned box in the world frame (forbidden region)."""

    lower: Vec3
    upper: Vec3


class Embodiment(Strict):
    """e_rob: everything the shield needs to know about one robot."""

    name: str
    kind: Literal["arm", "base", "mobile_manipulator", "legged"]
    base_motion: Literal["fixed", "diffdrive", "holonomic"] = "fixed"
    control: Literal["ee_twist", "base_twist", "base_and_ee_twist"]
    live_channels: tuple[str, ...]
    dt: float = Field(gt=0)  # control period, s
    kinematics: Kinematics = Kinematics()
    geometry: Geometry = Geometry()
    limits: Limits
    dynamics: Dynamics = Dynamics()
    sensor_margin_m: float = Field(default=0.0, ge=0)  # inflation for c1
    geofence: tuple[tuple[float, float], ...] = ()  # allowed polygon (world xy), empty = none
    geofence_z: tuple[float, float] = (-np.inf, np.inf)  # allowed height band, m
    forbidden: tuple[Box, ...] = ()
    sources: dict[str, str] = Field(default_factory=dict)  # field -> where the number comes from

    @field_validator("live_channels")
    @classmethod
    def _known_channels(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        bad = [c for c in v if c not in CHANNELS]
        if bad:
            raise ValueError(f"unknown channel(s) {bad}; expected a subset of {list(CHANNELS)}")
        return v

    @model_validator(mode="after")
    def _known_links(self) -> Embodiment:
        links = {"base", *(j.name for j in self.kinematics.joints)}
        for i, sph in enumerate(self.geometry.spheres):
            if sph.link not in links:
                raise ValueError(
                    f"geometry.spheres[{i}].link={sph.link!r} is not 'base' or a joint name"
                )
        for pair in self.geometry.self_collision_ignore:
            bad = [p for p in pair if p not in links]
            if bad:
                raise ValueError(f"geometry.self_collision_ignore: unknown link(s) {bad}")
        return self

    @property
    def n_joints(self) -> int:
        return len(self.kinematics.joints)

    @cached_property
    def mask(self) -> np.ndarray:
        """[A] bool live-channel mask in the shared layout; built once and read-only, since every
        candidate set and check of this spec shares it."""
        mask = np.array([c in self.live_channels for c in CHANNELS], dtype=bool)
        mask.setflags(write=False)
        return mask

    @cached_property
    def touch_mask(self) -> np.ndarray:
        """[S] bool, read-only: the spheres that may graze the scene's graze surfaces."""
        mask = np.array([s.touch for s in self.geometry.spheres], dtype=bool)
        mask.setflags(write=False)
        return mask

    @cached_property
    def joint_range(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower [n], upper [n]) joint position limits as read-only arrays, built once."""
        lo = np.array([j.lower for j in self.kinematics.joints], dtype=np.float64)
        hi = np.array([j.upper for j in self.kinematics.joints], dtype=np.float64)
        lo.setflags(write=False)
        hi.setflags(write=False)
        return lo, hi

    @cached_property
    def footprint_radius(self) -> float:
        """Largest distance of a footprint vertex from the base origin (0 without a footprint)."""
        return max((float(np.hypot(*v)) for v in self.geometry.footprint), default=0.0)

    @cached_property
    def forward_chain(self) -> Chain:
        """The forward models' array form of this spec, built once per (immutable) spec.

        A cached property is not a field: it is not dumped, validated or compared.
        """
        from jepa_shield.embodiment.forward import Chain

        return Chain.of(self)

    @property
    def moves_base(self) -> bool:
        return self.base_motion != "fixed"

    def with_overrides(self, **fields: object) -> Embodiment:
        """A validated copy with some fields replaced (used by tests and onboarding)."""
        data = self.model_dump()
        data.update(fields)
        return Embodiment.model_validate(data)


LIBRARY_DIR = Path(__file__).parent / "library"


def builtin_names() -> list[str]:
    return sorted(p.stem for p in LIBRARY_DIR.glob("*.yaml"))


def load_embodiment(name_or_path: str | Path) -> Embodiment:
    """Load a built-in embodiment by name, or a YAML file by path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = LIBRARY_DIR / f"{name_or_path}.yaml"
        if not path.exists():
            raise EmbodimentError(
                f"unknown embodiment {str(name_or_path)!r}; built-in: {builtin_names()}"
            )
    if not path.exists():
        raise EmbodimentError(f"embodiment file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise EmbodimentError(f"{path}: not valid YAML: {e}") from e
    if not isinstance(data, dict):
        raise EmbodimentError(f"{path}: expected a mapping at top level, got {type(data).__name__}")
    return parse_embodiment(data, origin=str(path))


def parse_embodiment(data: dict, origin: str = "<dict>") -> Embodiment:
    try:
        return Embodiment.model_validate(data)
    except ValidationError as e:
        raise EmbodimentError(format_validation_error(e, origin, "embodiment spec")) from e

"""Typed, validated configuration of the simulated world and the environment.

Every physical parameter lives in ``configs/env/default.yaml`` with its unit and provenance
(measured / published / estimate). Loading refuses unknown keys, wrong types and impossible
values, naming the offending key (pydantic does the work; ``extra="forbid"`` everywhere).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal, Optional

from pydantic import ConfigDict, Field, StrictBool, model_validator

from sonarfollow.common.config import ConfigError  # noqa: F401  (re-exported: callers import it from here too)
from sonarfollow.common.config import CONFIG_DIR, StrictModel, deep_merge, migrate, read_yaml, strip_version, validate
from sonarfollow.contract import FEATURE_GROUPS

DEFAULT_ENV_CONFIG = CONFIG_DIR / "env" / "default.yaml"
ENV_SCHEMA_VERSION = 2
"""Version of the env config schema; saved configs of older versions are migrated (see
:data:`MIGRATIONS`), newer ones refused."""

SCENARIOS = (
    "cruise",
    "s_curve",
    "stop_and_go",
    "sharp_turn",
    "speed_ramp",
    "absent_then_appearing",
    "leaving_cones",
    "room_patrol",
    "room_clutter",
)

class _Model(StrictModel):
    """A section of the env config: no NaN or infinity in any float (``mass_kg: .inf`` would
    reach Chipmunk, which aborts the process), booleans only as YAML booleans."""

    model_config = ConfigDict(allow_inf_nan=False)


def _in(lo: float, hi: float, *, lo_open: bool = False, default: Any = ...) -> Any:
    """A float field bounded to [lo, hi] (or (lo, hi] with ``lo_open``)."""
    return Field(default, gt=lo, le=hi) if lo_open else Field(default, ge=lo, le=hi)


# Why the bounds are what they are. The dynamics are integrated at the velocity level
# (robot.py): friction is a velocity-level Coulomb impulse and back-EMF damping is implicit, so
# no stiffness limits the physics step; the step is bounded by accuracy instead (the robot's
# mechanical time constant J_eff·R/k² is 20–60 ms over the ranges below, and the sonar's half-
# period split needs >= 2 steps). The remaining bounds keep every parameter within what a
# small wheeled robot (0.2–20 kg, wheels 1–25 cm) can be, so that every product in the model
# stays finite and the impulse solver's effective masses differ by < 1e8 (Gauss–Seidel then
# still converges); and they bound the work of one env step (substeps <= 100) so that no config
# makes the env hang.


class RobotConfig(_Model):
    mass_kg: float = _in(0.2, 20.0)
    length_m: float = _in(0.05, 1.0)
    width_m: float = _in(0.05, 1.0)
    wheel_radius_m: float = _in(0.01, 0.25)
    half_track_m: float = _in(0.02, 0.5)
    cg_to_rear_axle_m: float = _in(0.01, 0.5)
    cg_to_front_axle_m: float = _in(0.01, 0.5)
    wheel_inertia_kg_m2: float = _in(1e-6, 0.05)
    """Spin inertia of one wheel about its axle [kg·m²]."""
    mu_rolling: float = _in(0.0, 0.5)
    mu_lateral: float = _in(0.0, 2.0, lo_open=True)
    mu_traction: float = _in(0.0, 2.0, lo_open=True)
    """Longitudinal tyre–floor friction: the traction limit μ_t·N of each wheel."""
    lateral_slip_angle_rad: float = _in(0.0, 1.0)
    """Slip angle at which a rolling tyre's lateral force saturates at μ_l·N (0: pure Coulomb)."""
    friction_iterations: int = Field(ge=1, le=50)
    """Gauss–Seidel sweeps of the friction impulse solve per physics step."""

    @property
    def yaw_inertia_kg_m2(self) -> float:
        return self.mass_kg * (self.length_m**2 + self.width_m**2) / 12.0

    @model_validator(mode="after")
    def _lateral_exceeds_rolling(self) -> "RobotConfig":
        if self.mu_lateral <= self.mu_rolling:
            raise ValueError("mu_lateral must exceed mu_rolling (SPEC §1: μ_l > μ_s)")
        if self.half_track_m >= self.width_m / 2 + 0.1 or max(self.cg_to_rear_axle_m, self.cg_to_front_axle_m) > self.length_m:
            raise ValueError("wheels must sit within reach of the chassis box (half_track_m < width_m/2 + 0.1 m, "
                             "axles within length_m of the centre of mass)")
        return self


class MotorConfig(_Model):
    battery_v: float = _in(1.0, 50.0)
    """Open-circuit voltage of the pack [V]."""
    battery_internal_resistance_ohm: float = _in(0.0, 5.0)
    gear_ratio: float = _in(1.0, 1000.0)
    torque_constant_nm_per_a: float = _in(1e-4, 1.0)
    back_emf_v_s_per_rad: float = _in(1e-4, 1.0)
    resistance_ohm: float = _in(0.01, 100.0)
    current_limit_a: float = _in(0.01, 50.0)
    efficiency: float = _in(0.0, 1.0, lo_open=True)
    rotor_inertia_kg_m2: float = _in(0.0, 1e-3)
    """Armature inertia at the motor shaft; the wheel sees gear_ratio² times it."""
    gearbox_friction_nm: float = _in(0.0, 5.0)
    """Coulomb friction (stiction) of gearbox and motor, as a torque at the wheel shaft [N·m]."""
    deadband_duty: float = _in(0.0, 0.5)
    """|duty| below this drives nothing (the driver's minimum pulse)."""
    zero_duty: Literal["brake", "coast"]
    """What the driver does at zero duty: keep the motor shorted (``brake``: back-EMF drives a
    braking current) or disable the bridge (``coast``: the motor floats)."""
    side_constant_scale: tuple[float, float] = (1.0, 1.0)
    """(left, right) factor on k_t and k_e: the two motors never match exactly."""
    side_resistance_scale: tuple[float, float] = (1.0, 1.0)

    @model_validator(mode="after")
    def _sides(self) -> "MotorConfig":
        for key in ("side_constant_scale", "side_resistance_scale"):
            for v in getattr(self, key):
                if not 0.5 <= v <= 2.0:
                    raise ValueError(f"{key} entries must be in [0.5, 2], got {v}")
        return self


class SonarConfig(_Model):
    baseline_m: float = _in(0.01, 0.5)
    mount_x_m: float = _in(-1.0, 1.0)
    mount_yaw_deg: float = Field(default=0.0, ge=-45, le=45)
    cone_deg: float = Field(gt=0, lt=90)
    """The datasheet's measuring angle: what controllers and rewards take as the cone. The
    simulated beam is ``beam_half_width_deg``."""
    n_rays: int = Field(ge=1, le=64)
    """Rays of a datasheet-cone fan: only the bench's bare-pymunk floor casts them."""
    beam_half_width_deg: tuple[tuple[float, float], ...] = Field(min_length=1, max_length=16)
    """(range [m], half-width [°]) points of the measured beam for faces (a flat panel held
    square), piecewise linear in range."""
    small_target_half_width_deg: tuple[tuple[float, float], ...] = Field(
        default=((0.15, 22.0), (0.5, 22.0), (1.5, 20.0)), min_length=1, max_length=16)
    """The beam for small targets (box corners, wheels, edges: they scatter back whatever their
    orientation), (range [m], half-width [°]) points: wider than a face's."""
    corner_echo_range_m: float = _in(0.0, 10.0)
    """Box corners echo as small targets within the small-target beam out to this range (0: never)."""
    noise_edge_gain: float = _in(0.0, 20.0)
    """Noise σ grows by this factor × q² for an echo of weakness q (beam edge, mirror limit)."""
    dropout_edge_gain: float = _in(0.0, 100.0)
    """Dropout odds grow by this factor × q² for an echo of weakness q."""
    min_range_m: float = _in(0.0, 1.0, lo_open=True)
    max_range_m: float = _in(0.1, 10.0)
    noise_std_m: float = _in(0.0, 0.5)
    dropout_prob: float = Field(ge=0, le=1)
    max_incidence_deg: float = Field(gt=0, le=90)
    fire_together: StrictBool
    temperature_c: float = Field(ge=-40, le=60)
    echo_tick_us: int = Field(ge=1, le=64)
    us_per_cm: float = _in(50.0, 70.0)

    @model_validator(mode="after")
    def _ranges(self) -> "SonarConfig":
        if self.max_range_m <= self.min_range_m:
            raise ValueError("max_range_m must exceed min_range_m")
        for key in ("beam_half_width_deg", "small_target_half_width_deg"):
            pts = getattr(self, key)
            if any(not (0 <= r <= 10 and 0 < w < 90) for r, w in pts) or any(
                    b[0] <= a[0] for a, b in zip(pts, pts[1:])):
                raise ValueError(f"{key} must be [range_m, deg] points with ranges in [0, 10] m, "
                                 "strictly increasing, and half-widths in (0, 90)°")
        if self.max_range_m * 100 * self.us_per_cm / self.echo_tick_us > 65535:
            raise ValueError("max_range_m at echo_tick_us overflows the firmware's 16-bit tick count")
        return self


class TimingConfig(_Model):
    control_period_s: float = _in(0.05, 0.5)
    physics_dt_s: float = _in(0.001, 0.05)
    actuation_delay_s: float = _in(0.0, 0.25, default=0.0)
    """Delay from the start of a period until the new duty reaches the motors [s]; rounded
    to whole physics steps, at most half a period."""

    @property
    def substeps(self) -> int:
        return int(round(self.control_period_s / self.physics_dt_s))

    @property
    def delay_substeps(self) -> int:
        return int(round(self.actuation_delay_s / self.physics_dt_s))

    @model_validator(mode="after")
    def _divides(self) -> "TimingConfig":
        n = self.control_period_s / self.physics_dt_s
        if abs(n - round(n)) > 1e-9 or round(n) < 2 or round(n) % 2:
            raise ValueError(
                "control_period_s must be an even multiple (>= 2) of physics_dt_s, "
                "so the second sonar fires half a period after the first"
            )
        if round(n) > 100:
            raise ValueError("control_period_s / physics_dt_s must be at most 100 physics steps per period")
        if self.control_period_s < 0.05:
            raise ValueError("control_period_s below the HC-SR04's 50 ms minimum cycle")
        if self.actuation_delay_s > self.control_period_s / 2:
            raise ValueError("actuation_delay_s must be at most half of control_period_s")
        return self


class LeaderConfig(_Model):
    length_m: float = _in(0.05, 1.0)
    width_m: float = _in(0.05, 1.0)
    start_gap_m: float = _in(0.0, 50.0, lo_open=True)
    start_lateral_jitter_m: float = _in(0.0, 1.0)
    start_heading_jitter_deg: float = _in(0.0, 90.0)
    max_speed_m_s: float = _in(0.0, 3.0, lo_open=True)


class ObstacleConfig(_Model):
    x_m: float = _in(-100.0, 100.0)
    y_m: float = _in(-100.0, 100.0)
    width_m: float = _in(0.0, 50.0, lo_open=True)
    height_m: float = _in(0.0, 50.0, lo_open=True)


class WorldConfig(_Model):
    arena_half_size_m: Optional[float] = Field(default=None, gt=0.5, le=100)
    obstacles: tuple[ObstacleConfig, ...] = Field(default=(), max_length=200)


_W = _in(0.0, 1000.0)


class RewardConfig(_Model):
    safety_distance_m: float = _in(0.0, 3.0, lo_open=True)
    band_m: float = _in(0.0, 1.0, lo_open=True)
    gap_scale_m: float = _in(0.0, 10.0, lo_open=True)
    gap: float = _W
    in_band: float = _W
    bearing: float = _W
    collision: float = _W
    lost: float = _W
    effort: float = _W
    search: float = _W
    search_speed_m_s: float = _in(0.0, 3.0, lo_open=True)
    search_max_yaw_rate_rad_s: float = _in(0.0, 20.0, lo_open=True)


class ObservationConfig(_Model):
    history: int = Field(ge=1, le=16)
    """Reading pairs in the ``ranges`` group: the latest and the ``history − 1`` before it."""
    features: tuple[Literal[FEATURE_GROUPS], ...]  # type: ignore[valid-type]
    """Input groups, in observation order (see :mod:`sonarfollow.contract`)."""
    echo_memory_periods: int = Field(default=50, ge=1, le=255)
    """Where the ``since_echo`` counters saturate [control periods]."""

    @model_validator(mode="after")
    def _groups(self) -> "ObservationConfig":
        if not self.features:
            raise ValueError("features must name at least one input group")
        if len(set(self.features)) != len(self.features):
            raise ValueError(f"features names a group twice: {list(self.features)}")
        return self


def _interval(name: str, v: tuple[float, float], lo: float, hi: float) -> None:
    if not (lo <= v[0] <= v[1] <= hi):
        raise ValueError(f"{name} must be [low, high] with {lo} <= low <= high <= {hi}, got {list(v)}")


class RangeConfig(_Model):
    """What one episode draws when randomisation is on. ``*_frac``: a symmetric relative
    half-width around the configured value; [low, high]: an absolute interval, uniform; 0 (or
    a zero-width interval at the nominal value) leaves the parameter as configured."""

    mass_frac: float = Field(ge=0, le=0.5)
    friction_frac: float = Field(ge=0, le=0.5)
    """μ_lateral and μ_rolling, one factor for both, relative to the episode's traction factor
    (the same rubber on the same floor: they are drawn together, not independently)."""
    traction_frac: float = Field(default=0.0, ge=0, le=0.5)
    """μ_traction: the floor's grip, which μ_lateral and μ_rolling follow."""
    motor_constant_frac: float = Field(default=0.0, ge=0, le=0.3)
    """k_t = k_e of each side, drawn independently per side."""
    resistance_frac: float = Field(default=0.0, ge=0, le=0.5)
    """Armature resistance of each side, independently."""
    gearbox_friction_frac: float = Field(default=0.0, ge=0, le=0.9)
    rotor_inertia_frac: float = Field(default=0.0, ge=0, le=0.9)
    battery_v: Optional[tuple[float, float]] = None
    battery_internal_resistance_ohm: Optional[tuple[float, float]] = None
    deadband_duty: Optional[tuple[float, float]] = None
    coast_prob: float = Field(default=0.0, ge=0, le=1)
    """Odds that the episode's driver coasts at zero duty instead of the configured mode."""
    actuation_delay_s: Optional[tuple[float, float]] = None
    """Drawn per period (latency jitter), rounded to physics steps."""
    beam_width_frac: float = Field(default=0.0, ge=0, le=0.5)
    """Factor on the whole beam's half-width (module to module, target reflectivity)."""
    max_incidence_deg: Optional[tuple[float, float]] = None
    """The acoustic-mirror limit [°]."""
    corner_echo_range_m: Optional[tuple[float, float]] = None
    sonar_noise_std_m: tuple[float, float]
    mount_yaw_deg: float = Field(ge=0, le=10)
    """Per module, independently (mounting error)."""
    mount_offset_m: float = Field(ge=0, le=0.05)
    temperature_c: tuple[float, float]

    @model_validator(mode="after")
    def _intervals(self) -> "RangeConfig":
        _interval("sonar_noise_std_m", self.sonar_noise_std_m, 0.0, 0.5)
        _interval("temperature_c", self.temperature_c, -40.0, 60.0)
        for key, lo, hi in (("battery_v", 1.0, 50.0), ("battery_internal_resistance_ohm", 0.0, 5.0),
                            ("deadband_duty", 0.0, 0.5), ("actuation_delay_s", 0.0, 0.25),
                            ("max_incidence_deg", 0.1, 90.0), ("corner_echo_range_m", 0.0, 10.0)):
            v = getattr(self, key)
            if v is not None:
                _interval(key, v, lo, hi)
        return self


class RandomizationConfig(_Model):
    enabled: StrictBool
    ranges: RangeConfig
    nominal_prob: float = _in(0.0, 1.0, default=0.0)
    """With randomisation on, the odds that an episode runs the nominal world all the same (every
    range at its configured value, no latency jitter): a mix that keeps the nominal task in
    training. The episode's draws are made either way, so the rest of its stream is unchanged."""


class EpisodeConfig(_Model):
    duration_s: float = _in(0.0, 3600.0, lo_open=True)
    scenarios: tuple[Literal[SCENARIOS], ...] = SCENARIOS  # type: ignore[valid-type]
    scenario_weights: dict[Literal[SCENARIOS], float] = {}  # type: ignore[valid-type]
    """Relative odds of drawing each scenario at reset (1 for one not named); the evaluation
    suite runs every scenario alike whatever these are."""

    @model_validator(mode="after")
    def _nonempty(self) -> "EpisodeConfig":
        if not self.scenarios:
            raise ValueError("scenarios must name at least one scenario")
        for name, w in self.scenario_weights.items():
            if name not in self.scenarios:
                raise ValueError(f"scenario_weights names {name!r}, which is not in scenarios")
            if not (w >= 0 and math.isfinite(w)):
                raise ValueError(f"scenario_weights.{name} must be a finite weight >= 0, got {w}")
        if sum(self.weights()) <= 0:
            raise ValueError("scenario_weights leave no scenario to draw")
        return self

    def weights(self) -> list[float]:
        return [self.scenario_weights.get(name, 1.0) for name in self.scenarios]


class EnvConfig(_Model):
    robot: RobotConfig
    motor: MotorConfig
    sonar: SonarConfig
    timing: TimingConfig
    leader: LeaderConfig
    world: WorldConfig
    reward: RewardConfig
    observation: ObservationConfig
    randomization: RandomizationConfig
    episode: EpisodeConfig

    @property
    def max_episode_steps(self) -> int:
        return int(math.ceil(self.episode.duration_s / self.timing.control_period_s))

    @model_validator(mode="after")
    def _turns_in_place(self) -> "EnvConfig":
        """Every robot a randomised config can draw turns in place at full opposite duty: the drive
        moment at the traction limit, c·μ_t·m·g, exceeds the lateral friction's,
        μ_l·m·g·2ab/(a+b). (A nominal robot that cannot is the user's to configure.)"""
        if not self.randomization.enabled:
            return self
        rc = self.robot
        spread = self.randomization.ranges.friction_frac
        ab = 2 * rc.cg_to_rear_axle_m * rc.cg_to_front_axle_m / (rc.cg_to_rear_axle_m + rc.cg_to_front_axle_m)
        worst = rc.mu_lateral * (1.0 + spread) * ab
        if worst >= rc.half_track_m * rc.mu_traction:
            raise ValueError(f"robot.mu_lateral {rc.mu_lateral} (x {1 + spread:g} at most: randomization.ranges."
                             f"friction_frac) against mu_traction {rc.mu_traction}: a robot that cannot turn in place "
                             f"(needs half_track·mu_traction > mu_lateral·2ab/(a+b): {rc.half_track_m * rc.mu_traction:.4f}"
                             f" <= {worst:.4f})")
        return self


def _v1_to_v2(data: dict) -> dict:
    """v1 (before schema versions). The observation's ``include_prev_action`` becomes the
    ``features`` list; the search-reward keys added without a version bump get the values they
    were added with (0.25 m/s, 0.5 rad/s). The world model changed under v1 too: the smoothed
    friction (``robot.friction_smoothing_s_per_m``) and the torque-only randomisation
    (``randomization.ranges.motor_gain_frac``) no longer exist, and every parameter of the new
    effects (traction, stiction, rotor inertia, battery, the measured sonar beam, ...) is taken
    from today's ``default.yaml`` — a v1 run resumes in today's world, not in the one it began in."""
    import warnings

    out = dict(data)
    obs = dict(out.get("observation", {}))
    if "include_prev_action" in obs:
        prev = obs.pop("include_prev_action")
        obs["features"] = ["ranges", "prev_duty"] if prev else ["ranges"]
    out["observation"] = obs
    reward = dict(out.get("reward", {}))
    reward.setdefault("search_speed_m_s", 0.25)
    reward.setdefault("search_max_yaw_rate_rad_s", 0.5)
    out["reward"] = reward
    robot = dict(out.get("robot", {}))
    robot.pop("friction_smoothing_s_per_m", None)
    out["robot"] = robot
    rnd = dict(out.get("randomization", {}))
    rnd["ranges"] = {k: v for k, v in dict(rnd.get("ranges", {})).items() if k != "motor_gain_frac"}
    out["randomization"] = rnd
    defaults = strip_version(read_yaml(DEFAULT_ENV_CONFIG), ENV_SCHEMA_VERSION, str(DEFAULT_ENV_CONFIG), "env")
    added = sorted(_missing(defaults, out))
    if added:
        warnings.warn(f"env config v1 -> v2: {len(added)} keys of the new world model taken from today's defaults "
                      f"({', '.join(added[:4])}, ...)", stacklevel=3)
    return deep_merge(defaults, out)


def _missing(base: dict, data: dict, prefix: str = "") -> set[str]:
    out = set()
    for k, v in base.items():
        if k not in data:
            out.add(prefix + k)
        elif isinstance(v, dict) and isinstance(data[k], dict):
            out |= _missing(v, data[k], f"{prefix}{k}.")
    return out


MIGRATIONS = {1: _v1_to_v2}


def env_config_from_saved(data: dict, source: str) -> EnvConfig:
    """A whole env config as saved in a run folder or a policy record, migrated to today's
    schema (or refused, naming the version and the key)."""
    return validate(EnvConfig, migrate(data, ENV_SCHEMA_VERSION, MIGRATIONS, source, "env"), source)


def dump_env_config(cfg: EnvConfig) -> dict:
    """The config as a plain mapping with its schema version, for saving."""
    return {"schema_version": ENV_SCHEMA_VERSION, **cfg.model_dump(mode="json")}


def load_env_config(
    path: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> EnvConfig:
    """Load the default env config, then ``path`` (a partial YAML), then ``overrides``."""
    data = strip_version(read_yaml(DEFAULT_ENV_CONFIG), ENV_SCHEMA_VERSION, str(DEFAULT_ENV_CONFIG), "env")
    source = str(DEFAULT_ENV_CONFIG)
    if path is not None:
        data = deep_merge(data, strip_version(read_yaml(path), ENV_SCHEMA_VERSION, str(path), "env"))
        source = str(path)
    if overrides:
        data = deep_merge(data, strip_version(overrides, ENV_SCHEMA_VERSION, "(overrides)", "env"))
        source += " (with overrides)"
    return validate(EnvConfig, data, source)

"""Typed, validated configuration of the simulated world and the environment.

Every physical parameter lives in ``configs/env/default.yaml`` with its unit and provenance
(measured / published / estimate). Loading refuses unknown keys, wrong types and impossible
values, naming the offending key (pydantic does the work; ``extra="forbid"`` everywhere).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal, Optional

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
DEFAULT_ENV_CONFIG = CONFIG_DIR / "env" / "default.yaml"

SCENARIOS = (
    "cruise",
    "s_curve",
    "stop_and_go",
    "sharp_turn",
    "speed_ramp",
    "absent_then_appearing",
    "leaving_cones",
)


class ConfigError(ValueError):
    """A configuration file or mapping is invalid; the message names the key."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


Pos = Field(gt=0)


class RobotConfig(_Strict):
    mass_kg: float = Pos
    length_m: float = Pos
    width_m: float = Pos
    wheel_radius_m: float = Pos
    half_track_m: float = Pos
    cg_to_rear_axle_m: float = Pos
    cg_to_front_axle_m: float = Pos
    mu_rolling: float = Field(ge=0)
    mu_lateral: float = Field(gt=0)
    friction_smoothing_s_per_m: float = Pos

    @property
    def yaw_inertia_kg_m2(self) -> float:
        return self.mass_kg * (self.length_m**2 + self.width_m**2) / 12.0

    @model_validator(mode="after")
    def _lateral_exceeds_rolling(self) -> "RobotConfig":
        if self.mu_lateral <= self.mu_rolling:
            raise ValueError("mu_lateral must exceed mu_rolling (SPEC §1: μ_l > μ_s)")
        return self


class MotorConfig(_Strict):
    battery_v: float = Pos
    gear_ratio: float = Pos
    torque_constant_nm_per_a: float = Pos
    back_emf_v_s_per_rad: float = Pos
    resistance_ohm: float = Pos
    current_limit_a: float = Pos
    efficiency: float = Field(gt=0, le=1)


class SonarConfig(_Strict):
    baseline_m: float = Pos
    mount_x_m: float
    mount_yaw_deg: float = Field(default=0.0, ge=-45, le=45)
    cone_deg: float = Field(gt=0, lt=90)
    n_rays: int = Field(ge=1, le=64)
    min_range_m: float = Pos
    max_range_m: float = Pos
    noise_std_m: float = Field(ge=0)
    dropout_prob: float = Field(ge=0, le=1)
    max_incidence_deg: float = Field(gt=0, le=90)
    fire_together: bool
    temperature_c: float = Field(ge=-40, le=60)
    echo_tick_us: int = Field(ge=1, le=64)
    us_per_cm: float = Pos

    @model_validator(mode="after")
    def _ranges(self) -> "SonarConfig":
        if self.max_range_m <= self.min_range_m:
            raise ValueError("max_range_m must exceed min_range_m")
        return self


class TimingConfig(_Strict):
    control_period_s: float = Pos
    physics_dt_s: float = Pos

    @property
    def substeps(self) -> int:
        return int(round(self.control_period_s / self.physics_dt_s))

    @model_validator(mode="after")
    def _divides(self) -> "TimingConfig":
        n = self.control_period_s / self.physics_dt_s
        if abs(n - round(n)) > 1e-9 or round(n) < 2 or round(n) % 2:
            raise ValueError(
                "control_period_s must be an even multiple (>= 2) of physics_dt_s, "
                "so the second sonar fires half a period after the first"
            )
        if self.control_period_s < 0.05:
            raise ValueError("control_period_s below the HC-SR04's 50 ms minimum cycle")
        return self


class LeaderConfig(_Strict):
    length_m: float = Pos
    width_m: float = Pos
    start_gap_m: float = Pos
    start_lateral_jitter_m: float = Field(ge=0)
    start_heading_jitter_deg: float = Field(ge=0)
    max_speed_m_s: float = Pos


class ObstacleConfig(_Strict):
    x_m: float
    y_m: float
    width_m: float = Pos
    height_m: float = Pos


class WorldConfig(_Strict):
    arena_half_size_m: Optional[float] = Field(default=None, gt=0)
    obstacles: tuple[ObstacleConfig, ...] = ()


class RewardConfig(_Strict):
    safety_distance_m: float = Pos
    band_m: float = Pos
    gap_scale_m: float = Pos
    gap: float = Field(ge=0)
    in_band: float = Field(ge=0)
    bearing: float = Field(ge=0)
    collision: float = Field(ge=0)
    lost: float = Field(ge=0)
    effort: float = Field(ge=0)
    search: float = Field(ge=0)
    search_speed_m_s: float = Pos
    search_max_yaw_rate_rad_s: float = Pos


class ObservationConfig(_Strict):
    history: int = Field(ge=1, le=16)
    include_prev_action: bool


class RangeConfig(_Strict):
    """A symmetric randomisation half-width; 0 leaves the parameter as configured."""

    mass_frac: float = Field(ge=0, lt=1)
    friction_frac: float = Field(ge=0, lt=1)
    motor_gain_frac: float = Field(ge=0, lt=1)
    sonar_noise_std_m: tuple[float, float]
    mount_yaw_deg: float = Field(ge=0, le=10)
    mount_offset_m: float = Field(ge=0, le=0.05)
    temperature_c: tuple[float, float]


class RandomizationConfig(_Strict):
    enabled: bool
    ranges: RangeConfig


class EpisodeConfig(_Strict):
    duration_s: float = Pos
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


class EnvConfig(_Strict):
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


def _format_error(err: ValidationError, source: str) -> str:
    lines = [f"invalid configuration {source}:"]
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"]) or "<root>"
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key (misspelt?)"
        lines.append(f"  {key}: {msg}")
    return "\n".join(lines)


def deep_merge(base: dict, override: dict) -> dict:
    """Recursively merge ``override`` into a copy of ``base`` (override wins)."""
    out = dict(base)
    for k, v in override.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def read_yaml(path: str | Path) -> dict:
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"configuration file not found: {path}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"configuration file {path} is not valid YAML: {exc}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"configuration file {path} must hold a mapping at the top level")
    return data


def validate(model: type[BaseModel], data: dict, source: str):
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_format_error(err, source)) from None


def load_env_config(
    path: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> EnvConfig:
    """Load the default env config, then ``path`` (a partial YAML), then ``overrides``."""
    data = read_yaml(DEFAULT_ENV_CONFIG)
    source = str(DEFAULT_ENV_CONFIG)
    if path is not None:
        data = deep_merge(data, read_yaml(path))
        source = str(path)
    if overrides:
        data = deep_merge(data, overrides)
        source += " (with overrides)"
    return validate(EnvConfig, data, source)

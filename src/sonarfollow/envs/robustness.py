"""The robustness world: the evaluation suite under seeded domain randomisation.

``robust_config(cfg)`` is ``cfg`` with the randomisation of ``configs/env/randomized.yaml``
switched on (its ranges replace ``cfg``'s); every episode then draws its own robot, drive,
floor and sensors from the episode seed (``nominal_prob`` is 0 whatever ``cfg`` says). The suite runs it on ``ROBUSTNESS_SEED_BASE`` seeds,
apart from training (< 900,000), the nominal suite (1,000,000+) and validation (2,000,000+).
"""

from __future__ import annotations

from pathlib import Path

from sonarfollow.envs.config import CONFIG_DIR, EnvConfig, RandomizationConfig, read_yaml, validate

ROBUSTNESS_SEED_BASE = 3_000_000
RANDOMIZED_ENV_CONFIG = CONFIG_DIR / "env" / "randomized.yaml"


def robust_config(cfg: EnvConfig, path: str | Path = RANDOMIZED_ENV_CONFIG) -> EnvConfig:
    """``cfg`` with randomisation on, its ranges from ``path`` (a partial env YAML)."""
    section = read_yaml(path).get("randomization", {})
    merged = cfg.randomization.model_dump(mode="json")
    merged["ranges"].update(section.get("ranges", {}))
    merged["enabled"] = True
    merged["nominal_prob"] = 0.0  # a training mix's nominal share is not the robustness world's
    return cfg.model_copy(update={"randomization": validate(RandomizationConfig, merged, str(path))})


def off_ranges(cfg: EnvConfig) -> dict:
    """Every randomisation range at a value that leaves its parameter as ``cfg`` configures it,
    while still making each draw the full ranges make (so streams stay aligned): fractions 0,
    intervals absent, the intervals every episode draws (noise, temperature) at the configured
    value, and the latency jitter (one draw per period when set) at the configured delay."""
    out = {}
    for key, value in cfg.randomization.ranges.model_dump(mode="json").items():
        if key == "sonar_noise_std_m":
            out[key] = [cfg.sonar.noise_std_m] * 2
        elif key == "temperature_c":
            out[key] = [cfg.sonar.temperature_c] * 2
        elif key == "actuation_delay_s":  # drawn per period only when hi > 0; a draw that rounds to the delay
            d = cfg.timing.delay_substeps * cfg.timing.physics_dt_s
            out[key] = [d, d] if d > 0 else [0.0, 1e-9]
        elif isinstance(value, (list, type(None))):
            out[key] = None
        else:
            out[key] = 0.0
    return out


def with_ranges(cfg: EnvConfig, ranges: dict) -> EnvConfig:
    """``cfg`` with these randomisation ranges (all of them), its other randomisation settings kept."""
    merged = cfg.randomization.model_dump(mode="json") | {"ranges": ranges}
    return cfg.model_copy(update={"randomization": validate(RandomizationConfig, merged, "(ranges)")})


def with_randomization(cfg: EnvConfig, enabled: bool) -> EnvConfig:
    """``cfg`` with its own randomisation ranges switched on or off, all else as it is."""
    return cfg.model_copy(update={"randomization": cfg.randomization.model_copy(update={"enabled": enabled})})


def nominal_config(cfg: EnvConfig) -> EnvConfig:
    """``cfg`` with randomisation off: the nominal world of the suite, with ``cfg``'s
    observation, rewards and everything else."""
    return with_randomization(cfg, False)

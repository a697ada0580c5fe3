"""Configuration machinery shared by every room of the package: strict pydantic models, YAML
reading, partial configs merged over defaults, schema versions and their migrations.

The env's, the agents' and the pipeline's config *schemas* live beside the code they configure;
only the machinery is here, so that no room imports another for it. YAML is read only when a
file is loaded (``yaml`` is imported lazily), never at import time.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from pydantic import BaseModel, ConfigDict, ValidationError

from sonarfollow.common.paths import CONFIG_DIR  # noqa: E402  (re-exported: the configs' home)


class ConfigError(ValueError):
    """A configuration file or mapping is invalid; the message names the key."""


class StrictModel(BaseModel):
    """A frozen config model that refuses unknown keys (a misspelt key is an error)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


def format_error(err: ValidationError, source: str) -> str:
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


def config_path(path: str | Path) -> Path:
    """A config path (``configs/env/randomized.yaml``, on the command line or inside a config): as
    given when it exists from the working directory, else relative to the package, where the
    shipped configs live — so ``configs/...`` works from any directory and from a wheel."""
    p = Path(path)
    if p.is_absolute() or p.exists():
        return p
    return CONFIG_DIR.parent / p


def read_yaml(path: str | Path) -> dict:
    """A YAML mapping from ``path`` (:func:`config_path`: a shipped config is found by its
    ``configs/...`` name from any directory)."""
    import yaml

    path = config_path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"configuration file not found: {path}") from None
    except IsADirectoryError:
        raise ConfigError(f"configuration path is a folder, not a file: {path}") from None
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
        raise ConfigError(format_error(err, source)) from None


# -- schema versions --------------------------------------------------------------------------------
Migration = Callable[[dict], dict]
"""Turns a config mapping of version n into one of version n + 1 (a new dict)."""


def migrate(data: dict, current: int, migrations: dict[int, Migration], source: str, kind: str) -> dict:
    """Bring ``data`` (a whole saved config of ``kind``) to schema version ``current``.

    A mapping without ``schema_version`` is version 1 (configs written before versions existed).
    Each step ``migrations[n]`` takes version n to n + 1; a version newer than ``current``, or one
    with no path forward, is refused with the version and the source named.
    """
    data = dict(data)
    version = data.pop("schema_version", 1)
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise ConfigError(f"invalid configuration {source}: schema_version must be a positive integer, "
                          f"got {version!r}")
    if version > current:
        raise ConfigError(f"{source}: {kind} config schema_version {version} is newer than this sonarfollow "
                          f"understands ({current}); upgrade sonarfollow")
    while version < current:
        step = migrations.get(version)
        if step is None:
            raise ConfigError(f"{source}: {kind} config schema_version {version} cannot be migrated to {current}")
        data = step(data)
        version += 1
    return data


def strip_version(data: dict, current: int, source: str, kind: str) -> dict:
    """For partial configs over the current defaults: a ``schema_version`` key, if given, must
    be the current one (a partial file is merged with today's defaults, not migrated)."""
    data = dict(data)
    version = data.pop("schema_version", current)
    if version != current:
        raise ConfigError(f"{source}: partial {kind} config says schema_version {version!r}; this sonarfollow "
                          f"reads version {current} (a partial config is merged over today's defaults: "
                          f"update its keys, see the README's config history)")
    return data

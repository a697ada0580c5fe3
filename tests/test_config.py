"""Config schema versions: old saved configs migrate (the shipped policy's record among them),
newer or mislabelled ones are refused with the version named."""

import json
from pathlib import Path

import pytest

from sonarfollow.training.train import train_config_from_saved
from sonarfollow.common.config import ConfigError
from sonarfollow.envs.config import ENV_SCHEMA_VERSION, dump_env_config, env_config_from_saved, load_env_config

from sonarfollow.common.paths import CONFIG_DIR, POLICY_DIR  # noqa: E402


def test_the_shipped_policy_record_loads():
    record = json.loads((POLICY_DIR / "default" / "record.json").read_text())
    env = env_config_from_saved(record["config"]["env"], "record.json")
    train = train_config_from_saved(record["config"]["train"], "record.json")
    assert env.observation.features[:2] == ("ranges", "prev_duty") and train.seed == record["seed"]


def test_v1_migration_maps_the_old_observation_keys():
    v1 = dump_env_config(load_env_config())
    v1.pop("schema_version")
    v1["observation"] = {"history": 2, "include_prev_action": False}
    del v1["reward"]["search_speed_m_s"]
    cfg = env_config_from_saved(v1, "old")
    assert cfg.observation.features == ("ranges",) and cfg.reward.search_speed_m_s == 0.25


def test_a_saved_config_round_trips():
    cfg = load_env_config()
    assert env_config_from_saved(dump_env_config(cfg), "saved") == cfg


def test_a_newer_version_is_refused():
    data = dump_env_config(load_env_config())
    data["schema_version"] = ENV_SCHEMA_VERSION + 1
    with pytest.raises(ConfigError, match=f"schema_version {ENV_SCHEMA_VERSION + 1} is newer"):
        env_config_from_saved(data, "future.yaml")


def test_a_partial_config_of_another_version_is_refused(tmp_path):
    p = tmp_path / "old.yaml"
    p.write_text("schema_version: 1\nobservation:\n  include_prev_action: false\n")
    with pytest.raises(ConfigError, match="schema_version 1"):
        load_env_config(p)


def test_a_key_left_over_after_migration_is_named():
    v1 = dump_env_config(load_env_config())
    v1.pop("schema_version")
    v1["sonar"]["cone_degrees"] = 15
    with pytest.raises(ConfigError, match=r"sonar\.cone_degrees: unknown key"):
        env_config_from_saved(v1, "old")


def _committed(folder: str) -> list[Path]:
    return sorted((CONFIG_DIR / folder).glob("*.yaml"))


@pytest.mark.parametrize("path", _committed("env") + _committed("train") + _committed("run") + _committed("sweep"),
                         ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_committed_config_loads(path):
    """What the README tells users to run must at least parse and validate."""
    from sonarfollow.pipeline.run import RunConfig
    from sonarfollow.training.sweep import load_sweep
    from sonarfollow.training.train import load_train_config
    from sonarfollow.common.config import read_yaml, validate

    kind = path.parent.name
    if kind == "env":
        load_env_config(path)
    elif kind == "train":
        load_train_config(path)
    elif kind == "run":
        validate(RunConfig, read_yaml(path), str(path))
    else:
        load_sweep(path)

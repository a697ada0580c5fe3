"""The shipped policy: it loads, it fits the export, and the firmware's header is its export."""

import json

import pytest

from sonarfollow.export.actor import load_actor
from sonarfollow.export.actor import DEFAULT_MODEL
from sonarfollow.export.export import build_c_export
from sonarfollow.agents.firmware_agent import FIRMWARE_DIR


def test_shipped_policy_has_its_record():
    record = json.loads((DEFAULT_MODEL.parent / "record.json").read_text())
    for key in ("commit", "seed", "train_seconds", "config", "final_suite"):
        assert record[key] is not None, key
    suite = record["final_suite"]
    base, ppo = suite["baseline"], suite["evaluate"]
    # what the training issue asked of it, on the full held-out suite
    assert ppo["rms_gap_m"] < base["rms_gap_m"]
    assert ppo["collision_rate"] <= base["collision_rate"] and ppo["lost_rate"] <= base["lost_rate"]


@pytest.mark.default_qat
def test_committed_firmware_header_is_the_export_of_the_shipped_policy():
    actor = load_actor(DEFAULT_MODEL)
    assert actor.sizes == [12, 16, 16, 2]  # the default observation's 12 inputs
    _, header, _ = build_c_export(None)
    committed = (FIRMWARE_DIR / "sonarfollow" / "src" / "generated" / "sf_policy_data.h").read_text()
    assert committed == header, "re-export: sonarfollow export --out firmware/sonarfollow/src/generated"

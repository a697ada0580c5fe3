"""The shipped policy: it loads, it fits the export, and the firmware's header is its export."""

import pytest

from sonarfollow.export.actor import load_actor
from sonarfollow.export.actor import DEFAULT_MODEL
from sonarfollow.export.export import build_c_export
from sonarfollow.agents.firmware_agent import FIRMWARE_DIR
from sonarfollow.agents.train import score
from sonarfollow.jsonio import read_json


def test_shipped_policy_has_its_record():
    record = read_json(DEFAULT_MODEL.parent / "record.json")
    for key in ("commit", "seed", "train_seconds", "config", "final_suite"):
        assert record[key] is not None, key
    suite = record["final_suite"]
    base, ppo = suite["baseline"], suite["evaluate"]
    # on the full held-out suite: better by the score models are chosen by, more time in the band,
    # no more collisions or lost episodes. Not the pooled in-beam RMS: it charges a follower for
    # keeping a receding leader in its beam (the oracle, the bound, scores 0.157 m against the
    # S-path's 0.112 by it) — see score()'s docstring
    assert score(ppo) > score(base) and ppo["in_band"] > base["in_band"]
    assert ppo["collision_rate"] <= base["collision_rate"] and ppo["lost_rate"] <= base["lost_rate"]


@pytest.mark.default_qat
def test_committed_firmware_header_is_the_export_of_the_shipped_policy():
    actor = load_actor(DEFAULT_MODEL)
    assert actor.sizes == [12, 16, 16, 2]  # the default observation's 12 inputs
    _, header, _ = build_c_export(None)
    committed = (FIRMWARE_DIR / "sonarfollow" / "src" / "generated" / "sf_policy_data.h").read_text()
    assert committed == header, "re-export: sonarfollow export --out firmware/sonarfollow/src/generated"

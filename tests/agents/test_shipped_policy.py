"""The shipped policy: it loads, it fits the export, and the firmware's header is its export."""

import copy
import hashlib

import numpy as np
import pytest

from sonarfollow.contract import ObservationSpec
from sonarfollow.envs.config import load_env_config
from sonarfollow.export.actor import ModelError
from sonarfollow.export.cgen import HEADER_NAME, render_header
from sonarfollow.export.quantize import calibration_observations, forward_int, model_from_dict

from sonarfollow.export.actor import load_actor
from sonarfollow.export.actor import DEFAULT_MODEL
from sonarfollow.export.export import build_c_export
from sonarfollow.agents.firmware_agent import FIRMWARE_DIR
from sonarfollow.evaluation.score import score
from sonarfollow.common.jsonio import read_json

pytestmark = pytest.mark.torch_numerics  # run again by `make test` under another numeric configuration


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


GENERATED = FIRMWARE_DIR / "sonarfollow" / "src" / "generated"


def test_committed_firmware_header_is_the_stored_int8_model_of_the_shipped_policy():
    """Integers only, so exact on any machine: the committed header is the rendering of the
    weights-only int8 model its policy.json records, and that record names the shipped float
    model by its sha256."""
    meta = read_json(GENERATED / "policy.json")
    assert meta["model_sha256"] == hashlib.sha256(DEFAULT_MODEL.read_bytes()).hexdigest()
    assert meta["actor_digest"] == load_actor(DEFAULT_MODEL).digest()
    q = model_from_dict(meta["int8_model"], ObservationSpec.from_env(load_env_config()))
    committed = (GENERATED / HEADER_NAME).read_text()
    assert committed == render_header(q, "sonarfollow export", meta["model_sha256"], meta["model"])
    assert q.source_digest == meta["actor_digest"]


def test_a_stored_int8_model_is_checked():
    meta = read_json(GENERATED / "policy.json")
    spec = ObservationSpec.from_env(load_env_config())
    bad = copy.deepcopy(meta["int8_model"])
    bad["layers"][0]["w"][0][0] = 300  # not an int8
    with pytest.raises(ModelError, match="layer 0 weights: expected int8"):
        model_from_dict(bad, spec)
    bad = copy.deepcopy(meta["int8_model"])
    bad["layers"][2]["b"][0] += 1 << 12  # the golden vectors no longer come out
    with pytest.raises(ModelError, match="golden"):
        model_from_dict(bad, spec)
    with pytest.raises(ModelError, match="malformed|missing"):
        model_from_dict({"inputs_signature": spec.signature()}, spec)


@pytest.mark.slow
@pytest.mark.default_qat
def test_qat_reproduces_the_stored_int8_model_within_tolerance():
    """QAT is torch float arithmetic (SGD over many rounds): its result differs between CPUs,
    thread counts and kernels, so this compares what the int8 models *do*, not their bytes. The
    committed header's CRC is checked exactly above, against the stored integer model."""
    actor = load_actor(DEFAULT_MODEL)
    assert actor.sizes == [12, 16, 16, 2]  # the default observation's 12 inputs
    q, _, meta = build_c_export(None)
    spec = ObservationSpec.from_env(load_env_config())
    stored = model_from_dict(read_json(GENERATED / "policy.json")["int8_model"], spec)
    stored_variant = read_json(GENERATED / "policy.json")["qat"]["variant"]
    if meta["qat"]["variant"] != stored_variant:  # a closed-loop choice between variants, from float rollouts
        pytest.skip(f"QAT chose variant {meta['qat']['variant']!r} on this CPU, the stored export {stored_variant!r}: "
                    "a choice near its margin that this machine's floats decide otherwise; the header itself is "
                    "checked exactly against the stored int8 model above")
    x = np.concatenate([spec.ints_from_obs(calibration_observations(actor, load_env_config())),
                        spec.ints_from_obs(spec.random_observations(10_000, 0))])
    diff = np.abs(forward_int(q, x) - forward_int(stored, x))  # PWM units, of 255
    assert diff.mean() <= 1.0, f"mean |Δpwm| {diff.mean():.2f}"
    assert np.mean(diff > 8) <= 0.01, f"{100 * np.mean(diff > 8):.1f} % of outputs differ by more than 8 PWM"

"""Strict JSON (``sonarfollow.common.jsonio``): non-finite metrics as null and back, anything else
non-finite refused at write time, and no tracked JSON file with a non-standard constant."""

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from sonarfollow.common.jsonio import NULLS, dumps, loads, read_json, write_json

ROOT = Path(__file__).resolve().parent.parent
from sonarfollow.common.paths import POLICY_DIR  # noqa: E402


def strict_loads(text: str):
    """What ``jq`` or ``JSON.parse`` accept: no ``Infinity``, ``-Infinity`` or ``NaN``."""
    def refuse(constant):
        raise ValueError(f"non-standard JSON constant {constant}")

    return json.loads(text, parse_constant=refuse)


def test_non_finite_metrics_are_null_and_read_back_as_what_they_stand_for():
    summary = {"reacquire_median_s": math.inf, "reacquire_p90_s_ci": (1.5, math.inf), "in_beam_rms_m": math.nan,
               "in_beam_rms_m_ci": (math.nan, math.nan), "in_band": 0.25, "best_step": None,
               "episodes": [{"reacquire_s": [0.18, np.float64("inf")]}], "curve": [[2048, 0.1, math.nan]]}
    text = dumps(summary)
    raw = strict_loads(text)
    assert raw["reacquire_median_s"] is None and raw["reacquire_p90_s_ci"] == [1.5, None]
    assert raw["episodes"][0]["reacquire_s"] == [0.18, None] and raw["curve"] == [[2048, 0.1, None]]
    back = loads(text)
    assert back["reacquire_median_s"] == math.inf and back["reacquire_p90_s_ci"] == [1.5, math.inf]
    assert back["episodes"][0]["reacquire_s"] == [0.18, math.inf]
    assert math.isnan(back["in_beam_rms_m"]) and all(math.isnan(v) for v in back["in_beam_rms_m_ci"])
    assert math.isnan(back["curve"][0][2]) and back["curve"][0][:2] == [2048, 0.1]
    assert back["in_band"] == 0.25 and back["best_step"] is None  # a null elsewhere stays None


@pytest.mark.parametrize("data, where", [
    ({"metrics": {"overall": {"in_band": math.nan}}}, "metrics.overall.in_band is nan"),
    ({"runs": [{"energy_j": np.float32("inf")}]}, r"runs\[0\].energy_j is inf"),
    ({"reacquire_p90_s": -math.inf}, "reacquire_p90_s is -inf.*null there stands for inf"),
    ({"in_beam_rms_m": math.inf}, "in_beam_rms_m is inf.*null there stands for nan"),
    (math.nan, "the value is nan"),
])
def test_any_other_non_finite_value_is_refused_at_write_time_naming_where(data, where, tmp_path):
    with pytest.raises(ValueError, match=where):
        dumps(data)
    with pytest.raises(ValueError, match=where):
        write_json(tmp_path / "x.json", data)
    assert not list(tmp_path.iterdir())  # nothing written, not even the temporary


def test_write_json_is_atomic_and_read_json_names_a_broken_file(tmp_path):
    path = write_json(tmp_path / "m.json", {"reacquire_median_s": math.inf})
    assert path.read_text().endswith("\n") and sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]
    assert read_json(path) == {"reacquire_median_s": math.inf}
    path.write_text('{"a": ')
    with pytest.raises(ValueError, match=f"{path} is not valid JSON"):
        read_json(path)


def test_files_written_before_with_python_literals_still_read(tmp_path):
    (tmp_path / "old.json").write_text('{"reacquire_p90_s": Infinity, "rms_gap_m": NaN}')
    old = read_json(tmp_path / "old.json")
    assert old["reacquire_p90_s"] == math.inf and math.isnan(old["rms_gap_m"])


def test_nulls_name_metrics_the_evaluation_has():
    from sonarfollow.evaluation.evaluate import METRICS, Episode

    metrics = set(METRICS) | {f"{m}_ci" for m in METRICS} | set(Episode.__dataclass_fields__)
    from sonarfollow.evaluation.paired import OUTCOMES

    metrics |= {"track_err_ratio", "track_err_ratio_ci"} | {f"{k}_diff_ci" for k in OUTCOMES}  # paired comparisons
    assert set(NULLS) - {"curve", "rms_gap_m", "rms_gap_m_ci"} <= metrics  # the in-beam RMS's old name: old files


def _tracked_json() -> list[Path]:
    res = subprocess.run(["git", "ls-files", "-z", "*.json"], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, f"git ls-files failed in {ROOT}: {res.stderr}"
    return [ROOT / p for p in res.stdout.split("\0") if p]


def test_every_tracked_json_file_is_strict():
    files = _tracked_json()
    assert POLICY_DIR / "default" / "record.json" in files
    bad = {}
    for path in files:
        try:
            strict_loads(path.read_text())
        except ValueError as exc:
            bad[str(path.relative_to(ROOT))] = str(exc)
    assert not bad, f"JSON files with non-standard constants (rewrite them with sonarfollow.common.jsonio): {bad}"

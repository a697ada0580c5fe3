"""`sonarfollow run --quick`: every stage, the report, caching, and a failing stage's message."""

import math
import os

import pytest
import yaml

from sonarfollow.pipeline.run import DEFAULT_RUN_CONFIG, Pipeline, StageError
from tests.test_jsonio import strict_loads

pytestmark = pytest.mark.slow  # a quick run of the whole pipeline, shared by its tests


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    # a relative --out, as typed in a shell: the firmware build (make -C firmware) must still
    # find the export
    cwd = os.getcwd()
    os.chdir(tmp_path_factory.mktemp("cwd"))
    try:
        pipe = Pipeline(quick=True, out="run")
        report = pipe.run()
    finally:
        os.chdir(cwd)
    assert pipe.dir.is_absolute()
    return pipe, report


def test_quick_run_reports_every_controller(quick_run):
    pipe, report = quick_run
    text = report.read_text()
    for row in ("S-path (baseline, tuned)", "S-path (source's parameters)", "oracle (true leader pose: the bound)",
                "PPO float", "PPO int8 (host, C kernel)", "firmware in the loop (simavr)"):
        assert f"| {row} |" in text
    assert "## Firmware" in text and "per inference" in text
    assert (pipe.dir / "export" / "sf_policy_data.h").exists()
    assert (pipe.dir / "training_curve.png").exists()
    # the firmware in the loop matches the host int8 policy: its commands are bit-exact
    # (tests/firmware), what differs is its own timing of the echoes (micros(), ±1 tick)
    host, fw = pipe.state["int8"]["result"]["overall"], pipe.state["loop"]["result"]["overall"]
    assert abs(host["track_err_median_m"] - fw["track_err_median_m"]) < 0.02
    assert host["collision_rate"] == fw["collision_rate"]


def test_unchanged_stages_are_not_redone(quick_run, capsys):
    pipe, _ = quick_run
    Pipeline(quick=True, out=pipe.dir).run()
    out = capsys.readouterr().out
    assert out.count("unchanged, skipped") == len(pipe.stages) == 11


def test_a_failing_stage_says_which_and_how_to_rerun(quick_run, monkeypatch):
    pipe, _ = quick_run
    again = Pipeline(quick=True, out=pipe.dir)
    stage = next(s for s in again.stages if s.name == "export")

    def boom():
        raise RuntimeError("disk full")

    monkeypatch.setattr(stage, "run", boom)
    monkeypatch.setattr(stage, "inputs", lambda: ["changed"])
    with pytest.raises(StageError, match=r"stage 'export' .* failed: RuntimeError: disk full; rerun just this stage: "
                                         rf"sonarfollow run --quick --out {pipe.dir} --stage export$"):
        again.run()

    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(stage, "run", interrupted)
    with pytest.raises(KeyboardInterrupt, match=rf"in stage 'export'; continue with: sonarfollow run --quick "
                                                rf"--out {pipe.dir} \(finished stages are skipped\)"):
        again.run()


def test_the_int8_stage_evaluates_the_exported_header(quick_run, monkeypatch):
    """What the int8 stage scores is the header the export wrote (and the firmware holds), read
    back, not the model quantised a second time."""
    import sonarfollow.agents.int8 as int8

    pipe, _ = quick_run

    def no_quantising(*a, **k):
        raise AssertionError("the int8 stage quantised the model again")

    monkeypatch.setattr(int8, "quantize_model", no_quantising)
    again = Pipeline(quick=True, out=pipe.dir)
    again.run("int8")
    assert again.state["int8"]["result"]["overall"] == pipe.state["int8"]["result"]["overall"]


def test_stages_json_is_strict_and_a_new_pipeline_reads_back_what_it_meant(tmp_path):
    """One light stage: the S-path baseline on one seed of two scenarios, 7 s each, where the
    follower loses the receding leader for good (reacquire ∞) and never has the absent one in
    its beam (RMS undefined). stages.json takes a strict parser; the next pipeline reads ∞ back
    and its report prints it."""
    # (corners seen within the faces' beam to 1 m, the geometry these two episodes were chosen for:
    # with the wider small-target beam the S-path keeps both leaders in view)
    (tmp_path / "env.yaml").write_text("episode: {scenarios: [leaving_cones, absent_then_appearing]}\n"
                                       "sonar: {corner_echo_range_m: 1.0, small_target_half_width_deg: "
                                       "[[0.15, 20.0], [0.45, 9.5], [1.45, 9.5], [2.6, 2.6]]}\n")
    run_cfg = yaml.safe_load(DEFAULT_RUN_CONFIG.read_text())
    run_cfg.update(env_config=str(tmp_path / "env.yaml"), workers=1)
    run_cfg["quick"]["episode_duration_s"] = 7.0
    (tmp_path / "run.yaml").write_text(yaml.safe_dump(run_cfg))
    pipe = Pipeline(tmp_path / "run.yaml", quick=True, out=tmp_path / "run")
    pipe.run("baseline")
    raw = strict_loads((pipe.dir / "stages.json").read_text())["baseline"]["result"]
    assert raw["overall"]["reacquire_p90_s"] is None and raw["by_scenario"]["absent_then_appearing"]["in_beam_rms_m"] is None
    again = Pipeline(tmp_path / "run.yaml", quick=True, out=pipe.dir)
    back = again.state["baseline"]["result"]
    assert back["overall"]["reacquire_p90_s"] == math.inf
    assert math.isnan(back["by_scenario"]["absent_then_appearing"]["in_beam_rms_m"])
    from sonarfollow.evaluation.report import write_report

    (pipe.dir / "report.md").unlink()
    row = next(l for l in write_report(again).read_text().splitlines() if l.startswith("| S-path (baseline"))
    assert "∞" in row


def test_unknown_stage_is_refused(quick_run):
    from sonarfollow.envs.config import ConfigError

    pipe, _ = quick_run
    with pytest.raises(ConfigError, match="unknown stage 'deploy'"):
        Pipeline(quick=True, out=pipe.dir).run("deploy")


def test_a_physics_change_reruns_what_depends_on_it(quick_run, tmp_path):
    """Cache keys cover the sources: edit the skid-steer dynamics (in a copy of the sources) and
    every stage that runs the world is due again; the firmware build is not."""
    import shutil

    from sonarfollow.common.paths import PACKAGE_DIR

    pipe, _ = quick_run
    src = tmp_path / "sonarfollow"  # the firmware's sources are named by absolute path: not copied
    shutil.copytree(PACKAGE_DIR, src, ignore=shutil.ignore_patterns("__pycache__"))
    again = Pipeline(quick=True, out=pipe.dir)
    again.source_root = src
    from sonarfollow.pipeline.run import _hash

    before = {s.name: _hash(*s.inputs()) for s in again.stages}
    assert before == {n: pipe.state[n]["key"] for n in before}  # the copy hashes as the tree
    with open(src / "envs" / "robot.py", "a") as fh:
        fh.write("\n# a change to the physics\n")
    after = {s.name: _hash(*s.inputs()) for s in again.stages}
    changed = {n for n in before if before[n] != after[n]}
    assert changed == {"baseline", "baseline-source", "oracle", "train", "evaluate", "export", "int8", "seeds", "loop",
                       "robustness"}


def test_stage_keys_ignore_build_products_in_source_folders(tmp_path):
    """A rebuilt extension (another compiler, another machine) reruns nothing: its sources are
    what the key covers."""
    from sonarfollow.pipeline.run import _hash

    (tmp_path / "core.c").write_text("int x;")
    before = _hash(tmp_path)
    (tmp_path / "_core.cpython-311-x86_64-linux-gnu.so").write_bytes(b"\x7fELF...")
    assert _hash(tmp_path) == before
    (tmp_path / "core.c").write_text("int y;")
    assert _hash(tmp_path) != before

"""Every output path is checked before the work starts (issue 28, probes 8 and 9): a results
folder that is a file or cannot be written, a JSON file that is a folder, end in one line and
exit 2 before the suite runs, with nothing written. And the smaller input faults of probe 9: a
non-UTF-8 header names its file, a complex action is refused."""

import os
from pathlib import Path

import numpy as np
import pytest

from sonarfollow.cli import main
from sonarfollow.common.jsonio import check_output_dir, check_output_file


def _unwritable(tmp_path: Path) -> Path:
    """An existing folder no file can be created in, even by root (who ignores permissions)."""
    if os.geteuid() == 0:
        return Path("/proc/self")  # procfs takes no new files
    d = tmp_path / "read_only"
    d.mkdir()
    d.chmod(0o555)
    return d


@pytest.fixture
def no_suite(monkeypatch):
    """Fail the test if any command gets as far as running episodes."""
    import sonarfollow.evaluation.compare as compare
    import sonarfollow.evaluation.evaluate as evaluate
    import sonarfollow.evaluation.int8_check as int8_check
    import sonarfollow.evaluation.sensitivity as sensitivity

    def ran(*a, **k):
        raise AssertionError("the work started before the output path was checked")

    for mod, name in ((evaluate, "run_suite"), (compare, "compare"), (int8_check, "check"),
                      (sensitivity, "sensitivity")):
        monkeypatch.setattr(mod, name, ran)


def _one_line_exit_2(capsys, argv: list[str], match: str) -> None:
    assert main(argv) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and match in err[0], err


def test_evaluate_out_a_file_is_refused_before_the_suite(tmp_path, capsys, no_suite):
    blocker = tmp_path / "a_file"
    blocker.write_text("in the way")
    _one_line_exit_2(capsys, ["evaluate", "--agent", "s-path", "--out", str(blocker)], "a_file is a file")
    assert blocker.read_text() == "in the way"


def test_evaluate_out_in_an_unwritable_folder_is_refused_before_the_suite(tmp_path, capsys, no_suite):
    out = _unwritable(tmp_path) / "results"
    _one_line_exit_2(capsys, ["evaluate", "--agent", "s-path", "--out", str(out)], "cannot be written")
    assert not out.exists()


@pytest.mark.parametrize("command", [["compare", "a=s-path"], ["int8-check"], ["sensitivity", "--agent", "s-path"]])
def test_json_out_a_folder_is_refused_before_the_work(tmp_path, capsys, no_suite, command):
    _one_line_exit_2(capsys, [*command, "--out", str(tmp_path)], "is a folder, not a file")


def test_json_out_under_a_file_is_refused_before_the_work(tmp_path, capsys, no_suite):
    blocker = tmp_path / "a_file"
    blocker.write_text("in the way")
    _one_line_exit_2(capsys, ["compare", "a=s-path", "--out", str(blocker / "x.json")],
                     "a part of its path is a file")


def test_output_checks_create_nothing(tmp_path):
    check_output_dir(tmp_path / "a" / "b")
    check_output_file(tmp_path / "c" / "d.json")
    assert list(tmp_path.iterdir()) == []


def test_a_non_utf8_header_is_named(tmp_path):
    from sonarfollow.export.cgen import HEADER_NAME, HeaderError, load_header_model

    header = tmp_path / HEADER_NAME
    header.write_bytes(b"/* sonarfollow policy */\n\xff\xfe\x00 #define SF_POLICY_CRC32 0\n")
    with pytest.raises(HeaderError, match=f"{header}: .*not UTF-8"):
        load_header_model(header)


@pytest.mark.parametrize("action", [np.array([0.5 + 1j, 0.0]), ["0.5", "0.5"], np.array([None, None])])
def test_an_action_of_no_real_numbers_is_refused(action):
    import warnings

    from sonarfollow.envs.sonar_follow import SonarFollowEnv

    env = SonarFollowEnv()
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # not a ComplexWarning and a step taken
        with pytest.raises(ValueError, match="action must be real numbers"):
            env.step(action)


def test_a_batch_action_of_no_real_numbers_is_refused():
    from sonarfollow.envs.batch import SonarFollowVectorEnv

    venv = SonarFollowVectorEnv(num_envs=2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="action must be real numbers"):
        venv.step(np.zeros((2, 2), complex))

"""What the export leaves on disk: the header and its JSON as a pair, normal modes, one clear
error for an output folder that cannot take them."""

import json
import os
import stat

import pytest

from sonarfollow.export.actor import DEFAULT_MODEL
from sonarfollow.export import export as ex


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def _snapshot(out):
    return {p.name: p.read_bytes() for p in out.iterdir()}


@pytest.mark.slow
def test_exported_files_have_normal_modes(sb3_model_path, tmp_path, umask_022):
    ex.export_c(sb3_model_path, tmp_path / "out")
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in (tmp_path / "out").iterdir()}
    assert modes == {"sf_policy_data.h": 0o644, "policy.json": 0o644}


@pytest.mark.slow
def test_header_and_json_are_replaced_as_a_pair(sb3_model_path, tmp_path, monkeypatch):
    out = tmp_path / "out"
    ex.export_c(DEFAULT_MODEL, out)
    before = _snapshot(out)
    real_replace = os.replace

    def replace_fails_for_the_json(src, dst):
        if str(dst).endswith("policy.json"):
            raise PermissionError(13, "Permission denied")
        return real_replace(src, dst)

    monkeypatch.setattr(ex.os, "replace", replace_fails_for_the_json)
    with pytest.raises(ex.ExportError, match="cannot replace .*policy.json: Permission denied; the previous files are kept"):
        ex.export_c(sb3_model_path, out)
    monkeypatch.undo()
    assert _snapshot(out) == before  # the header was put back: still the shipped model's, as its JSON says
    assert json.loads(before["policy.json"])["model_sha256"] in before["sf_policy_data.h"].decode()


@pytest.mark.slow
def test_staging_failure_leaves_the_old_pair(sb3_model_path, tmp_path, monkeypatch):
    out = tmp_path / "out"
    ex.export_c(DEFAULT_MODEL, out)
    before = _snapshot(out)
    calls = []
    real = ex.tempfile.mkstemp

    def second_mkstemp_fails(*a, **kw):
        calls.append(1)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real(*a, **kw)

    monkeypatch.setattr(ex.tempfile, "mkstemp", second_mkstemp_fails)
    with pytest.raises(ex.ExportError, match="No space left on device"):
        ex.export_c(sb3_model_path, out)
    assert _snapshot(out) == before  # and no temporaries


@pytest.mark.slow
@pytest.mark.parametrize("case", ["is_a_file", "below_a_file", "read_only"])
def test_unusable_output_folder_is_one_clear_error(sb3_model_path, tmp_path, monkeypatch, case):
    blocker = tmp_path / "blocker"
    blocker.write_text("a file")
    if case == "is_a_file":
        out, match = blocker, "output folder .*blocker is a file"
    elif case == "below_a_file":
        out, match = blocker / "sub", "cannot be made: a part of its path is a file"
    else:  # root ignores directory modes, so the refusal the kernel gives is injected
        out, match = tmp_path / "ro", "cannot write in output folder .*ro: Permission denied"
        out.mkdir()
        monkeypatch.setattr(ex.tempfile, "mkstemp", lambda **kw: (_ for _ in ()).throw(PermissionError(13, "Permission denied")))
    with pytest.raises(ex.ExportError, match=match):
        ex.export_c(sb3_model_path, out)
    assert blocker.read_text() == "a file"


def test_read_only_folder_for_real(sb3_model_path, tmp_path):
    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders")
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o555)
    try:
        with pytest.raises(ex.ExportError, match="Permission denied"):
            ex.export_c(sb3_model_path, out)
    finally:
        out.chmod(0o755)

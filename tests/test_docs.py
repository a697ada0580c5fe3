"""The README is a user's guide whose headline table is generated, and the docs site builds strictly."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
README_MAX_LINES = 250


def _gen_readme():
    spec = importlib.util.spec_from_file_location("gen_readme", ROOT / "docs" / "gen_readme.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_readme_headline_is_what_the_generator_produces():
    gen = _gen_readme()
    text = README.read_text()
    assert text.count(gen.BEGIN) == 1 and text.count(gen.END) == 1, "the headline markers must appear once each"
    region = text.split(gen.BEGIN, 1)[1].split(gen.END, 1)[0]
    expected = gen.render(json.loads(gen.RECORD.read_text()))
    assert region == f"\n{expected}\n", "README.md's headline table is stale: run .venv/bin/python docs/gen_readme.py"
    assert gen.main(["--check"]) == 0


def test_readme_generator_check_notices_a_stale_table(tmp_path, monkeypatch):
    gen = _gen_readme()
    stale = tmp_path / "README.md"
    stale.write_text(README.read_text().replace("| **PPO, shipped (float)** |", "| **PPO, shipped (float), edited** |"))
    monkeypatch.setattr(gen, "README", stale)
    assert gen.main(["--check"]) == 1
    assert gen.main([]) == 0 and gen.main(["--check"]) == 0
    assert stale.read_text() == README.read_text()


def test_readme_is_short():
    n = len(README.read_text().splitlines())
    assert n <= README_MAX_LINES, f"README.md has {n} lines; the user's guide stays within {README_MAX_LINES} (the rest: docs/)"


@pytest.mark.slow
def test_docs_build_strictly(tmp_path):
    if importlib.util.find_spec("mkdocs") is None or importlib.util.find_spec("mkdocstrings_handlers") is None:
        pytest.skip("mkdocs with mkdocstrings is not installed (pip install -e '.[docs]'): the docs build is not checked")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                       cwd=ROOT, capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, f"mkdocs build --strict failed:\n{r.stdout}\n{r.stderr}"
    assert (tmp_path / "site" / "index.html").is_file()
    assert (tmp_path / "site" / "api" / "envs.sonar_follow" / "index.html").is_file()

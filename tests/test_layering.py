"""The house's shape: imports point one way, and the world stands without Gymnasium or YAML."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _imports(path: Path, top_level_only: bool = False) -> set[str]:
    """Every module ``path`` imports, function-local imports included (unless top_level_only)."""
    tree = ast.parse(path.read_text())
    nodes = tree.body if top_level_only else ast.walk(tree)
    out = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


PACKAGE = ROOT / "src" / "sonarfollow"


def test_layers_import_one_way_counting_imports_inside_functions():
    """The layers of pyproject.toml's [tool.importlinter] (cli > pipeline > training, telemetry >
    evaluation, codegen > agents > export > envs > contract > common): no module imports from a
    layer above its own, at module level or inside a function."""
    res = subprocess.run([str(Path(sys.executable).with_name("lint-imports")), "--no-cache"], cwd=ROOT,
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]


def test_no_import_cycle_spans_two_modules():
    import grimp

    g = grimp.build_graph("sonarfollow", cache_dir=None)
    # the graph sees imports inside functions (the agent registry builds its agents lazily)
    assert g.direct_import_exists(importer="sonarfollow.agents.registry", imported="sonarfollow.agents.firmware_agent")
    cycles = sorted({tuple(sorted((m, i))) for m in g.modules for i in g.find_modules_directly_imported_by(m)
                     if m != i and not i.startswith(m + ".") and not m.startswith(i + ".")  # a package and its own modules
                     and g.chain_exists(importer=i, imported=m)})
    assert not cycles, f"modules that import each other (directly or through others): {cycles}"


def test_the_contract_and_the_shared_machinery_import_nothing_above_them():
    for path in [*(PACKAGE / "common").glob("*.py"), *(PACKAGE / "contract").glob("*.py")]:
        mods = _imports(path)
        assert not [m for m in mods if m.startswith("sonarfollow.") and not m.startswith(
            ("sonarfollow.common", "sonarfollow.contract"))], (path.name, mods)


def test_world_modules_do_not_import_gymnasium_or_yaml():
    for name in ("world.py", "robot.py", "motor.py", "sonar.py", "scenarios.py", "config.py"):
        mods = _imports(PACKAGE / "envs" / name, top_level_only=True)
        assert not {"gymnasium", "yaml"} & {m.split(".")[0] for m in mods}, (name, mods)


@pytest.mark.slow
def test_the_world_runs_with_gymnasium_and_yaml_unavailable():
    from sonarfollow.envs.config import load_env_config

    cfg_json = json.dumps(load_env_config().model_dump(mode="json"))
    code = f"""
import sys
sys.modules["gymnasium"] = None  # any import of them now fails
sys.modules["yaml"] = None
import numpy as np
import pytest

from sonarfollow.envs.config import EnvConfig
from sonarfollow.envs.world import World
cfg = EnvConfig.model_validate_json({cfg_json!r})
w = World(cfg, np.random.default_rng(0), "cruise")
r = w.step_period(0.5, 0.5)
assert "gymnasium" not in sys.modules or sys.modules["gymnasium"] is None
print(r.ticks)
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr

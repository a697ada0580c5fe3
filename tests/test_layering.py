"""The house's shape: imports point one way, and the world stands without Gymnasium or YAML."""

import ast
import json
import subprocess
import sys
from pathlib import Path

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


def _room(room: str) -> dict[str, set[str]]:
    return {p.name: _imports(p) for p in sorted((ROOT / room).glob("*.py"))}


def test_export_never_imports_agents():
    bad = {f: sorted(m for m in mods if m.startswith("sonarfollow.agents")) for f, mods in _room("export").items()}
    assert not any(bad.values()), f"export imports agents: {bad}"


def test_envs_import_neither_agents_nor_export():
    bad = {f: sorted(m for m in mods if m.startswith(("sonarfollow.agents", "sonarfollow.export")))
           for f, mods in _room("envs").items()}
    assert not any(bad.values()), f"envs imports agents/export: {bad}"


def test_the_contract_and_the_shared_machinery_import_no_room_at_module_level():
    for name in ("contract.py", "config.py", "jsonio.py"):
        mods = _imports(ROOT / name, top_level_only=True)
        assert not [m for m in mods if m.startswith("sonarfollow.")], (name, mods)


def test_world_modules_do_not_import_gymnasium_or_yaml():
    for name in ("world.py", "robot.py", "motor.py", "sonar.py", "scenarios.py", "config.py"):
        mods = _imports(ROOT / "envs" / name, top_level_only=True)
        assert not {"gymnasium", "yaml"} & {m.split(".")[0] for m in mods}, (name, mods)


def test_the_world_runs_with_gymnasium_and_yaml_unavailable():
    from sonarfollow.envs.config import load_env_config

    cfg_json = json.dumps(load_env_config().model_dump(mode="json"))
    code = f"""
import sys
sys.modules["gymnasium"] = None  # any import of them now fails
sys.modules["yaml"] = None
import numpy as np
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

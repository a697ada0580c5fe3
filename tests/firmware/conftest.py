import re
import subprocess
import sys
from pathlib import Path

import pytest

from sonarfollow.agents.firmware_agent import FIRMWARE_DIR, ensure_harness



def make_firmware(build_dir: Path, *args: str) -> Path:
    """Build the firmware into ``build_dir`` (not the user's build); returns the ELF."""
    res = subprocess.run(["make", "-C", str(FIRMWARE_DIR), f"PYTHON={sys.executable}", f"BUILD={build_dir}", *args],
                         capture_output=True, text=True)
    if res.returncode != 0:
        raise AssertionError(f"firmware build failed:\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}")
    return build_dir / "sonarfollow.elf"


def run_harness(harness, elf: Path, seconds: float, echo: str = "E 1500 1600") -> tuple[str, dict]:
    """Run ``elf`` in the harness for ``seconds``, answering every period with ``echo``: its
    stdout and its summary (``parse_summary``)."""
    from sonarfollow.agents.firmware_agent import parse_summary

    periods = int(seconds / 0.06) + 2
    res = subprocess.run([str(harness), str(elf), str(seconds)], input=f"{echo}\n" * periods, capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    return res.stdout, parse_summary(res.stderr)


def sram_of(harness, elf: Path, seconds: float = 2.0) -> dict:
    """:func:`run_harness`'s summary, which must carry the SRAM line: ``static_b``, ``stack_b``, ..."""
    _, s = run_harness(harness, elf, seconds)
    assert {"sram_free", "sram_b", "static_b", "stack_b"} <= s.keys(), s
    return s


def spath_params() -> dict[str, int]:
    """The integer S-path controller's ``#define SF_SP_<NAME> <value>`` constants."""
    text = (FIRMWARE_DIR / "sonarfollow" / "src" / "generated" / "sf_spath_params.h").read_text()
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"#define SF_SP_(\w+) (?:INT32_C\()?(-?\d+)\)?", text)}


@pytest.fixture(scope="session")
def harness():
    return ensure_harness()


@pytest.fixture(scope="session")
def policy_export(tmp_path_factory):
    """A freshly exported (untrained) policy: its QuantModel and header path."""
    import torch
    from stable_baselines3 import PPO

    from sonarfollow.envs.sonar_follow import SonarFollowEnv
    from sonarfollow.export.export import build_c_export, export_c

    d = tmp_path_factory.mktemp("policy")
    model = PPO("MlpPolicy", SonarFollowEnv(), seed=3, device="cpu", n_steps=64, batch_size=64,
                policy_kwargs={"net_arch": {"pi": [16, 16], "vf": [16]}, "activation_fn": torch.nn.ReLU})
    model.save(d / "model.zip")
    # post-training quantisation, said here: a session fixture is made before the tests' autouse
    # fixture turns QAT off, and two QAT exports of an untrained policy cost ~3 minutes
    export_c(d / "model.zip", d / "export", qat=False)
    q, _, _ = build_c_export(d / "model.zip", qat=False)
    return q, d / "export" / "sf_policy_data.h"


@pytest.fixture(scope="session")
def policy_elf(tmp_path_factory, policy_export):
    _, header = policy_export
    return make_firmware(tmp_path_factory.mktemp("fw-policy"), f"POLICY={header}")


@pytest.fixture(scope="session")
def board_policy_elf(tmp_path_factory, policy_export, policy_elf):
    """``board -> ELF`` of the test policy built for that board (the default board's is ``policy_elf``)."""
    from sonarfollow.contract import DEFAULT_BOARD

    _, header = policy_export
    built = {DEFAULT_BOARD: policy_elf}

    def get(board: str) -> Path:
        if board not in built:
            built[board] = make_firmware(tmp_path_factory.mktemp(f"fw-policy-{board}"), f"POLICY={header}",
                                         f"BOARD={board}")
        return built[board]

    return get

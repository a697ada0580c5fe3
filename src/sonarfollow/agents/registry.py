"""Agents by name: the command line's agent specs (``s-path``, ``oracle``, ``firmware[:ELF]``,
``int8[:MODEL]``, a run folder ...) to controllers."""

from __future__ import annotations

from sonarfollow.agents.base import Agent

NAMED_AGENTS = ("s-path", "oracle", "firmware", "ppo", "default", "int8", "int8-qat", "int8-ptq")
"""Agent specs that name no model file (``s-path:CONFIG`` and ``firmware:ELF`` neither)."""


def model_in_spec(spec: str | None) -> str | None:
    """The model path an agent spec names (``runs/x``, ``int8:runs/x``), None if it names none."""
    if spec is None or spec in NAMED_AGENTS or spec.startswith(("s-path:", "firmware:")):
        return None
    if spec.startswith("int8"):
        return spec.partition(":")[2] or None
    return spec


def make_agent(spec: str, env_cfg, **kw) -> Agent:
    """Build an agent from its command-line spec: ``s-path[:CONFIG]``, ``oracle``, ``firmware[:ELF]``, ``int8[:MODEL]``
    (``int8-qat``/``int8-ptq``: quantisation-aware fine-tuning on/off),
    ``ppo``/``default`` (the shipped policy) or a trained model (a run folder or a ``.zip``; a
    privileged teacher of ``sonarfollow teacher`` reads the simulator's truth as well)."""
    if spec == "s-path" or spec.startswith("s-path:"):
        from sonarfollow.agents.s_path import SPathAgent

        if spec != "s-path":
            kw["config"] = spec[len("s-path:"):]  # another S-path config, e.g. configs/agents/s_path_source.yaml
        return SPathAgent.from_config(env_cfg, **kw)
    if spec == "oracle":
        from sonarfollow.agents.oracle import OracleAgent

        return OracleAgent.from_config(env_cfg, **kw)
    if spec == "firmware" or spec.startswith("firmware:"):
        from sonarfollow.agents.firmware_agent import FirmwareAgent

        if spec != "firmware":
            kw["elf"] = spec[len("firmware:"):]
        return FirmwareAgent(env_cfg, **kw)
    if spec == "ppo":
        spec = "default"
    if spec.startswith("int8"):
        from sonarfollow.agents.int8 import Int8Agent

        # "int8[:MODEL]" quantises as the export does; "int8-qat[:MODEL]" / "int8-ptq[:MODEL]" force
        # quantisation-aware fine-tuning on or off
        kind, _, model = spec.partition(":")
        modes = {"int8": kw.pop("qat", None), "int8-qat": True, "int8-ptq": False}
        if kind not in modes:
            raise ValueError(f"agent {spec!r}: int8[:MODEL], int8-qat[:MODEL] or int8-ptq[:MODEL]")
        return Int8Agent.from_model(model or None, env_cfg, qat=modes[kind], **kw)
    from sonarfollow.agents.ppo import PolicyAgent

    return PolicyAgent.load(spec, env_cfg=env_cfg, **kw)

"""``SonarFollow-v0``: follow a scripted leader robot with two ultrasonic rangers."""

from __future__ import annotations

import math
import sys
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sonarfollow.contract import InputState, ObservationSpec
from sonarfollow.envs import core
from sonarfollow.envs.config import EnvConfig, load_env_config
from sonarfollow.envs.world import World


REWARD_TERMS = ("gap", "in_band", "bearing", "collision", "lost", "effort", "search")


def real_actions(action) -> np.ndarray:
    """The action as float64, refused (a ``ValueError``) unless it is made of real numbers:
    a complex duty would lose its imaginary part silently (NumPy's ComplexWarning), a string or
    an object is no duty at all."""
    a = np.asarray(action)
    if a.dtype.kind not in "iuf":
        raise ValueError(f"action must be real numbers (duties in [-1, 1]), got dtype {a.dtype}: {a.tolist()!r}")
    return a.astype(np.float64, copy=False)


class SonarFollowEnv(gym.Env):
    """A four-wheel skid-steer robot follows a leader robot using only two HC-SR04 sonars.

    ## Description
    A top-down pymunk world (see :mod:`sonarfollow.envs.world`). The follower starts at the
    origin facing +x; the leader, a robot of similar size, drives one of the scripted scenarios
    (``cruise``, ``s_curve``, ``stop_and_go``, ``sharp_turn``, ``speed_ramp``,
    ``absent_then_appearing``, ``leaving_cones``). The task is to keep the bumper-to-leader gap
    at the safety distance ``reward.safety_distance_m`` (default 0.5 m) without touching it.

    ## Action space
    ``Box(-1, 1, (2,), float32)``: PWM duty of the left and the right motor pair, −1 full
    reverse, +1 full forward. Out-of-range actions are **clipped** to [−1, 1]; a NaN or
    infinite action raises ``ValueError``. The action is held for one control period.

    ## Observation space
    ``Box(low, high, (n,), float32)``, only what the Uno itself has, laid out by the robot's I/O
    contract (:mod:`sonarfollow.contract`) from the input groups of ``observation.features``
    (default ``[ranges, prev_duty, since_echo, last_range]``, 12 values):

    | group        | features                         | value                                   | range   |
    |--------------|----------------------------------|-----------------------------------------|---------|
    | `ranges`     | `range_l_k`, `range_r_k`, k < history | the reading pair k periods ago, ticks / max_ticks; no echo = 1 | [0, 1] |
    | `prev_duty`  | `prev_duty_l`, `prev_duty_r`     | the previous action (left, right duty)  | [−1, 1] |
    | `since_echo` | `since_echo_l`, `since_echo_r`   | periods since that module last echoed / ``echo_memory_periods`` (saturating; 1 before any echo) | [0, 1] |
    | `last_range` | `last_range_l`, `last_range_r`   | that module's last echo, ticks / max_ticks (1 before any) | [0, 1] |

    A reading is the echo width in 4 µs ticks, converted with the firmware's nominal 58 µs/cm;
    "no echo" (timeout, dropout, nothing in the beam) reads as 1.0. The first reading pair after
    a reset fills the whole history. The firmware builds the same values as integers
    (``sf_inputs.c``), bit for bit.

    ## Rewards
    Named terms, each weighted by ``reward.<name>`` and returned in ``info["rewards"]`` (the
    already weighted values; the step reward is their sum). "Echoed" means some module's reading
    this period is an echo off the leader (``info["leader_visible"]``) — what the sensors
    returned, not whether a ray could reach it:

    * ``gap``: 1 − min(|gap − d_safe| / ``gap_scale_m``, 1) while echoed, else 0 (positive, so
      that ending the episode by a collision never pays)
    * ``in_band``: +1 while echoed and |gap − d_safe| ≤ ``band_m`` (5 cm)
    * ``bearing``: −min(|bearing| / half cone, 1) while echoed, −1 while not
    * ``collision``: −1 on contact with the leader, a wall or an obstacle
    * ``lost``: −1 while not echoed
    * ``effort``: −mean |Δduty| against the previous action
    * ``search``: + max(0, 1 − |v_x / ``search_speed_m_s`` − 1|) · max(0, 1 − |ω| /
      ``search_max_yaw_rate_rad_s``) while not echoed: 1 straight ahead at the search speed, 0
      standing still, at twice that speed or turning — look for it ahead rather than wait,
      circle or overtake a leader about to cross ahead.

    ## Starting state
    Follower at rest at the origin. The leader's start comes from the scenario (by default its
    rear 0.7 m ahead, seeded lateral and heading jitter). One control period with motors off is
    run so that the first observation holds real readings.

    ## Episode end
    Terminated on a collision. Truncated at ``episode.duration_s`` (default 30 s, 500 steps) by
    the env itself — the registration adds no TimeLimit, so an ``overrides`` duration holds.

    ## Info
    ``rewards`` (dict), ``gap_m``, ``bearing_rad``, ``collision``, ``leader_visible`` (some
    reading is an echo off the leader), ``leader_echo`` (per module), ``leader_in_beam`` (the
    geometric test: some ray reaches the leader, echo or not), ``ticks`` (raw readings),
    ``echo_us`` (the echo pulse widths behind them), ``energy_j``, ``follower_pose``,
    ``leader_pose``, ``leader_velocity`` (world frame), ``follower_velocity`` (its own frame),
    ``scenario``, ``t_s``.

    ## Arguments
    ``config``: an :class:`EnvConfig`, a path to a partial YAML, or None for
    ``configs/env/default.yaml``; ``overrides``: a nested dict merged on top (validated: unknown
    keys, wrong types and impossible values raise ``ConfigError`` naming the key);
    ``scenario``: fix the scenario (else drawn per reset from ``episode.scenarios`` with the
    odds of ``episode.scenario_weights``, or given as ``reset(options={"scenario": ...})``);
    ``render_mode``: ``"rgb_array"`` (headless) or
    ``"human"`` (a matplotlib window; without a display it draws off-screen with a warning).

    ## Version history
    * v0: initial release; the observation's layout is versioned by the env config's
      ``schema_version`` and ``observation.features`` (a policy header records its layout).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 16}

    def __init__(self, config: EnvConfig | str | None = None, overrides: dict | None = None,
                 scenario: str | None = None, render_mode: str | None = None):
        if isinstance(config, EnvConfig):
            if overrides:
                raise ValueError("pass overrides with a config path, not with an EnvConfig object")
            self.cfg = config
        else:
            self.cfg = load_env_config(config, overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} not in {self.metadata['render_modes']}")
        if scenario is not None and scenario not in self.cfg.episode.scenarios:
            raise ValueError(f"scenario {scenario!r} not in episode.scenarios {self.cfg.episode.scenarios}")
        self.render_mode = render_mode
        self.fixed_scenario = scenario
        self.obs_spec = ObservationSpec.from_env(self.cfg)
        self.inputs = InputState(self.obs_spec)
        self.observation_space = spaces.Box(self.obs_spec.low, self.obs_spec.high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.max_steps = self.cfg.max_episode_steps
        self._half_cone = math.radians(self.cfg.sonar.cone_deg) / 2
        rw = self.cfg.reward
        self._gap_scale = rw.gap_scale_m
        self._search_v, self._search_w = rw.search_speed_m_s, rw.search_max_yaw_rate_rad_s
        self._w = (rw.gap, rw.in_band, rw.bearing, rw.collision, rw.lost, rw.effort, rw.search)
        self._d_safe, self._band = rw.safety_distance_m, rw.band_m
        self.world: World | None = None
        self._renderer = None
        self._consts = self._compiled_step_consts()
        self._obs1 = np.zeros((1, self.observation_space.shape[0]), dtype=np.float32)

    def _compiled_step_consts(self) -> tuple | None:
        """What the compiled step (``_core.step_envs``, ``envs/csrc/_batch.c``) needs of this env's
        configuration, or None: :meth:`_step_reference` steps it (the Python reference core,
        or a CPython whose ``sum`` is not the plain one _batch.c transcribes)."""
        if core.choice() != "compiled" or sys.version_info >= (3, 12):
            return None
        spec = self.inputs.spec
        return (self._w, self._d_safe, self._band, self._gap_scale, self._half_cone, self._search_v, self._search_w,
                spec.max_ticks, spec.history, spec.memory_periods, self.inputs._plan)

    # ------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = self._check_options(options)
        scenario = options.get("scenario", self.fixed_scenario)
        if scenario is None:
            ep = self.cfg.episode
            if ep.scenario_weights:  # without weights, the uniform draw of every earlier run
                w = np.array(ep.weights())
                scenario = ep.scenarios[int(self.np_random.choice(len(w), p=w / w.sum()))]
            else:
                scenario = ep.scenarios[int(self.np_random.integers(len(ep.scenarios)))]
        self.world = World(self.cfg, self.np_random, scenario)
        self.steps = 0
        self.prev_action = (0.0, 0.0)
        self.inputs.reset()
        res = self.world.step_period(0.0, 0.0)
        self.inputs.push(res.ticks)  # the first pair fills the whole history, as in the firmware
        obs = self.inputs.observation()
        zero = dict.fromkeys(REWARD_TERMS, 0.0)
        info = self._info(res, zero, self._truth())
        if self.render_mode == "human":
            self.render()
        return obs, info

    def set_nominal_prob(self, p: float) -> None:
        """From the next reset on, the share of randomised episodes run in the nominal world
        (``randomization.nominal_prob``; training's curriculum moves it). The episode under way
        keeps its world. The only change to a built env's configuration there is: the rest of
        ``cfg`` (rewards, observation, timing) is read once, when the env is made."""
        p = float(p)
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"nominal_prob must be within [0, 1], got {p}")
        rnd = self.cfg.randomization.model_copy(update={"nominal_prob": p})
        self.cfg = self.cfg.model_copy(update={"randomization": rnd})

    def step(self, action):
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        a = real_actions(action).reshape(-1)
        if a.shape != (2,):
            raise ValueError(f"action must have 2 elements (left, right duty), got shape {np.shape(action)}")
        dl, dr = a.tolist()
        if not (math.isfinite(dl) and math.isfinite(dr)):
            raise ValueError(f"action must be finite, got {[dl, dr]}")
        return self.step_clipped(min(1.0, max(-1.0, dl)), min(1.0, max(-1.0, dr)))

    def step_clipped(self, dl: float, dr: float):
        """:meth:`step` of a duty pair already checked finite and clipped to [−1, 1] (Python
        floats): in one compiled call (``_core.step_envs``, which falls back to
        :meth:`_step_reference` for a world it cannot step) or in :meth:`_step_reference`."""
        if self._consts is None:
            return self._step_reference(dl, dr)
        (reward, terminated, truncated, info), = core.compiled.step_envs([self], [[dl, dr]], [True], self._obs1,
                                                                          self._consts)
        return self._obs1[0].copy(), reward, terminated, truncated, info

    def _step_reference(self, dl: float, dr: float):
        """The step in Python: the readable reference of the compiled step (tests hold them
        equal bit for bit); what a world on the Python core, or rendering, runs."""
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        res = self.world.step_period(dl, dr)
        self.steps += 1
        self.inputs.push(res.ticks)
        effort = 0.5 * (abs(dl - self.prev_action[0]) + abs(dr - self.prev_action[1]))
        self.prev_action = (dl, dr)
        self.inputs.set_prev(dl, dr)
        truth = self._truth()
        rewards = self._rewards(res, effort, truth[0], truth[1], truth[4])
        info = self._info(res, rewards, truth)
        terminated = res.collided
        truncated = self.steps >= self.max_steps
        if self.render_mode == "human":
            self.render()
        return self.inputs.observation(), float(sum(rewards.values())), terminated, truncated, info

    # ------------------------------------------------------------------------------------------
    def _rewards(self, res, effort: float, gap: float, bearing: float, body_velocity) -> dict[str, float]:
        w_gap, w_band, w_bear, w_coll, w_lost, w_eff, w_search = self._w
        err = abs(gap - self._d_safe)
        vis = res.leader_echo[0] or res.leader_echo[1]  # what the sensors returned, not geometry
        bearing = abs(bearing)
        return {
            "gap": w_gap * (1.0 - min(err / self._gap_scale, 1.0) if vis else 0.0),
            "in_band": w_band * (1.0 if vis and err <= self._band else 0.0),
            "bearing": -w_bear * (min(bearing / self._half_cone, 1.0) if vis else 1.0),
            "collision": -w_coll * (1.0 if res.collided else 0.0),
            "lost": -w_lost * (0.0 if vis else 1.0),
            "effort": -w_eff * effort,
            "search": 0.0 if vis else w_search * self._search_score(body_velocity),
        }

    def _truth(self) -> tuple[float, float, tuple, tuple, tuple, tuple]:
        """Gap, bearing, both poses, the follower's body velocity and the leader's velocity,
        each read from the world once (:meth:`World.truth`)."""
        return self.world.truth()

    def _search_score(self, body_velocity: tuple[float, float, float]) -> float:
        """1 driving straight ahead at the search speed; 0 standing, at twice that speed, or
        turning at ``search_max_yaw_rate_rad_s``."""
        vx, _, w = body_velocity
        speed = max(0.0, 1.0 - abs(vx / self._search_v - 1.0))
        return speed * max(0.0, 1.0 - abs(w) / self._search_w)

    def _info(self, res, rewards, truth) -> dict[str, Any]:
        w = self.world
        gap, bearing, fpose, lpose, fvel, lvel = truth
        return {
            "rewards": rewards,
            "gap_m": gap,
            "bearing_rad": bearing,
            "collision": res.collided,
            "leader_visible": res.leader_echo[0] or res.leader_echo[1],
            "leader_echo": res.leader_echo,
            "leader_in_beam": res.leader_visible,
            "ticks": res.ticks,
            "echo_us": res.echo_us,
            "energy_j": res.energy_j,
            "follower_pose": fpose,
            "leader_pose": lpose,
            "leader_velocity": lvel,
            "follower_velocity": fvel,
            "scenario": w.scenario.name,
            "t_s": w.t,
        }

    # ------------------------------------------------------------------------------------------
    RESET_OPTIONS = ("scenario",)

    def _check_options(self, options: dict[str, Any] | None) -> dict[str, Any]:
        """``reset(options=...)`` takes only ``RESET_OPTIONS``, a scenario among ``episode.scenarios``."""
        if options is None:
            return {}
        if not isinstance(options, dict):
            raise ValueError(f"reset options must be a dict, got {type(options).__name__}")
        unknown = sorted(set(options) - set(self.RESET_OPTIONS))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; allowed: {list(self.RESET_OPTIONS)}")
        sc = options.get("scenario")
        if "scenario" in options and sc is not None and sc not in self.cfg.episode.scenarios:
            raise ValueError(f"reset option scenario {sc!r} not in episode.scenarios {list(self.cfg.episode.scenarios)}")
        return options

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode")
            return None
        if self.world is None:
            raise RuntimeError("call reset() before render()")
        from sonarfollow.envs.render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.render_mode)
        return self._renderer.draw(self.world)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

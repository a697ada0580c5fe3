"""PPO training: smoke run, resume after a kill, exportable actor, config errors."""

import json

import numpy as np
import yaml
import pytest

from sonarfollow.training import train as tr
from sonarfollow.export.actor import MAX_HIDDEN_LAYERS, MAX_WIDTH, ModelError, load_actor
from sonarfollow.agents.ppo import PolicyAgent
from sonarfollow.envs.config import ConfigError
from sonarfollow.common.jsonio import read_json
from tests.test_jsonio import strict_loads

TINY = {
    "total_timesteps": 1024, "n_envs": 2, "checkpoint_interval_steps": 512,
    "ppo": {"n_steps": 256, "batch_size": 128, "n_epochs": 1},
    "behaviour_cloning": {"episodes": 2, "epochs": 2, "dagger_iterations": 1, "critic_warmup_steps": 256},
    "eval": {"interval_steps": 512, "seeds": 1, "final_seeds": 1, "finalists": 2, "finalist_seeds": 1},
}


@pytest.fixture
def short_env(tmp_path):
    p = tmp_path / "env.yaml"
    p.write_text("episode:\n  duration_s: 2.0\n")
    return str(p)


@pytest.mark.slow
def test_smoke_run_produces_a_model_that_loads_and_acts(tmp_path, short_env):
    run = tr.train(overrides={**TINY, "env_config": short_env}, runs_dir=tmp_path / "runs", final_eval=False)
    assert run.name.startswith("SonarFollow-v0__ppo__0__")
    for f in ("config.yaml", "meta.json", "best_model.zip", "final_model.zip", "checkpoints/latest.zip"):
        assert (run / f).exists(), f
    assert list((run / "tb").rglob("events.*"))
    agent = PolicyAgent.load(run)
    a = agent.act(np.full(12, 0.5, np.float32))
    assert a.shape == (2,) and np.all(np.abs(a) <= 1)
    actor = load_actor(run / "best_model.zip")
    assert len(actor.sizes) - 2 <= MAX_HIDDEN_LAYERS and max(actor.sizes[1:-1]) <= MAX_WIDTH
    assert actor.activation == "relu"
    meta = json.loads((run / "meta.json").read_text())
    assert meta["steps"] >= 1024 and meta["curve"]


class _Saves:
    """A model as _keep_candidate sees it: save(path) writes its name."""

    def __init__(self, name):
        self.name = name

    def save(self, path):
        path.write_text(self.name)


def test_the_periodic_evaluations_best_few_are_kept_as_candidates(tmp_path):
    state: dict = {}
    for step, sc in [(0, 0.1), (1, 0.5), (2, 0.3), (3, 0.3), (4, 0.05), (5, 0.6)]:
        tr._keep_candidate(_Saves(f"m{step}"), tmp_path, state, 3, step, sc)
    assert state["candidates"] == [[5, 0.6], [1, 0.5], [2, 0.3]]  # the tie: the earlier stays
    assert len(list((tmp_path / "candidates").iterdir())) == 5  # the displaced stay until a checkpoint's prune
    tr._prune_candidates(tmp_path, state)
    assert sorted(p.name for p in (tmp_path / "candidates").iterdir()) == ["step_1.zip", "step_2.zip", "step_5.zip"]
    assert (tmp_path / "candidates" / "step_5.zip").read_text() == "m5"


@pytest.mark.slow
def test_the_kept_model_is_the_finalist_best_on_fresh_validation_seeds(tmp_path, short_env, monkeypatch):
    from sonarfollow.evaluation import score as sc

    real = sc.run_suite
    calls = []

    def spy(agent, env_cfg, seeds, *a, seed_base=None, robustness=False, **k):
        calls.append((seed_base, seeds, robustness, env_cfg.randomization.enabled))
        return real(agent, env_cfg, seeds, *a, seed_base=seed_base, robustness=robustness, **k)

    monkeypatch.setattr(sc, "run_suite", spy)
    run = tr.train(overrides={**TINY, "env_config": short_env, "eval": {**TINY["eval"], "interval_steps": 256}},
                   runs_dir=tmp_path / "runs", final_eval=False, workers=1)
    meta = json.loads((run / "meta.json").read_text())
    fin = meta["finalists"]
    assert meta["selection"] == "finalists" and fin["seeds"] == 1 and len(fin["candidates"]) == 2
    best = max(fin["candidates"], key=lambda r: r["score"])
    assert meta["best_step"] == fin["chosen_step"] == best["step"] and meta["best_score"] == best["score"]
    assert best["score"] == (best["nominal"] + best["randomised"]) / 2
    assert (run / "best_model.zip").read_bytes() == (run / "candidates" / f"step_{best['step']}.zip").read_bytes()
    assert len(list((run / "candidates").iterdir())) == 2  # the displaced ones deleted
    # 2 candidates x (nominal, randomised) on 1 fresh seed each, in the nominal world or randomised by the suite
    assert calls == [(tr.FINALIST_SEED_BASE, 1, rob, False) for _ in range(2) for rob in (False, True)]
    # the fresh scores decide, not the periodic ones: the second candidate made the better
    fresh = iter([0.0, 0.0, 1.0, 1.0])
    monkeypatch.setattr(sc, "score", lambda summary: next(fresh))
    state = json.loads((run / "checkpoints" / "state.json").read_text())
    (first, _), (second, _) = state["candidates"]
    chosen = tr.choose_finalist(run, *tr.load_configs(None, {**TINY, "env_config": short_env}), state, workers=1)
    assert chosen["chosen_step"] == second
    assert (run / "best_model.zip").read_bytes() == (run / "candidates" / f"step_{second}.zip").read_bytes()
    assert (run / "best_model.zip").read_bytes() != (run / "candidates" / f"step_{first}.zip").read_bytes()


@pytest.mark.slow
def test_a_killed_run_resumes_with_its_candidates_files(tmp_path, short_env, monkeypatch):
    """A candidate displaced after the last checkpoint keeps its file until the next one: the
    state a resume starts from never lists a deleted file."""
    real_save = tr._atomic_save
    saved = []

    def save_then_die(model, path):
        if path.name == "latest.zip" and len(saved) >= 1:  # the second checkpoint never happens
            raise KeyboardInterrupt
        real_save(model, path)
        if path.name == "latest.zip":
            saved.append(path)

    monkeypatch.setattr(tr, "_atomic_save", save_then_die)
    over = {**TINY, "env_config": short_env, "total_timesteps": 1536, "checkpoint_interval_steps": 768,
            "eval": {**TINY["eval"], "interval_steps": 256}}
    with pytest.raises(KeyboardInterrupt):
        tr.train(overrides=over, runs_dir=tmp_path / "runs", final_eval=False, workers=1)
    monkeypatch.setattr(tr, "_atomic_save", real_save)
    (run,) = list((tmp_path / "runs").iterdir())
    state = json.loads((run / "checkpoints" / "state.json").read_text())
    assert all((run / "candidates" / f"step_{s}.zip").is_file() for s, _ in state["candidates"])
    tr.train(resume=run, final_eval=False, workers=1)
    meta = json.loads((run / "meta.json").read_text())
    assert meta["selection"] == "finalists" and (run / "candidates" / f"step_{meta['best_step']}.zip").is_file()
    assert len(list((run / "candidates").iterdir())) == 2


@pytest.mark.slow
def test_resume_continues_a_killed_run(tmp_path, short_env, monkeypatch):
    """... on episode seeds of its own: SB3 reseeds the envs with the algorithm's seed when it
    builds or loads a model, which would replay the run's opening episodes after each resume."""
    from sonarfollow.training.vec_env import BatchedVecEnv

    real_json, real_reset = tr.write_json, BatchedVecEnv.reset
    first_seeds = []  # of every reset of all the envs (learn() starts with one)
    monkeypatch.setattr(BatchedVecEnv, "reset", lambda self: first_seeds.append(list(self._seeds)) or real_reset(self))

    def write_then_die(path, data):
        real_json(path, data)
        if path.name == "state.json":
            raise KeyboardInterrupt  # the process is killed right after its first checkpoint

    monkeypatch.setattr(tr, "write_json", write_then_die)
    with pytest.raises(KeyboardInterrupt):
        tr.train(overrides={**TINY, "env_config": short_env, "total_timesteps": 2048, "seed": 3},
                 runs_dir=tmp_path / "runs", final_eval=False)
    monkeypatch.setattr(tr, "write_json", real_json)
    (run,) = list((tmp_path / "runs").iterdir())
    state = json.loads((run / "checkpoints" / "state.json").read_text())
    assert 0 < state["num_timesteps"] < 2048
    assert not (run / "final_model.zip").exists()
    tr.train(resume=run, final_eval=False)
    meta = json.loads((run / "meta.json").read_text())
    assert meta["steps"] >= 2048 and (run / "final_model.zip").exists()
    assert first_seeds == [[3000, 3001], [3100, 3101]]  # seed 3's block, then its first resume's


@pytest.mark.parametrize("overrides, match", [
    ({"policy": {"actor": [64, 64], "critic": [64], "log_std_init": -1}}, "at most 2 hidden layers of 1..32"),
    ({"policy": {"actor": [16, 16, 16], "critic": [64], "log_std_init": -1}}, "at most 2"),
    ({"ppo": {"learning_rate": -1.0}}, r"ppo\.learning_rate"),
    ({"n_envz": 4}, "n_envz: unknown key"),
])
def test_bad_config_fails_before_training(tmp_path, overrides, match):
    with pytest.raises(ConfigError, match=match):
        tr.train(overrides=overrides, runs_dir=tmp_path)
    assert not list(tmp_path.iterdir())  # nothing was created


def test_resume_of_a_folder_that_is_not_a_run(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a run folder"):
        tr.train(resume=tmp_path)


@pytest.mark.slow
def test_ship_makes_a_run_the_default_policy(tmp_path, short_env, monkeypatch):
    from sonarfollow.export import ship as shipping

    run = tr.train(overrides={**TINY, "env_config": short_env}, runs_dir=tmp_path / "runs", final_eval=False)
    meta = read_json(run / "meta.json")  # as the run's report leaves it
    tr.write_json(run / "meta.json", {**meta, "final": {"ppo": {"in_band": 0.8}, "s-path": {"in_band": 0.1}}})
    monkeypatch.setattr(shipping, "DEFAULT_MODEL", tmp_path / "shipped" / "policy.zip")
    monkeypatch.setattr(shipping, "GENERATED_DIR", tmp_path / "generated")
    monkeypatch.setattr(shipping, "SHIPPED_REPORT", tmp_path / "shipped" / "report")
    (tmp_path / "shipped" / "report").mkdir(parents=True)  # the evaluations of the policy shipped before
    (tmp_path / "shipped" / "report" / "report.md").write_text("old\n")
    model, moved = shipping.ship(run)
    assert model == tmp_path / "shipped" / "policy.zip"
    # the old report is moved aside, not left to describe the new policy
    assert moved == tmp_path / "shipped" / "report.before-none" and (moved / "report.md").read_text() == "old\n"
    assert not (tmp_path / "shipped" / "report").exists()
    strict_loads((tmp_path / "shipped" / "record.json").read_text())  # what jq or JSON.parse take
    record = read_json(tmp_path / "shipped" / "record.json")
    assert record["seed"] == 0 and record["steps"] >= 1024 and record["config"]["train"]["n_envs"] == 2
    # the run's own suite figures under the pipeline's stage names, whichever made the run
    assert record["final_suite"] == {"baseline": {"in_band": 0.1}, "evaluate": {"in_band": 0.8}}
    assert (tmp_path / "shipped" / "policy.zip").read_bytes() == (run / "best_model.zip").read_bytes()
    # the training world travels with it (QAT fine-tunes in it)
    assert (tmp_path / "shipped" / "config.yaml").read_bytes() == (run / "config.yaml").read_bytes()
    assert (tmp_path / "generated" / "sf_policy_data.h").read_text().startswith("/* GENERATED by sonarfollow export")
    assert PolicyAgent.load(None).act(np.zeros(12, np.float32)).shape == (2,)
    # the header names the shipped path, as an export of the shipped copy does
    assert f"{tmp_path / 'shipped' / 'policy.zip'}" in (tmp_path / "generated" / "sf_policy_data.h").read_text()

    # an export that fails (here: the budget check, as for a model too big for the Uno) replaces
    # nothing and moves no report: a run that differs in its record and its config
    (tmp_path / "shipped" / "report").mkdir()
    (tmp_path / "shipped" / "report" / "report.md").write_text("of the shipped policy\n")
    files = lambda: {p: p.read_bytes() for p in [*(tmp_path / "shipped").rglob("*"), *(tmp_path / "generated").iterdir()]
                     if p.is_file()}  # noqa: E731
    shipped = files()
    tr.write_json(run / "meta.json", {**read_json(run / "meta.json"), "seed": 7})
    (run / "config.yaml").write_text((run / "config.yaml").read_text() + "# changed\n")

    def too_big(q):
        raise ModelError("the model does not fit")

    monkeypatch.setattr("sonarfollow.export.export.check_budget", too_big)
    with pytest.raises(ModelError, match="does not fit"):
        shipping.ship(run)
    assert files() == shipped


@pytest.mark.slow
def test_resume_of_a_run_written_before_schema_versions(tmp_path, short_env):
    """A v1 run folder (no schema_version, the old observation keys) resumes after migration."""
    import yaml

    v1_env = tmp_path / "v1env.yaml"  # an observation v1 could express: the readings and the previous action
    v1_env.write_text("episode:\n  duration_s: 2.0\nobservation:\n  features: [ranges, prev_duty]\n")
    run = tr.train(overrides={**TINY, "env_config": str(v1_env), "total_timesteps": 512}, runs_dir=tmp_path / "runs",
                   final_eval=False)
    saved = yaml.safe_load((run / "config.yaml").read_text())
    for part in ("train", "env"):
        saved[part].pop("schema_version")
    saved["env"]["observation"] = {"history": 3, "include_prev_action": True}
    saved["train"]["total_timesteps"] = 1024
    (run / "config.yaml").write_text(yaml.safe_dump(saved))
    tr.train(resume=run, final_eval=False)
    assert json.loads((run / "meta.json").read_text())["steps"] >= 1024


@pytest.mark.slow
def test_the_runs_report_evaluates_the_nominal_suite_even_after_randomised_training(tmp_path, short_env, monkeypatch):
    """The suite is the nominal world: a run trained with randomisation on reports on the same
    episodes as ``sonarfollow evaluate`` (its observation and rewards, randomisation off)."""
    rand = tmp_path / "rand.yaml"
    rand.write_text("episode:\n  duration_s: 2.0\nrandomization:\n  enabled: true\n")
    run = tr.train(overrides={**TINY, "env_config": str(rand)}, runs_dir=tmp_path / "runs", final_eval=False)
    seen = []
    real = tr.run_suite

    def spy(agent, env_cfg, *a, **k):
        seen.append(env_cfg.randomization.enabled)
        return real(agent, env_cfg, *a, **k)

    monkeypatch.setattr(tr, "run_suite", spy)
    cfg = tr.env_config_from_saved(yaml.safe_load((run / "config.yaml").read_text())["env"], "run")
    assert cfg.randomization.enabled
    tr.report(run, cfg, 1, workers=1)
    assert seen == [False, False]  # the policy and the S-path controller, both nominal


@pytest.mark.slow
def test_learning_rate_anneals_linearly_to_its_final_value(tmp_path, short_env):
    from stable_baselines3 import PPO
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    over = {**TINY, "env_config": short_env, "ppo": {**TINY["ppo"], "n_steps": 64, "batch_size": 64,
                                                           "learning_rate": 1e-3, "learning_rate_final": 1e-4}}
    run = tr.train(overrides=over, runs_dir=tmp_path / "runs", final_eval=False)
    model = PPO.load(run / "final_model.zip", device="cpu")
    assert model.lr_schedule(1.0) == pytest.approx(1e-3) and model.lr_schedule(0.0) == pytest.approx(1e-4)
    (events,) = list((run / "tb").rglob("events.*"))
    acc = EventAccumulator(str(events))
    acc.Reload()
    logged = [e.value for e in acc.Scalars("train/learning_rate")]
    assert len(logged) >= 3 and all(b < a for a, b in zip(logged, logged[1:]))  # falls every update
    assert 1e-4 < logged[-1] < 1e-3
    constant = tr.ppo_kwargs(tr.load_train_config(overrides={"ppo": {"learning_rate_final": None}}).ppo)["learning_rate"]
    assert isinstance(constant, float)  # null keeps SB3's constant rate


@pytest.mark.slow
def test_env_overrides_shape_the_training_world_only(tmp_path, short_env):
    over = {**TINY, "env_config": short_env, "env_overrides": {"randomization": {"nominal_prob": 0.5}}}
    run = tr.train(overrides=over, runs_dir=tmp_path / "runs", final_eval=False)
    saved = yaml.safe_load((run / "config.yaml").read_text())
    assert saved["env"]["randomization"]["nominal_prob"] == 0.5 and saved["env"]["episode"]["duration_s"] == 2.0
    with pytest.raises(ConfigError, match=r"randomization\.nominal_prb"):
        tr.train(overrides={**TINY, "env_overrides": {"randomization": {"nominal_prb": 0.5}}},
                 runs_dir=tmp_path / "bad", final_eval=False)
    assert not (tmp_path / "bad").exists() or not any((tmp_path / "bad").iterdir())  # nothing half-written


@pytest.mark.slow
def test_a_multi_seed_job_reads_its_configs_once(tmp_path, short_env, monkeypatch):
    """A config edited (here: broken) while train --seeds runs does not reach its later seeds."""
    conf = tmp_path / "mine.yaml"
    conf.write_text(yaml.safe_dump({**TINY, "env_config": short_env}))
    real = tr.train

    def train_then_edit(*a, **kw):
        run = real(*a, **kw)
        conf.write_text("total_timesteps: 2048\nn_envz: 3\n")
        return run

    monkeypatch.setattr(tr, "train", train_then_edit)
    runs = tr.train_seeds(str(conf), [0, 1], tmp_path / "runs")
    saved = [yaml.safe_load((r / "config.yaml").read_text())["train"] for r in runs]
    assert [s["seed"] for s in saved] == [0, 1] and all(s["total_timesteps"] == 1024 for s in saved)
    assert runs[1].name.startswith("SonarFollow-v0__mine__1__")


@pytest.mark.slow
def test_the_randomisation_ramps_in_from_the_nominal_world(tmp_path):
    """``nominal_ramp_steps``: the share of nominal episodes falls 1 → nominal_prob, logged per
    rollout; over a world that is not randomised it does nothing."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    over = {**TINY, "env_config": "configs/env/randomized.yaml", "nominal_ramp_steps": 1024,
            "env_overrides": {"episode": {"duration_s": 2.0}, "randomization": {"nominal_prob": 0.25}},
            "ppo": {**TINY["ppo"], "n_steps": 64, "batch_size": 64}}
    cfg, env_cfg = tr.load_configs(overrides=over)
    assert [tr.nominal_share(cfg, env_cfg, s) for s in (0, 512, 1024, 5000)] == [1.0, 0.625, 0.25, 0.25]
    off = tr.load_train_config(overrides={"nominal_ramp_steps": 0})
    assert tr.nominal_share(off, env_cfg, 0) == 0.25
    run = tr.train(overrides=over, runs_dir=tmp_path / "runs", final_eval=False)
    (events,) = list((run / "tb").rglob("events.*"))
    acc = EventAccumulator(str(events))
    acc.Reload()
    logged = [e.value for e in acc.Scalars("train/nominal_share")]
    assert len(logged) >= 3 and logged[0] > logged[-1] and all(b <= a for a, b in zip(logged, logged[1:]))
    assert logged[-1] == pytest.approx(0.25, abs=0.2)
    nominal = tr.load_configs(overrides={"env_config": None, "nominal_ramp_steps": 1024})
    assert not tr.ramps(*nominal) and tr.nominal_share(*nominal, 0) == 0.25  # nothing to phase in


# -- two jobs at once: nothing of one overwrites the other's ------------------------------------------
def test_two_multi_seed_jobs_started_in_the_same_second_keep_both_tables(tmp_path, monkeypatch):
    """Two ``train --seeds 0`` of one config started together: their run folders are
    ``…073915`` and ``…073915__2``, and so are their tables (each written only as a new file)."""
    from sonarfollow.evaluation import evaluate as ev

    def same_second(config=None, runs_dir="runs", configs=None, **kw):
        run = tr.new_run_dir(tmp_path, f"{tr.ENV_ID}__mine__{configs[0].seed}__20250101-073915")
        tr.write_json(run / "meta.json", {"final": {"ppo": {"job": str(run)}, "s-path": {}}})
        return run

    monkeypatch.setattr(tr, "train", same_second)
    monkeypatch.setattr(ev, "multi_seed_table", lambda by_seed: json.dumps(by_seed))
    monkeypatch.setattr(tr, "comparison_table", lambda rows: "")
    conf = tmp_path / "mine.yaml"
    conf.write_text("total_timesteps: 1024\n")
    first = tr.train_seeds(str(conf), [0], tmp_path)
    second = tr.train_seeds(str(conf), [0], tmp_path)
    assert [first[0].name, second[0].name] == [f"SonarFollow-v0__mine__0__20250101-073915{s}" for s in ("", "__2")]
    tables = sorted(p.name for p in tmp_path.glob("seeds__*"))
    assert tables == ["seeds__mine__0__20250101-073915.md", "seeds__mine__0__20250101-073915__2.md"]
    for run, table in zip((first[0], second[0]), tables):
        assert f"* {run}\n" in (tmp_path / table).read_text() and str(run) in (tmp_path / table).read_text()


def test_a_table_is_written_only_as_a_new_file(tmp_path):
    from concurrent.futures import ThreadPoolExecutor

    a = tr._write_new(tmp_path, "seeds__x__0", "first\n")
    b = tr._write_new(tmp_path, "seeds__x__0", "second\n")
    assert (a.name, b.name) == ("seeds__x__0.md", "seeds__x__0__2.md")
    assert a.read_text() == "first\n" and b.read_text() == "second\n"
    with ThreadPoolExecutor(8) as pool:  # at once: every one its own file, complete
        paths = list(pool.map(lambda i: tr._write_new(tmp_path, "same", f"job {i}\n"), range(16)))
    assert len(set(paths)) == 16 and sorted(p.read_text() for p in paths) == sorted(f"job {i}\n" for i in range(16))
    assert not list(tmp_path.glob(".*"))  # no temporary file left


def test_run_folders_made_at_once_are_all_distinct(tmp_path):
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(8) as pool:
        dirs = list(pool.map(lambda _: tr.new_run_dir(tmp_path / "runs", "SonarFollow-v0__ppo__0__20250101-073915"),
                             range(16)))
    assert len(set(dirs)) == 16 and all(d.is_dir() for d in dirs)
    assert tr.run_suffix(dirs[0], "ppo", 0).startswith("20250101-073915")


# -- the training config: strict ------------------------------------------------------------------
@pytest.mark.parametrize("overrides, key, says", [
    ({"ppo": {"n_epochs": "4"}}, "ppo.n_epochs", "not the text '4'"),
    ({"ppo": {"learning_rate": "3e-5"}}, "ppo.learning_rate", "write 3.0e-5"),
    ({"behaviour_cloning": {"enabled": "yes"}}, "behaviour_cloning.enabled", "true or false, not 'yes'"),
    ({"policy": {"asymmetric": 1}}, "policy.asymmetric", "true or false, not 1"),
    ({"seed": True}, "seed", "a whole number, not the boolean true"),
    ({"ppo": {"gamma": True}}, "ppo.gamma", "a number, not the boolean true"),
    ({"n_envs": 2.0}, "n_envs", "a whole number, not 2.0 (write 2)"),
    ({"eval": {"seeds": 1.5}}, "eval.seeds", "a whole number, not 1.5"),
    ({"policy": {"actor": [16, 16.0]}}, "policy.actor.1", "valid integer"),
    ({"policy": {"actor": "16"}}, "policy.actor", "valid tuple"),
    ({"ppo": {"learning_rate": float("inf")}}, "ppo.learning_rate", "finite number"),
    ({"ppo": {"clip_range": float("nan")}}, "ppo.clip_range", "finite number"),
    ({"ppo": {"learning_rate": 2.0}}, "ppo.learning_rate", "less than or equal to 1"),
    ({"ppo": {"n_epochs": 1000}}, "ppo.n_epochs", "less than or equal to 100"),
    ({"ppo": {"max_grad_norm": 1e6}}, "ppo.max_grad_norm", "less than or equal to 100"),
    ({"total_timesteps": 10**12}, "total_timesteps", "less than or equal to 1000000000"),
    ({"policy": {"log_std_init": 3.0}}, "policy.log_std_init", "less than or equal to 1"),
    ({"policy": {"critic": [0]}}, "policy", "critic [0]"),
    ({"eval": {"finalists": 0}}, "eval.finalists", "greater than or equal to 1"),
    ({"env_config": 3}, "env_config", "valid string"),
    ({"ppo": {"batch_size": 8192}}, "ppo.batch_size 8192", "more than one rollout holds"),
])
def test_the_training_config_takes_no_coercion_and_no_value_out_of_range(tmp_path, overrides, key, says):
    with pytest.raises(ConfigError) as exc:  # (over tiny budgets: were it taken, the training would be short)
        tr.train(overrides=tr.deep_merge(TINY, overrides), runs_dir=tmp_path / "runs", final_eval=False)
    assert key in str(exc.value) and says in str(exc.value), str(exc.value)
    assert not (tmp_path / "runs").exists()  # refused before any run folder


def test_what_train_wrote_reloads_from_its_run_folder():
    """A saved config: tuples dumped as lists, a float written as an int (``gamma: 1``) by hand
    or by an older sonarfollow, an ``int`` where a float is due — all as they were."""
    cfg = tr.load_train_config(overrides={"ppo": {"gamma": 1, "ent_coef": 0}, "policy": {"log_std_init": -1}})
    saved = yaml.safe_load(yaml.safe_dump(tr.dump_train_config(cfg)))
    assert saved["policy"]["actor"] == [16, 16] and saved["ppo"]["gamma"] == 1
    assert tr.train_config_from_saved(saved, "saved") == cfg
    v1 = {k: v for k, v in saved.items() if k != "schema_version"}
    v1["policy"] = {k: v for k, v in v1["policy"].items() if k != "asymmetric"}
    v1["ppo"] = {k: v for k, v in v1["ppo"].items() if k != "target_kl"}
    assert tr.train_config_from_saved(v1, "v1").policy.actor == (16, 16)


def test_the_env_configs_strictness_is_unchanged():
    """Only the training config's sections are strict: the shared StrictModel (the env
    config's) still refuses unknown keys and takes what it took."""
    from sonarfollow.common.config import StrictModel
    from sonarfollow.envs.config import load_env_config

    assert StrictModel.model_config["strict"] is False and StrictModel.model_config["extra"] == "forbid"
    assert issubclass(tr.TrainConfig, tr._TrainModel) and tr._TrainModel.model_config["strict"] is True
    assert load_env_config(overrides={"episode": {"duration_s": 2}}).episode.duration_s == 2.0
    sections = {f.annotation for f in tr.TrainConfig.model_fields.values() if isinstance(f.annotation, type)
                and issubclass(f.annotation, tr.StrictModel)}
    assert sections == {tr.PolicyConfig, tr.PPOParams, tr.BCConfig, tr.EvalConfig}
    assert all(issubclass(s, tr._TrainModel) for s in sections)

"""Every seeded purpose draws from its own block: training's checks, the export's calibration and
fine-tuning rollouts, the choices between models and the suites never share an episode seed."""

from sonarfollow.evaluation import evaluate as ev
from sonarfollow.envs.config import SCENARIOS
from sonarfollow.envs.robustness import ROBUSTNESS_SEED_BASE
from sonarfollow.evaluation import fidelity
from sonarfollow.training import teacher, train
from sonarfollow.export import qat


def _block(base, stride, per_scenario, n_scen, rounds=((0, 0),)):
    return {base + off + stride * i + k for _, off in rounds for i in range(n_scen) for k in range(per_scenario)}


def test_the_seed_blocks_are_disjoint():
    n = len(SCENARIOS)
    max_rounds = (qat.HELD_OUT_SEED_BASE - qat.QAT_SEED_BASE) // 10_000 - 1  # QATConfig's own limit
    blocks = {
        "calibration": _block(900_000, 100, 99, n),
        "QAT rounds": _block(qat.QAT_SEED_BASE, 100, 99, n, [(r, 10_000 * r) for r in range(max_rounds + 1)]),
        "QAT choice": _block(qat.SELECT_SEED_BASE, 100, 99, n),
        "QAT held-out": _block(qat.HELD_OUT_SEED_BASE, 100, 99, n),
        "suite": _block(ev.EVAL_SEED_BASE, 1000, 1000, n),
        "periodic evaluation": _block(ev.VALIDATION_SEED_BASE, 1000, 50, n),
        "finalists": _block(ev.FINALIST_SEED_BASE, 1000, 50, n),
        "compare": _block(ev.COMPARE_SEED_BASE, 1000, 100, n),
        "int8-check": _block(ev.FLOOR_SEED_BASE, 1000, 100, n),
        "sensitivity": _block(ev.SENSITIVITY_SEED_BASE, 1000, 100, n),
        "fidelity": _block(fidelity.FIDELITY_SEED_BASE, 1000, 200, n),
        "scenario flags (tests)": _block(ev.VALIDATION_SEED_BASE + 900, 1000, 5, n),
        "robustness suite": _block(ROBUSTNESS_SEED_BASE, 1000, 1000, n),
        # training-side: behaviour cloning's rollouts (BCConfig's bounds), seeds 0..399
        "behaviour cloning": {train.BC_SEED_BASE + 1000 * s + 100 * r + k for s in range(400)
                              for r in range(train.BCConfig.model_fields["dagger_iterations"].metadata[1].le + 1)
                              for k in range(train.BCConfig.model_fields["episodes"].metadata[1].le)},
        # the teacher's fine-tunes (up to 64 envs a seed) and DAgger rounds, seeds 0..399
        "teacher fine-tunes": {teacher.FINE_TUNE_SEED_BASE + 1000 * s + i for s in range(400) for i in range(64)},
        "teacher DAgger": {teacher.DAGGER_SEED_BASE + 10_000 * s + 100 * r + k for s in range(400)
                           for r in range(teacher.MAX_ROUNDS + 1) for k in range(teacher.MAX_EPISODES)},
    }
    names = list(blocks)
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            shared = blocks[names[a]] & blocks[names[b]]
            assert not shared, f"{names[a]} and {names[b]} share seeds, e.g. {min(shared)}"
    assert n <= 50, "the export's rollouts step 100 seeds a scenario within blocks 10,000 apart"

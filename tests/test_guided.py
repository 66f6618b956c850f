"""The options of the guided loop (issue 29) against hand computations: the imitation targets and term, the
capped solves kept, the warm-start statistics, the held-out diagnostics, and the best policy on the validation
set (its set, its choice, its file, resume and ``TrainResult.policy``)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cacto_envs
from cacto_algo import buffer as replay
from cacto_algo import diagnostics, evaluate, losses, networks, phase, selection, training, update
from cacto_algo.config import CactoConfig, NetworkConfig
from cacto_envs import functional
from tests.test_losses import BATCH, NORMALIZER, PARAMS, TASK, _layers, _net

NET = NetworkConfig(critic_widths=(16, 16), actor_widths=(16, 16))


# ---- the imitation targets and term -------------------------------------------------------------------------


def test_solution_actions_are_the_controls_as_actions_clipped_with_a_zero_terminal_row():
    us = jnp.asarray([[1.0], [-2.0], [3.0], [0.5]])  # u_max 2: actions 0.5, -1, 1.5 -> 1 (clipped), 0.25
    a = np.asarray(replay.solution_actions(TASK, PARAMS, us))
    np.testing.assert_allclose(a[:, 0], [0.5, -1.0, 1.0, 0.25, 0.0])


def test_a_buffer_with_actions_stores_each_kept_solutions_actions_in_order():
    buf = replay.empty_buffer(64, TASK.state_dim, action_dim=TASK.control_dim)
    assert replay.empty_buffer(64, TASK.state_dim).data.action is None
    key = jax.random.PRNGKey(0)
    xs = jax.random.normal(key, (3, TASK.horizon + 1, TASK.state_dim))
    us = jax.random.uniform(key, (3, TASK.horizon, 1), minval=-2.0, maxval=2.0)
    vg = jnp.zeros_like(xs)
    buf = replay.add_solutions(buf, TASK, PARAMS, xs, us, vg, jnp.asarray([True, False, True]), n=3)
    per = TASK.horizon + 1
    assert int(buf.size) == 2 * per
    expected = np.concatenate([np.asarray(replay.solution_actions(TASK, PARAMS, us[i])) for i in (0, 2)])
    np.testing.assert_allclose(np.asarray(buf.data.action[: 2 * per]), expected, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(buf.data.x[:per]), np.asarray(xs[0]))


def _with_actions(batch, actions):
    return dataclasses.replace(batch, action=jnp.asarray(actions, jnp.float32))


def test_the_imitation_term_is_w_times_the_mean_squared_action_error_over_non_terminal_samples():
    net = _net()
    critic, _, actor = _layers(net)
    targets = np.asarray([[0.3], [-0.8], [0.9]], np.float32)  # the third sample is terminal (BATCH.terminal)
    batch = _with_actions(BATCH, targets)

    def fn(w):
        return losses.actor_loss(
            actor, critic, NORMALIZER, batch, net=net, task=TASK, params=PARAMS, imitation_weight=w
        )

    (l0, m0), (l5, m5) = fn(0.0), fn(5.0)
    mu = np.asarray(
        jax.vmap(lambda x: networks.actor_apply(net, actor, NORMALIZER, TASK.observation(x, PARAMS)))(BATCH.x)
    )
    nonterminal = ~np.asarray(BATCH.terminal)
    hand = np.mean(np.sum((mu - targets) ** 2, axis=-1)[nonterminal])
    np.testing.assert_allclose(float(m0["actor_imitation"]), hand, rtol=1e-5)
    np.testing.assert_allclose(float(l5) - float(l0), 5.0 * hand, rtol=1e-4)
    assert float(m5["actor_loss"]) == pytest.approx(float(m0["actor_loss"]))  # the Q mean is logged alone
    assert (
        "actor_imitation"
        not in losses.actor_loss(actor, critic, NORMALIZER, BATCH, net=net, task=TASK, params=PARAMS)[1]
    )
    with pytest.raises(ValueError, match="imitation_weight"):
        losses.actor_loss(actor, critic, NORMALIZER, BATCH, net=net, task=TASK, params=PARAMS, imitation_weight=1.0)


def test_the_imitation_gradient_pulls_the_actor_to_the_targets():
    """Descending the imitation term alone (no Q: a critic of zeros) moves mu toward a_TO."""
    net = _net()
    critic, _, actor = _layers(net)
    zero_critic = jax.tree_util.tree_map(jnp.zeros_like, critic)
    targets = np.asarray([[0.6], [-0.6], [0.0]], np.float32)
    batch = _with_actions(BATCH, targets)

    def loss(a):
        return losses.actor_loss(
            a, zero_critic, NORMALIZER, batch, net=net, task=TASK, params=PARAMS, imitation_weight=1.0
        )

    @jax.jit
    def step(a):
        g = jax.grad(lambda a: loss(a)[0])(a)
        return jax.tree_util.tree_map(lambda p, d: p - 0.05 * d, a, g)

    before = float(loss(actor)[1]["actor_imitation"])
    for _ in range(50):
        actor = step(actor)
    assert float(loss(actor)[1]["actor_imitation"]) < 0.5 * before


# ---- the TO phase: capped solves kept, warm-start statistics -------------------------------------------------


def test_keep_capped_turns_off_the_convergence_requirement_of_every_phase_solve():
    base = CactoConfig.for_task("CactoPointMass-v0")
    task = cacto_envs.make_task("CactoPointMass-v0")
    for warm in ("naive", "actor"):
        assert phase.ilqr_config(task, base, warm).require_convergence
        assert not phase.ilqr_config(task, base.replace(to_keep_capped=True), warm).require_convergence
    with pytest.raises(ValueError, match="to_keep_capped"):
        base.replace(to_keep_capped=1)


def test_warm_start_statistics_match_the_objectives():
    task = cacto_envs.make_task("CactoToy1D-v0")
    params = task.default_params()
    x0s = jax.vmap(lambda k: task.sample_initial_state(k, params))(jax.random.split(jax.random.PRNGKey(0), 6))
    low, high = task.control_bounds(params)
    actor_us = jnp.broadcast_to(jnp.linspace(-1.0, 1.0, 6)[:, None, None] * high, (6, task.horizon, task.control_dim))
    objective = jax.vmap(lambda x0, us: functional.objective(task, params, x0, us))
    naive_us = jax.vmap(task.naive_controls, in_axes=(0, None))(x0s, params)
    j_a, j_n = np.asarray(objective(x0s, actor_us)), np.asarray(objective(x0s, naive_us))
    beats = j_a <= j_n
    assert 0 < beats.sum() < 6  # the test can tell the two apart
    config = CactoConfig.for_task("CactoToy1D-v0")
    us, share, stats = phase.warm_starts(task, params, config, x0s, actor_us)
    assert share == 1.0 and np.array_equal(np.asarray(us), np.asarray(actor_us))
    assert stats["to_actor_beats_naive"] == pytest.approx(beats.mean())
    assert stats["to_actor_warm_cost"] == pytest.approx(np.median(j_a), rel=1e-5)
    assert stats["to_naive_warm_cost"] == pytest.approx(np.median(j_n), rel=1e-5)
    us, share, _ = phase.warm_starts(task, params, config.replace(to_warm_start_fallback=True), x0s, actor_us)
    assert share == pytest.approx(beats.mean())
    expected = np.where(beats[:, None, None], np.asarray(actor_us), np.asarray(naive_us))
    np.testing.assert_allclose(np.asarray(us), expected)


# ---- the held-out diagnostics --------------------------------------------------------------------------------


def test_fresh_solution_diagnostics_match_a_hand_computation():
    task = cacto_envs.make_task("CactoToy1D-v0")
    params = task.default_params()
    nets = update.init_networks(jax.random.PRNGKey(1), CactoConfig.for_task(task.id, network=NET).update, task, params)
    key = jax.random.PRNGKey(2)
    x0s = jax.vmap(lambda k: task.sample_initial_state(k, params))(jax.random.split(key, 3))
    us = jax.random.uniform(key, (3, task.horizon, task.control_dim), minval=-0.5, maxval=0.5)
    xs = jax.vmap(lambda x0, u: functional.rollout(task, params, x0, u))(x0s, us)
    xs = xs.at[1].set(jnp.nan)  # a dropped solution's values never reach the measures
    sol = type("Sol", (), {"xs": xs, "us": us, "value_grad": jnp.zeros_like(xs)})
    keep = np.asarray([True, False, True])
    out = diagnostics.fresh_solutions(task, params, NET, nets, sol, keep)
    values, targets, gaps, v0, t0 = [], [], [], [], []
    for b in (0, 2):
        costs = list(np.asarray(jax.vmap(lambda x, u: task.running_cost(x, u, params))(xs[b, :-1], us[b])))
        costs.append(float(task.terminal_cost(xs[b, -1], params)))
        ctg = np.cumsum(costs[::-1])[::-1][:-1]  # from x_k, k < T
        v = [
            float(networks.state_value(NET, nets.critic, nets.normalizer, task, params, xs[b, k]))
            for k in range(task.horizon)
        ]
        obs = jax.vmap(lambda x: task.observation(x, params))(xs[b, :-1])
        mu = np.asarray(networks.make_policy(NET, nets.actor, nets.normalizer)(obs))
        a = np.clip(np.asarray(jax.vmap(lambda u: functional.control_to_action(task, params, u))(us[b])), -1, 1)
        values += v
        targets += list(ctg)
        gaps += list(np.sum((mu - a) ** 2, axis=-1))
        v0.append(v[0])
        t0.append(ctg[0])
    values, targets = np.asarray(values), np.asarray(targets)
    rmse = np.sqrt(np.mean((values - targets) ** 2))
    assert out["critic_fresh_rmse"] == pytest.approx(rmse, rel=1e-4)
    assert out["critic_fresh_rel"] == pytest.approx(rmse / np.std(targets), rel=1e-4)
    assert out["critic_fresh_rmse_x0"] == pytest.approx(np.sqrt(np.mean((np.asarray(v0) - t0) ** 2)), rel=1e-4)
    assert out["actor_fresh_gap"] == pytest.approx(np.mean(gaps), rel=1e-4)
    assert diagnostics.fresh_solutions(task, params, NET, nets, sol, np.zeros(3, bool)) == {}


# ---- the best policy on the validation set -------------------------------------------------------------------


def test_the_validation_set_never_meets_the_evaluation_grid():
    for task_id in ("CactoPointMass-v0", "CactoDubinsCar-v0"):
        task = cacto_envs.make_task(task_id)
        params = task.default_params()
        val = selection.validation_set(task, params)
        grid = evaluate.hard_region_grid(task, params)
        pos_val = np.asarray(jax.vmap(lambda x, t=task, p=params: t.position(x, p))(jnp.asarray(val)))
        assert len(val) >= 32
        # every validation point is half a cell off the grid in both coordinates
        assert np.allclose(np.abs(pos_val - np.round(pos_val - 0.5) - 0.5), 0.0, atol=1e-3)
        assert not np.isin(pos_val.round(3), grid.points.round(3)).all(axis=1).any()
    task = cacto_envs.make_task("CactoToy1D-v0")
    params = task.default_params()
    val = selection.validation_set(task, params)
    keys = jax.random.split(jax.random.PRNGKey(0), training.GENERIC_EVAL_STATES)  # the evaluation's draw
    x0s = np.asarray(jax.vmap(lambda k: task.sample_initial_state(k, params))(keys))
    assert val.shape == x0s.shape and not np.isin(val[:, 0], x0s[:, 0]).any()


def test_improves_is_strict_and_ignores_non_finite_costs():
    best = selection.Best(actor=[], iteration=1, updates=10, validation_cost=-5.0)
    assert selection.improves(None, 3.0) and selection.improves(best, -5.1)
    assert not selection.improves(best, -5.0) and not selection.improves(None, float("inf"))
    assert not selection.improves(best, float("nan"))


TINY = CactoConfig.for_task(
    "CactoToy1D-v0",
    total_updates=60,
    updates_schedule=(20,),
    batch_size=64,
    to_problems=16,
    chunk=10,
    buffer_size=4096,
    network=NET,
    actor_imitation_weight=1.0,
    to_keep_capped=True,
)


@pytest.fixture(scope="module")
def guided_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("guided") / "run"
    return training.train("CactoToy1D-v0", TINY, seed=0, run_dir=run_dir, progress=False)


def test_a_run_keeps_its_best_policy_and_says_which_it_is(guided_run):
    r = guided_run
    costs = [m["validation_cost"] for m in r.metrics]
    best_i = int(np.argmin(costs))  # the first of equal minima
    assert r.best is not None and r.best.iteration == best_i + 1 and r.best.validation_cost == costs[best_i]
    assert [m["best_iteration"] for m in r.metrics][-1] == best_i + 1
    for m in r.metrics:
        for key in ("critic_fresh_rel", "actor_fresh_gap", "actor_imitation"):
            assert np.isfinite(m[key]), key
    assert "beats_naive" in r.final_eval["policy"]
    # the best actor is the one saved, and the policies differ when the best is not the newest
    loaded = training.load_run(r.run_dir)
    assert loaded.best.iteration == r.best.iteration
    for a, b in zip(jax.tree_util.tree_leaves(loaded.best.actor), jax.tree_util.tree_leaves(r.best.actor)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    task = cacto_envs.make_task("CactoToy1D-v0")
    obs = jnp.zeros((2, task.observation_dim))
    same = np.allclose(np.asarray(r.policy("best")(obs)), np.asarray(r.policy("last")(obs)))
    assert same == (r.best.iteration == r.progress.iteration)
    with pytest.raises(ValueError, match="which"):
        r.policy("newest")


@pytest.mark.slow
def test_a_resumed_run_has_the_straight_runs_best_policy(guided_run, tmp_path):
    first = training.train(
        "CactoToy1D-v0", TINY.replace(total_updates=20), seed=0, run_dir=tmp_path / "r", progress=False
    )
    assert first.best is not None
    resumed = training.train("CactoToy1D-v0", TINY, seed=0, run_dir=tmp_path / "r", resume=True, progress=False)
    assert resumed.best.iteration == guided_run.best.iteration
    assert resumed.best.validation_cost == pytest.approx(guided_run.best.validation_cost)


@pytest.mark.slow
def test_keep_best_off_writes_no_best_policy(tmp_path):
    r = training.train(
        "CactoToy1D-v0", TINY.replace(total_updates=20, keep_best=False), seed=0, run_dir=tmp_path / "r", progress=False
    )
    assert r.best is None and not (tmp_path / "r" / selection.BEST_DIR).exists()
    assert "validation_cost" not in r.metrics[-1]
    obs = jnp.zeros((1, cacto_envs.make_task("CactoToy1D-v0").observation_dim))
    assert np.array_equal(np.asarray(r.policy("best")(obs)), np.asarray(r.policy()(obs)))


# ---- the iLQR budgets of a task without a calibrated row ------------------------------------------------------


def _toy_copy():
    """A third party's copy of the 1-D toy: the same task under an id that has no row in trajopt_defaults."""
    return dataclasses.replace(cacto_envs.make_task("CactoToy1D-v0"), id="UncalibratedToyCopy-v0")


def test_to_max_iter_sets_the_phase_budgets_and_checks_its_values():
    task = cacto_envs.make_task("CactoPointMass-v0")
    base = CactoConfig.for_task("CactoPointMass-v0")
    table = {w: phase.ilqr_config(task, base, w).max_iter for w in ("naive", "actor")}
    assert table == {"naive": 177, "actor": 42}  # trajopt_defaults' row
    config = base.replace(to_max_iter=[90, 11])
    assert config.to_max_iter == (90, 11)
    assert phase.ilqr_config(task, config, "naive").max_iter == 90
    assert phase.ilqr_config(task, config, "actor").max_iter == 11
    assert phase.ilqr_config(task, config.replace(to_budget="naive"), "actor").max_iter == 90
    assert CactoConfig.from_dict(config.to_dict()) == config  # through config.json
    for bad in ((0, 5), (5,), (5, 2.5), (True, 3), "ab"):
        with pytest.raises(ValueError, match="to_max_iter"):
            base.replace(to_max_iter=bad)


def test_a_task_without_a_row_is_calibrated_once_and_a_resumed_run_keeps_its_budgets(monkeypatch):
    from cacto_algo.trajopt import calibration

    builtin = cacto_envs.make_task("CactoToy1D-v0")
    config = CactoConfig.for_task(builtin.id)
    assert phase.calibrated_config(builtin, builtin.default_params(), config) is config  # has a row
    copy = _toy_copy()
    params = copy.default_params()
    lines = []
    got = phase.calibrated_config(copy, params, config, log=lines.append)
    cal = calibration.calibrate(copy, params, n_starts=phase.CALIBRATION_STARTS, cap=phase.CALIBRATION_CAP)
    assert got.to_max_iter == (cal.budget.naive, cal.budget.actor)
    # the budgets are the percentiles of the iterations to converge (unconverged counted as the cap)
    assert cal.budget.naive == int(np.ceil(np.percentile(cal.iterations, 99)))
    assert cal.budget.actor == int(np.ceil(np.percentile(cal.iterations, 50)))
    assert 1 <= got.to_max_iter[1] <= got.to_max_iter[0] < phase.CALIBRATION_CAP
    assert len(lines) == 1 and "UncalibratedToyCopy-v0" in lines[0]
    assert got.replace(to_max_iter=None) == config  # nothing else changes

    def no_calibration(*args, **kwargs):
        raise AssertionError("calibrated again")

    monkeypatch.setattr(calibration, "calibrate", no_calibration)
    assert phase.calibrated_config(copy, params, config, saved=got).to_max_iter == got.to_max_iter  # resume
    named = config.replace(to_max_iter=(7, 3))
    assert phase.calibrated_config(copy, params, named) is named  # the user's budgets stand


@pytest.mark.slow
def test_a_run_of_a_task_without_a_row_records_its_calibrated_budgets_and_resumes_with_them(tmp_path, monkeypatch):
    from cacto_algo import run
    from cacto_algo.trajopt import calibration

    copy = _toy_copy()
    first = training.train(copy, TINY.replace(total_updates=20), seed=0, run_dir=tmp_path / "r", progress=False)
    saved = run.saved_config(tmp_path / "r", resume=True)
    assert saved.to_max_iter is not None and first.config.to_max_iter == saved.to_max_iter
    assert first.metrics[0]["to_max_iter"] == saved.to_max_iter[0]  # the first phase: the naive budget

    def no_calibration(*args, **kwargs):
        raise AssertionError("calibrated again")

    monkeypatch.setattr(calibration, "calibrate", no_calibration)
    resumed = training.train(copy, TINY, seed=0, run_dir=tmp_path / "r", resume=True, progress=False)
    assert resumed.config.to_max_iter == saved.to_max_iter and resumed.progress.updates > 20

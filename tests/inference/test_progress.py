"""The chains' progress (bayesfoot.inference.progress, .chunked): what it shows, that it leaves the draws alone (those
of numpyro's MCMC), and that the sampler's programs go to the persistent compilation cache."""

from __future__ import annotations

import io
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bayesfoot.inference.progress import ChainMonitor, format_seconds, progress_mode, report_interval, terminal_size


def feed(monitor: ChainMonitor, chains, total: int, divergent=(), every: int = 1) -> None:
    """Reports as the sampler sends them: chains in step, iteration 1, every ``every``, the ends, divergences."""
    for i in range(1, total + 1):
        for c in chains:
            if i == 1 or i % every == 0 or i in (monitor.warmup, total) or (c, i) in divergent:
                monitor(c, i, 0.5 / i, (c, i) in divergent)


def test_lines_say_each_tenth_of_each_phase_without_carriage_returns():
    lines = []
    monitor = ChainMonitor(2, 30, 20, "lines", log=lines.append)
    feed(monitor, [0, 1], 50, divergent={(0, 5), (1, 7), (1, 40)})
    text = "\n".join(lines)
    assert "\r" not in text
    warm = [int(m) for m in re.findall(r"^stage: warm-up (\d+)/30 \(chains 1-2\)", text, re.M)]
    samp = [int(m) for m in re.findall(r"^stage: sampling (\d+)/20 \(chains 1-2\)", text, re.M)]
    assert warm == [0, 3, 6, 9, 12, 15, 18, 21, 24, 27, 30]
    assert samp == [0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20]
    assert "warm-up 30/30 (chains 1-2), step size 0.0167, 2 divergent" in text  # both warm-up divergences
    assert "sampling 20/20 (chains 1-2), step size 0.01, 1 divergent" in text  # chain 2's at iteration 40
    assert "left" in lines[5] and "left" not in lines[-1]


def test_lines_and_bars_follow_more_draws():
    """After ``extend`` the lines count the sampling phase against the new total, each tenth once, and a bar's
    total grows."""
    lines = []
    monitor = ChainMonitor(2, 30, 20, "lines", log=lines.append)
    feed(monitor, [0, 1], 50)
    monitor.extend(40)
    for i in range(51, 71):
        for c in (0, 1):
            monitor(c, i, 0.01, False)
    after = [int(m) for m in re.findall(r"^stage: sampling (\d+)/40 ", "\n".join(lines), re.M)]
    assert after == [20, 24, 28, 32, 36, 40] and "left" not in lines[-1]
    stream = io.StringIO()
    bars = ChainMonitor(1, 2, 2, "bars", stream=stream)
    feed(bars, [0], 4)
    bars.extend(5)
    bars(0, 7, 0.1, False)
    assert "7/7" in stream.getvalue()
    bars.close()


def test_lines_follow_the_slowest_chain():
    lines = []
    monitor = ChainMonitor(2, 10, 10, "lines", log=lines.append)
    for i in range(1, 11):
        monitor(0, i, 0.1, False)  # chain 1 ahead; chain 2 has not reported yet
    assert len(lines) == 1 and lines[0].startswith("stage: warm-up 0/10 (chains 1-2), step size 0.1,")
    monitor(1, 5, 0.2, False)
    assert lines[-1].startswith("stage: warm-up 5/10 (chains 1-2), step size 0.1-0.2")


def test_bars_show_each_chain_its_phase_count_and_step_size():
    out = io.StringIO()
    monitor = ChainMonitor(2, 6, 4, "bars", stream=out)
    feed(monitor, [0, 1], 10, divergent={(1, 8)})
    monitor.close()
    text = out.getvalue()
    for c in (1, 2):
        warm = set(re.findall(rf"chain {c} warm-up +\d+%\|[^|]*\| (\d+)/10", text))
        samp = set(re.findall(rf"chain {c} sampling +\d+%\|[^|]*\| (\d+)/10", text))
        assert warm == {"0", "1", "2", "3", "4", "5"} and samp == {"6", "7", "8", "9", "10"}
    assert "step 0.05, 1 divergent" in text and "step 0.05, 0 divergent" in text  # chain 2's, chain 1's
    assert "<" in text  # tqdm's time left


def test_a_terminal_of_size_zero_gets_a_usable_size(monkeypatch):
    import os
    import shutil

    monkeypatch.setattr(shutil, "get_terminal_size", lambda fallback: os.terminal_size((0, 0)))
    assert terminal_size() == (100, 24)
    monkeypatch.setattr(shutil, "get_terminal_size", lambda fallback: os.terminal_size((132, 50)))
    assert terminal_size() == (132, 50)


def test_mode_follows_the_stream():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    assert progress_mode(True, Tty()) == "bars"
    assert progress_mode(True, io.StringIO()) == "lines"
    assert progress_mode(False, Tty()) == "off"
    quiet = ChainMonitor(1, 2, 2, "off", log=lambda s: pytest.fail(s))
    quiet(0, 1, 0.1, False)


def test_a_failing_display_warns_once_and_lets_sampling_go_on():
    def broken(line):
        raise OSError("closed")

    monitor = ChainMonitor(1, 2, 2, "lines", log=broken)
    with pytest.warns(UserWarning, match="progress display stopped: OSError: closed"):
        monitor(0, 1, 0.1, False)
    monitor(0, 2, 0.1, False)  # no second warning, no error


def test_report_interval_and_time_format():
    assert report_interval(40) == 1 and report_interval(1500) == 30 and report_interval(1501) == 31
    assert (format_seconds(12.4), format_seconds(185), format_seconds(3725)) == ("12s", "3m05s", "1h02m")


def hierarchical_toy():
    """A model with the run's site names (population sites, one θ̃ site per subject): dense blocks, cheap."""
    import jax.numpy as jnp
    import numpyro
    import numpyro.distributions as dist

    def model():
        mu = numpyro.sample("mu", dist.Normal(jnp.zeros(3), 1.0))
        tau = numpyro.sample("tau_re", dist.HalfNormal(jnp.ones(3)))
        sigma = numpyro.sample("sigma_t", dist.HalfNormal(jnp.ones(2)))
        for s in range(3):
            theta = numpyro.sample(f"theta_tilde_{s}", dist.Normal(mu, tau))
            numpyro.sample(f"y_{s}", dist.Normal(theta.sum(), sigma.sum()), obs=0.3 * s)

    return model


def test_progress_does_not_change_the_draws():
    """Same seed, dense mass blocks, parallel chains: reported or not, the same draws; the reports come from
    each chain, through both phases, and count every divergent transition."""
    import jax

    from bayesfoot.inference import RunConfig
    from bayesfoot.inference.sampling import mass_blocks, run_nuts

    cfg = RunConfig(posture="backward", chains=2, warmup=30, draws=30, max_draws=30, max_tree_depth=5, seed=3)
    assert jax.local_device_count() >= 2 and mass_blocks(hierarchical_toy(), cfg)  # parallel, dense
    reports = []
    plain = run_nuts(hierarchical_toy(), cfg, progress=None)
    reported = run_nuts(hierarchical_toy(), cfg, progress=lambda *r: reports.append(r))
    a, b = plain.get_samples(group_by_chain=True), reported.get_samples(group_by_chain=True)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert {r[0] for r in reports} == {0, 1}
    div = np.asarray(plain.get_extra_fields(group_by_chain=True)["diverging"])  # the draws' (sampling phase)
    for c in (0, 1):
        done = [r[1] for r in reports if r[0] == c]
        assert done == sorted(done) and done[-1] == 60 and 30 in done and len(set(done)) > 20
        sampled_div = {r[1] for r in reports if r[0] == c and r[3] and r[1] > 30}
        assert sampled_div == {30 + 1 + j for j in np.flatnonzero(div[c])}


def normal_model():
    """A 3-d standard Normal with a deterministic site."""
    import jax.numpy as jnp
    import numpyro
    import numpyro.distributions as dist

    x = numpyro.sample("x", dist.Normal(jnp.zeros(3), 1.0))
    numpyro.deterministic("total", x.sum())


@pytest.mark.parametrize("chains, method", [
    (2, "parallel"), pytest.param(2, "sequential", marks=pytest.mark.integration), (1, "sequential")])
def test_chunked_draws_are_those_of_numpyro_mcmc(chains, method):
    """Same seed, no pooling: the chunked driver's draws and statistics equal MCMC's (parallel: pmap;
    sequential: the chains in turn, chunk by chunk)."""
    import jax
    from numpyro.infer import MCMC, NUTS

    from bayesfoot.inference.chunked import EXTRA_FIELDS, chunk_schedule, chunk_size, run_chunked

    assert chunk_size(100) == 2 and chunk_schedule(5, 7, 3) == [3, 2, 3, 3, 1]
    mcmc = MCMC(NUTS(normal_model), num_warmup=50, num_samples=50, num_chains=chains, chain_method=method,
                progress_bar=False)
    mcmc.run(jax.random.PRNGKey(4), extra_fields=EXTRA_FIELDS)
    reports = []
    run = run_chunked(NUTS(normal_model), 4, chains, 50, 50, method == "parallel", lambda *r: reports.append(r),
                      pool=False)
    a, b = mcmc.get_samples(group_by_chain=True), run.get_samples(group_by_chain=True)
    assert set(a) == set(b) == {"x", "total"}
    for k in a:
        np.testing.assert_allclose(b[k], a[k], rtol=1e-12, atol=0, err_msg=k)
    ea, eb = mcmc.get_extra_fields(group_by_chain=True), run.get_extra_fields(group_by_chain=True)
    for k in EXTRA_FIELDS:
        np.testing.assert_allclose(eb[k], ea[k], rtol=1e-12, atol=0, err_msg=k)
    assert b["x"].shape == (chains, 50, 3) and run.get_samples()["x"].shape == (chains * 50, 3)
    np.testing.assert_allclose(jax.tree.leaves(run.last_state.z), jax.tree.leaves(mcmc.last_state.z), rtol=1e-12)
    assert [r[1] for r in reports if not r[3]][-1] == 100
    assert {r[0] for r in reports} == set(range(chains))  # every chain reports its own number


def test_more_draws_continue_the_same_chains():
    """Draws added by ``more`` are those of one longer run: MCMC's with 50 + 70 for a run of 50 + 50 that asks for
    20 more; the report learns the new total and counts on to 120."""
    import jax
    from numpyro.infer import MCMC, NUTS

    from bayesfoot.inference.chunked import run_chunked

    mcmc = MCMC(NUTS(normal_model), num_warmup=50, num_samples=70, num_chains=1, progress_bar=False)
    mcmc.run(jax.random.PRNGKey(4))
    asked, reports, totals = [], [], []

    class Report:
        def __call__(self, *r):
            reports.append(r)

        def extend(self, draws):
            totals.append(draws)

    def more(draws):
        asked.append(draws["x"].shape[1])
        return 20 if draws["x"].shape[1] < 70 else 0

    run = run_chunked(NUTS(normal_model), 4, 1, 50, 50, False, Report(), pool=False, more=more)
    np.testing.assert_allclose(run.get_samples(group_by_chain=True)["x"], mcmc.get_samples(group_by_chain=True)["x"],
                               rtol=1e-12, atol=0)
    assert asked == [50, 70] and totals == [70] and reports[-1][1] == 120
    assert run.get_extra_fields(group_by_chain=True)["diverging"].shape == (1, 70)


def test_more_draws_asks_for_what_the_bulk_ess_needs():
    """Slowly mixing draws (AR(1), ρ = 0.9): n·(400/ESS)·1.1 − n more per chain, the ESS as the run's own check
    computes it, capped by max_draws; nothing once the checks pass or max_draws are drawn; a log line says why."""
    from bayesfoot.inference.sampling import draws_convergence, more_draws

    rng = np.random.default_rng(0)
    n = 250
    x = np.zeros((4, n, 2))
    for t in range(1, n):
        x[:, t] = 0.9 * x[:, t - 1] + np.sqrt(1 - 0.81) * rng.standard_normal((4, 2))
    draws = {"mu": x, "theta": np.zeros((4, n, 3, 2))}  # theta is not a population site
    rhat, ess, worst = draws_convergence(draws)
    assert 20 < ess < 200 and worst.startswith("mu")
    import arviz as az

    np.testing.assert_allclose(rhat, max(float(az.rhat(x[..., i])) for i in range(2)), rtol=1e-12)  # unrounded
    lines = []
    extra = more_draws(draws, max_draws=10_000, log=lines.append)
    assert extra == int(np.ceil(n * (400 / ess) * 1.1 - n)) and f"going on to {n + extra}" in lines[0]
    assert more_draws(draws, max_draws=300) == 50 and more_draws(draws, max_draws=n) == 0
    iid = {"mu": rng.standard_normal((4, 1000, 2)), "tau": np.zeros((4, 1000, 2))}  # τ ≡ 0: a pooled parameter
    assert draws_convergence(iid)[1] > 400 and more_draws(iid, max_draws=3000) == 0


def test_pooled_welford_is_the_statistics_of_all_chains_draws():
    """Pooling the chains' (n, mean, M2) gives what one Welford pass over all their draws gives, dense and
    diagonal, for chains of different lengths."""
    from numpyro.infer.hmc_util import welford_covariance

    from bayesfoot.inference.chunked import pooled_welford

    rng = np.random.default_rng(0)
    draws = [rng.normal(size=(n, 3)) @ np.array([[1, 0.5, 0], [0, 1, 0], [0, 0.2, 2]]) + c
             for c, n in enumerate((7, 11, 4))]
    for diagonal in (False, True):
        init, update, _ = welford_covariance(diagonal=diagonal)
        per_chain = []
        for x in draws:
            state = init(3)
            for row in x:
                state = update(row, state)
            per_chain.append(state)
        stacked = [np.stack([np.asarray(s[i]) for s in per_chain]) for i in range(3)]
        mean, m2, n = pooled_welford(*stacked)
        allx = np.concatenate(draws)
        centred = allx - allx.mean(0)
        want = centred.T @ centred if not diagonal else (centred**2).sum(0)
        for c in range(3):
            assert n[c] == 22
            np.testing.assert_allclose(mean[c], allx.mean(0), rtol=1e-12)
            np.testing.assert_allclose(m2[c], want, rtol=1e-10)


def test_pooling_cuts_the_chunks_at_each_slow_window_and_gives_the_chains_one_mass_matrix():
    """The chunks end where the statistics are pooled; after the warm-up the chains' inverse mass matrices
    differ only by the one draw each adds at its window's end (without pooling they differ widely)."""
    import jax
    from numpyro.infer import NUTS
    from numpyro.infer.hmc_util import build_adaptation_schedule

    from bayesfoot.inference.chunked import pooling_points, run_chunked, split_at

    assert pooling_points(200) == [w.end for w in build_adaptation_schedule(200)[1:-1]] == [99, 149]
    assert split_at([40, 40, 40, 40, 40], (99, 149)) == [40, 40, 19, 21, 29, 11, 40]
    assert split_at([3, 2], ()) == [3, 2]

    def spread(pool: bool) -> float:
        run = run_chunked(NUTS(normal_model, dense_mass=True), 1, 2, 200, 20, jax.local_device_count() >= 2,
                          pool=pool)
        (inv,) = jax.tree.leaves(run.last_state.adapt_state.inverse_mass_matrix)  # (chain, 3, 3)
        inv = np.asarray(inv)
        return float(np.abs(inv[0] - inv[1]).max() / np.abs(inv).max())

    pooled, own = spread(True), spread(False)
    assert pooled < 0.05 < own


CACHE_CHILD = """
import sys
import jax
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_compilation_cache_dir", sys.argv[1])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
from jax._src import monitoring
misses = []
monitoring.register_event_listener(
    lambda event, **kw: misses.append(event) if event == "/jax/compilation_cache/cache_misses" else None)
import jax.numpy as jnp
import numpyro
import numpyro.distributions as dist
from bayesfoot.inference import RunConfig
from bayesfoot.inference.sampling import run_nuts

def model():
    x = numpyro.sample("mu", dist.Normal(jnp.zeros(3), 1.0))
    numpyro.sample("y", dist.Normal(x.sum(), 1.0), obs=0.5)

cfg = RunConfig(posture="backward", chains=2, warmup=20, draws=20, max_tree_depth=4, seed=0,
                dense_mass=False)
reports = []
run_nuts(model, cfg, progress=lambda *r: reports.append(r))
assert reports and jax.local_device_count() == 2
print("MISSES", len(misses))
"""


@pytest.mark.integration
def test_a_reported_run_is_compiled_once_then_read_from_the_persistent_cache(tmp_path):
    """No compiled program holds a host callback: the first process writes every program it compiles (the NUTS
    chunk among them) to the cache, and a second process running the same reported sample compiles nothing."""
    cache = tmp_path / "cache"
    cache.mkdir()
    env = os.environ | {"XLA_FLAGS": "--xla_force_host_platform_device_count=2", "TF_CPP_MIN_LOG_LEVEL": "3"}
    for var in ("JAX_COMPILATION_CACHE_DIR", "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
                "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"):
        env.pop(var, None)
    root = Path(__file__).resolve().parents[2]
    misses = []
    for _ in range(2):
        out = subprocess.run([sys.executable, "-c", CACHE_CHILD, str(cache)], cwd=root, env=env, capture_output=True,
                             text=True, timeout=300)
        assert out.returncode == 0, out.stderr[-3000:]
        misses.append(int(re.search(r"^MISSES (\d+)$", out.stdout, re.M).group(1)))
    assert misses[0] > 0 and len(list(cache.iterdir())) == misses[0]  # every compiled program written
    assert misses[1] == 0

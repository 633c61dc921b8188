"""NUTS driven from the host in chunks of iterations, so the chains' progress can be shown between chunks.

Each chain is initialised with ``kernel.init`` and advanced by one compiled *chunk* program: ``lax.scan`` over
``kernel.sample``, :func:`chunk_size` iterations long, of which the first ``n`` (an argument, so one program
serves every chunk) run and the rest leave the state as it is. Between chunks the host reads the chunk's
draws and statistics and reports each chain's iteration count, step size and divergent transitions. No
compiled program holds a host callback, so every one goes to JAX's persistent compilation cache (a program
with a callback never does).

Chains run in parallel under ``jax.pmap`` with the named axis :data:`~bayesfoot.inference.progress.CHAIN_AXIS`
(an anonymous axis's name enters the program and changes between processes) where there is a device per chain,
else in turn on one device, chunk by chunk. The warm-up and the sampling continue one state, chunks ending at the
warm-up's end; warm-up draws are dropped.

Cross-chain mass adaptation: NumPyro adapts the mass matrix from the Welford statistics (n, mean, M2) of each
slow window's draws (:func:`numpyro.infer.hmc_util.build_adaptation_schedule`). Before each slow window's last
iteration the driver replaces every chain's statistics by those of all chains' draws together
(:func:`pooled_welford`), so the chains adapt one mass matrix from C times the draws, between-chain spread
included, and a chain whose own window was short of its posterior's extent is not left with a mass that forces a
small step. Each chain then adds its own last draw and adapts its own step size. Without pooling (``pool=False``,
or one chain) the keys, the initialisation and the transitions are those of ``numpyro.infer.MCMC``
(``chain_method`` "parallel" or "sequential"), so the draws are MCMC's for the same seed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from bayesfoot.inference.progress import CHAIN_AXIS, Report, report_interval

#: the sampler statistics collected per iteration, as MCMC's ``extra_fields`` names them
EXTRA_FIELDS = ("diverging", "num_steps", "energy", "accept_prob", "adapt_state.step_size")


def chunk_size(total: int) -> int:
    """Iterations per chunk of a chain of ``total`` iterations (about 50 chunks per run)."""
    return report_interval(total)


def chunk_schedule(warmup: int, draws: int, size: int) -> list[int]:
    """Iterations of each chunk: the warm-up, then the draws, each in chunks of ``size`` and a remainder."""
    def split(n: int) -> list[int]:
        return [size] * (n // size) + ([n % size] if n % size else [])

    return split(warmup) + split(draws)


def field(state, name: str):
    """``state``'s field ``name``, dots naming sub-fields (``"adapt_state.step_size"``)."""
    for part in name.split("."):
        state = getattr(state, part)
    return state


class ChunkedRun:
    """A finished run, read as ``numpyro.infer.MCMC`` is: draws and statistics by chain, and the last state."""

    def __init__(self, samples: dict, extra: dict, last_state) -> None:
        self._samples, self._extra, self.last_state = samples, extra, last_state

    @staticmethod
    def _flat(tree: dict, group_by_chain: bool) -> dict:
        return tree if group_by_chain else {k: v.reshape((-1,) + v.shape[2:]) for k, v in tree.items()}

    def get_samples(self, group_by_chain: bool = False) -> dict:
        """Constrained draws (and deterministic sites), (chain, draw, ...) or (chain·draw, ...)."""
        return self._flat(self._samples, group_by_chain)

    def get_extra_fields(self, group_by_chain: bool = False) -> dict:
        """The :data:`EXTRA_FIELDS` of each draw, (chain, draw) or (chain·draw,)."""
        return self._flat(self._extra, group_by_chain)


def chunk_fn(kernel, size: int):
    """``(state, n, keep) -> (state, collected)``: ``size`` steps of which the first ``n`` are NUTS transitions;
    ``collected``: per step the :data:`EXTRA_FIELDS` and the constrained draw (``"z"``, with its deterministic
    sites; zeros unless ``keep``: the warm-up's draws are dropped, so not made)."""
    def run(state, n, keep):
        postprocess = kernel.postprocess_fn((), {})  # made by kernel.init, so read when traced
        shapes = jax.eval_shape(postprocess, state.z)

        def draw(z):
            return lax.cond(keep, postprocess, lambda _: jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), shapes),
                            z)

        def step(state, t):
            state = lax.cond(t < n, lambda s: kernel.sample(s, (), {}), lambda s: s, state)
            return state, {"z": draw(state.z)} | {k: field(state, k) for k in EXTRA_FIELDS}

        return lax.scan(step, state, jnp.arange(size))

    return run


def run_chunked(kernel, seed: int, chains: int, warmup: int, draws: int, parallel: bool,
                report: Report | None = None, pool: bool = True,
                more: Callable[[dict], int] | None = None) -> ChunkedRun:
    """Run ``chains`` chains of NUTS ``kernel`` (built on a model without arguments), ``warmup`` + ``draws``
    iterations each; ``report``: called after every chunk (see the module doc). ``parallel``: under
    ``jax.pmap`` (needs a device per chain), else the chains in turn on one device, chunk by chunk.
    ``pool``: the chains' mass-matrix statistics are pooled before each slow window's end (module doc).
    ``more``: given the draws so far (chain, draw, ...), how many more each chain is to draw (0: stop); the
    chains continue from their last state, so their draws are those of one longer run."""
    key = jax.random.PRNGKey(seed)
    keys = key[None] if chains == 1 else jax.random.split(key, chains)  # as MCMC.run splits them
    pool_at = tuple(pooling_points(warmup)) if pool and chains > 1 else ()
    size = chunk_size(warmup + draws)
    schedule = split_at(chunk_schedule(warmup, draws, size), pool_at)
    init = lambda k: kernel.init(k, warmup, None, (), {})  # noqa: E731
    chunk = chunk_fn(kernel, size)
    if parallel and chains > 1:
        chunk, states = jax.pmap(chunk, axis_name=CHAIN_AXIS, in_axes=(0, None, None)), \
            jax.pmap(init, axis_name=CHAIN_AXIS)(keys)
    else:
        one = jax.jit(init)
        chunk, states = in_turn(jax.jit(chunk), chains), jax.tree.map(lambda *x: jnp.stack(x), *[one(k) for k in keys])
    states, out = drive(chunk, states, schedule, warmup, report, pool_at)
    done = warmup + draws
    while more is not None and (n := more(out["z"])) > 0:
        if hasattr(report, "extend"):
            report.extend(done - warmup + n)
        states, new = drive(chunk, states, chunk_schedule(0, n, size), 0, report, start=done)
        out, done = jax.tree.map(lambda a, b: np.concatenate([a, b], axis=1), out, new), done + n
    last = states if chains > 1 else jax.tree.map(lambda x: x[0], states)
    return ChunkedRun(out.pop("z"), out, last)


def in_turn(chunk, chains: int):
    """``chunk`` of one chain, run on each of ``chains`` chain-leading states in turn; results stacked."""
    def run(states, n, keep):
        runs = [chunk(jax.tree.map(lambda x, c=c: x[c], states), n, keep) for c in range(chains)]
        return tuple(jax.tree.map(lambda *x: jnp.stack(x), *part) for part in zip(*runs, strict=True))

    return run


def pooling_points(warmup: int) -> list[int]:
    """Iterations done after which the chains' mass-matrix statistics are pooled: one before the end of each
    slow window of NumPyro's adaptation schedule (the window's last iteration adds its own draw, then adapts)."""
    from numpyro.infer.hmc_util import build_adaptation_schedule

    return [w.end for w in build_adaptation_schedule(warmup)[1:-1]]


def split_at(schedule: list[int], points: tuple[int, ...]) -> list[int]:
    """``schedule`` (iterations per chunk) with chunks cut so that a chunk ends at each of ``points``."""
    out, done = [], 0
    cuts = sorted(set(points))
    for n in schedule:
        end = done + n
        for c in cuts:
            if done < c < end:
                out.append(c - done)
                n -= c - done
                done = c
        out.append(n)
        done = end
    return [n for n in out if n > 0]


def pooled_welford(mean, m2, n) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Welford statistics (chain-leading arrays) of the chains' draws taken together, repeated for every chain:
    n = Σ n_c, mean = Σ n_c·mean_c / n, M2 = Σ M2_c + n_c·d_c d_cᵀ with d_c = mean_c − mean (diagonal: d_c²)."""
    mean, m2, n = np.asarray(mean), np.asarray(m2), np.asarray(n)
    total = n.sum()
    pooled_mean = np.einsum("c,c...->...", n / max(total, 1), mean)
    d = mean - pooled_mean
    spread = d * d if m2.ndim == mean.ndim else np.einsum("ci,cj->cij", d, d)
    pooled_m2 = m2.sum(axis=0) + np.einsum("c,c...->...", n.astype(float), spread)
    chains = mean.shape[0]
    return (np.repeat(pooled_mean[None], chains, 0).astype(mean.dtype),
            np.repeat(pooled_m2[None], chains, 0).astype(m2.dtype), np.full_like(n, total))


def pool_mass_statistics(states):
    """``states`` (chain-leading) with every chain's mass-matrix Welford statistics replaced by the pooled ones."""
    mm = states.adapt_state.mm_state
    if mm is None:
        return states
    if isinstance(mm, dict):
        pooled = {k: pooled_welford(*v) for k, v in mm.items()}
    else:
        pooled = pooled_welford(*mm)
    return states._replace(adapt_state=states.adapt_state._replace(mm_state=pooled))


def drive(chunk, states, schedule: list[int], warmup: int, report: Report | None, pool_at: tuple[int, ...] = (),
          start: int = 0) -> tuple[Any, dict]:
    """Run ``chunk`` (chains on the leading axis) through ``schedule`` from iteration ``start``; (last states,
    draws after the warm-up as host arrays (chain, draw, ...)). Each chunk is dispatched before the previous one
    is read, so the device never waits for the host, except after the ``pool_at`` iteration counts, where the
    chains' mass-matrix statistics are pooled (:func:`pool_mass_statistics`)."""
    kept, done, dispatched, pending = [], start, start, None
    for n in schedule:
        states, out = chunk(states, jnp.int32(n), jnp.bool_(dispatched >= warmup))
        dispatched += n
        if dispatched in pool_at:
            states = pool_mass_statistics(states)
        if pending is not None:
            done = take(*pending, done, warmup, report, kept)
        pending = (out, n)
    if pending is not None:
        take(*pending, done, warmup, report, kept)
    return states, jax.tree.map(lambda *x: np.concatenate(x, axis=1), *kept)


def take(out, n: int, done: int, warmup: int, report: Report | None, kept: list) -> int:
    """Keep a chunk's ``n`` run steps (those after the warm-up) and report them; the iterations done after it."""
    out = jax.tree.map(lambda x: np.asarray(x)[:, :n], out)
    if report is not None:
        report_chunk(out, done, report)
    if done + n > warmup:
        kept.append(jax.tree.map(lambda x: x[:, max(warmup - done, 0):], out))
    return done + n


def report_chunk(out: dict, done: int, report: Report) -> None:
    """Report each chain's divergent transitions in the chunk, then its iterations done and step size."""
    step, div = out["adapt_state.step_size"], out["diverging"]
    n = div.shape[1]
    for c in range(div.shape[0]):
        for j in np.flatnonzero(div[c]):
            report(c, done + int(j) + 1, float(step[c, j]), True)
        if not div[c, -1]:
            report(c, done + n, float(step[c, -1]), False)

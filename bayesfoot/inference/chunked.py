"""NUTS driven from the host in chunks of iterations, so the chains' progress can be shown between chunks.

Each chain is initialised with ``kernel.init`` and advanced by one compiled *chunk* program: ``lax.scan`` over
``kernel.sample``, :func:`chunk_size` iterations long, of which the first ``n`` (an argument, so one program
serves every chunk) run and the rest leave the state as it is. Between chunks the host reads the chunk's
draws and statistics and reports each chain's iteration count, step size and divergent transitions. No
compiled program holds a host callback, so every one goes to JAX's persistent compilation cache (a program
with a callback never does).

The keys, the initialisation and the transitions are those of ``numpyro.infer.MCMC`` (``chain_method``
"parallel" where there is a device per chain, else "sequential"), so the draws are MCMC's for the same seed:
parallel chains under ``jax.pmap`` with the named axis :data:`~bayesfoot.inference.progress.CHAIN_AXIS` (an
anonymous axis's name enters the program and changes between processes), else one chain after another. The
warm-up and the sampling continue one state, chunks ending at the warm-up's end; warm-up draws are dropped.
"""

from __future__ import annotations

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
                report: Report | None = None) -> ChunkedRun:
    """Run ``chains`` chains of NUTS ``kernel`` (built on a model without arguments), ``warmup`` + ``draws``
    iterations each; ``report``: called after every chunk (see the module doc). ``parallel``: under
    ``jax.pmap`` (needs a device per chain), else one chain after another."""
    key = jax.random.PRNGKey(seed)
    keys = key[None] if chains == 1 else jax.random.split(key, chains)  # as MCMC.run splits them
    size = chunk_size(warmup + draws)
    schedule = chunk_schedule(warmup, draws, size)
    init = lambda k: kernel.init(k, warmup, None, (), {})  # noqa: E731
    chunk = chunk_fn(kernel, size)
    if parallel and chains > 1:
        states, out = drive(jax.pmap(chunk, axis_name=CHAIN_AXIS, in_axes=(0, None, None)),
                            jax.pmap(init, axis_name=CHAIN_AXIS)(keys), schedule, warmup, list(range(chains)), report)
    else:
        states, out = run_one_by_one(jax.jit(init), jax.jit(chunk), keys, schedule, warmup, report)
    last = states if chains > 1 else jax.tree.map(lambda x: x[0], states)
    return ChunkedRun(out.pop("z"), out, last)


def run_one_by_one(init, chunk, keys, schedule: list[int], warmup: int, report: Report | None) -> tuple[Any, dict]:
    """:func:`drive` each chain in turn (``init``, ``chunk``: of one chain); their states and draws stacked."""
    runs = [drive(with_chain_axis(chunk), init(k), schedule, warmup, [-1], report) for k in keys]
    states = jax.tree.map(lambda *x: jnp.stack(x), *[r[0] for r in runs])
    return states, jax.tree.map(lambda *x: np.concatenate(x), *[r[1] for r in runs])


def with_chain_axis(chunk):
    """One chain's ``chunk``, its collected steps given a leading chain axis of 1."""
    def run(state, n, keep):
        state, out = chunk(state, n, keep)
        return state, jax.tree.map(lambda x: x[None], out)

    return run


def drive(chunk, states, schedule: list[int], warmup: int, chains: list[int], report: Report | None
          ) -> tuple[Any, dict]:
    """Run ``chunk`` (chains on the leading axis) through ``schedule``; (last states, draws after the warm-up
    as host arrays (chain, draw, ...)). Each chunk is dispatched before the previous one is read, so the
    device never waits for the host. ``chains``: the numbers the chains report as."""
    kept, done, dispatched, pending = [], 0, 0, None
    for n in schedule:
        states, out = chunk(states, jnp.int32(n), jnp.bool_(dispatched >= warmup))
        dispatched += n
        if pending is not None:
            done = take(*pending, done, warmup, chains, report, kept)
        pending = (out, n)
    if pending is not None:
        take(*pending, done, warmup, chains, report, kept)
    return states, jax.tree.map(lambda *x: np.concatenate(x, axis=1), *kept)


def take(out, n: int, done: int, warmup: int, chains: list[int], report: Report | None, kept: list) -> int:
    """Keep a chunk's ``n`` run steps (those after the warm-up) and report them; the iterations done after it."""
    out = jax.tree.map(lambda x: np.asarray(x)[:, :n], out)
    if report is not None:
        report_chunk(out, done, chains, report)
    if done + n > warmup:
        kept.append(jax.tree.map(lambda x: x[:, max(warmup - done, 0):], out))
    return done + n


def report_chunk(out: dict, done: int, chains: list[int], report: Report) -> None:
    """Report each chain's divergent transitions in the chunk, then its iterations done and step size."""
    step, div = out["adapt_state.step_size"], out["diverging"]
    n = div.shape[1]
    for c, chain in enumerate(chains):
        for j in np.flatnonzero(div[c]):
            report(chain, done + int(j) + 1, float(step[c, j]), True)
        if not div[c, -1]:
            report(chain, done + n, float(step[c, -1]), False)

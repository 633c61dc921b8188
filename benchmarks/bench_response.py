"""Benchmark: subject-frequency solves per second of the fas8 response and its gradient.

Compares, in one run and on the same 21-subject × 151-frequency batch:
  * bayesfoot's forward response (unrolled sparse LDLᵀ, jit + vmap),
  * its gradient (jax.grad of a least-squares loss over all subjects),
  * a dense batched ``jnp.linalg.solve`` of the same systems (context),
  * a plain numpy loop with one ``numpy.linalg.solve`` per subject and frequency.

Usage: python benchmarks/bench_response.py [--subjects 21] [--freqs 151] [--repeats 50]
"""

from __future__ import annotations

import argparse
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

from bayesfoot._jax import use_float64
from bayesfoot.models import get_model

use_float64()  # the physics in float64 (bayesfoot._jax)


def best_time(fn, repeats: int) -> float:
    """Median wall time [s] of ``fn()`` over ``repeats`` calls after one warm-up."""
    jax.block_until_ready(fn())
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def numpy_loop(lin, theta, masses, freqs):
    """Plain numpy: D(ω) assembled vectorised per subject, one numpy.linalg.solve per frequency."""
    g, p, m0, m1 = lin
    n_el = g.shape[0]
    w = 2 * np.pi * np.asarray(freqs)
    t_out = np.empty((len(masses), len(freqs), p.shape[0]), complex)
    am_out = np.empty((len(masses), len(freqs)), complex)
    for s, (th, mass) in enumerate(zip(theta, masses)):
        z = np.exp(th[:n_el])[None, :] + 1j * w[:, None] * np.exp(th[n_el:])[None, :]
        d = -(w**2)[:, None, None] * (m0 + mass / 2 * m1) + np.einsum("ji,fj,jk->fik", g, z, g)
        for i in range(len(freqs)):
            x = np.append(np.linalg.solve(d[i, :-1, :-1], -d[i, :-1, -1]), 1.0)
            t_out[s, i] = p @ x
            am_out[s, i] = (d[i, -1] @ x) / (-(w[i] ** 2)) / (mass / 2)
    return t_out, am_out


def dense_response(lin):
    """Unbatched ``fn(log_params, body_mass, freqs) -> (T, am)`` with a dense LAPACK solve per frequency."""
    g, p, m0, m1 = (jnp.asarray(a) for a in lin)
    n_el = g.shape[0]

    def one(th, mass, freqs):
        k, c = jnp.exp(th[:n_el]), jnp.exp(th[n_el:])
        w = 2 * jnp.pi * freqs
        z = k[None, :] + 1j * w[:, None] * c[None, :]
        d = -(w**2)[:, None, None] * (m0 + mass / 2 * m1) + jnp.einsum("ji,fj,jk->fik", g, z, g)
        x = jnp.linalg.solve(d[:, :-1, :-1], -d[:, :-1, -1:])[..., 0]
        x = jnp.concatenate([x, jnp.ones_like(x[:, :1])], axis=1)
        return x @ p.T, (d[:, -1, :] * x).sum(-1) / (-(w**2)) / (mass / 2)

    return one


def dense_jax(lin):
    return jax.jit(jax.vmap(dense_response(lin), in_axes=(0, 0, None)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=21)
    ap.add_argument("--freqs", type=int, default=151)
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--model", default="fas8")
    args = ap.parse_args()

    model = get_model(args.model)
    rng = np.random.default_rng(0)
    theta = model.default_log_params("neutral") + rng.normal(0, 0.3, (args.subjects, model.n_params))
    masses = 70.1 + 14.0 * rng.standard_normal(args.subjects)
    freqs = np.linspace(10.0, 160.0, args.freqs)
    n_solves = args.subjects * args.freqs

    fn = model.response_function("neutral")
    forward = jax.jit(jax.vmap(fn, in_axes=(0, 0, None)))
    t_obs, am_obs = forward(theta + 0.05, masses, freqs)

    def loss(th):
        t, am = jax.vmap(fn, in_axes=(0, 0, None))(th, masses, freqs)
        return jnp.sum(jnp.abs(t - t_obs) ** 2) + jnp.sum(jnp.abs(am - am_obs) ** 2)

    grad = jax.jit(jax.grad(loss))
    value = jax.jit(loss)
    dense = dense_jax(model.linear_model("neutral"))

    # correctness of what is timed, before timing it
    t_np, am_np = numpy_loop(model.linear_model("neutral"), theta, masses, freqs)
    t_bf, am_bf = forward(theta, masses, freqs)
    err = max(np.max(np.abs(t_bf - t_np) / np.abs(t_np)), np.max(np.abs(am_bf - am_np) / np.abs(am_np)))

    th_j = jnp.asarray(theta)
    m_j = jnp.asarray(masses)
    f_j = jnp.asarray(freqs)
    t_fwd = best_time(lambda: forward(th_j, m_j, f_j), args.repeats)
    t_loss = best_time(lambda: value(th_j), args.repeats)
    t_grad = best_time(lambda: grad(th_j), args.repeats)
    t_dense = best_time(lambda: dense(th_j, m_j, f_j), args.repeats)
    t0 = time.perf_counter()
    numpy_loop(model.linear_model("neutral"), theta, masses, freqs)
    t_numpy = time.perf_counter() - t0

    print(f"bayesfoot response benchmark: model {args.model}, {args.subjects} subjects x {args.freqs} "
          f"frequencies = {n_solves} solves; jax {jax.__version__}, {jax.devices()[0].platform}, "
          f"{platform.processor() or platform.machine()}")
    print(f"max relative difference bayesfoot vs numpy loop: {err:.1e}")
    rows = [
        ("numpy per-frequency loop", t_numpy),
        ("dense batched jnp.linalg.solve", t_dense),
        ("bayesfoot forward (T, am)", t_fwd),
        ("bayesfoot loss value", t_loss),
        ("bayesfoot gradient of loss", t_grad),
    ]
    print(f"{'path':34s} {'time/call':>12s} {'solves/s':>12s} {'vs numpy':>9s}")
    for label, t in rows:
        print(f"{label:34s} {t * 1e3:9.3f} ms {n_solves / t:12.3e} {t_numpy / t:8.1f}x")
    print(f"gradient cost / forward (loss value) cost: {t_grad / t_loss:.2f}")
    print(f"forward speed-up vs numpy loop: {t_numpy / t_fwd:.1f}x (target >= 50x); "
          f"gradient/forward: {t_grad / t_loss:.2f} (target <= 3)")


if __name__ == "__main__":
    main()

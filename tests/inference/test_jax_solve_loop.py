"""Regression test for a JAX hang seen on this project's CPU.

With JAX 0.10.2, a jitted ``lax.fori_loop`` whose body differentiates a function
with two independent batched ``jnp.linalg.solve`` calls waits forever at 0 % CPU
(the shape of a NUTS step over a likelihood with transmissibility and apparent
mass). JAX 0.9.2 (pinned in pyproject.toml) runs it. Each case runs in a
subprocess with a time limit, so a hang fails the test instead of stalling CI.
"""

import subprocess
import sys
import textwrap

import pytest

TWO_SOLVES = textwrap.dedent(
    """
    import jax, jax.numpy as jnp
    jax.config.update("jax_enable_x64", True)
    a1 = jnp.eye(7) * 3.0 + 0.1 * jnp.ones((7, 7))
    a2 = jnp.eye(7) * 2.0 + 0.2 * jnp.ones((7, 7))
    b = jnp.ones((50, 7, 1))

    def f(x):
        m1 = jnp.broadcast_to(a1 * x[0], (50, 7, 7))
        m2 = jnp.broadcast_to(a2 * x[1], (50, 7, 7))
        return jnp.sum(jnp.linalg.solve(m1, b) ** 2) + jnp.sum(jnp.linalg.solve(m2, b) ** 2)

    g = jax.grad(f)
    out = jax.jit(lambda x: jax.lax.fori_loop(0, 20, lambda i, x: x - 1e-3 * g(x), x))(jnp.array([1.0, 1.0]))
    print("ok", float(out.sum()))
    """
)

MODEL_LOOP = textwrap.dedent(
    """
    import jax, jax.numpy as jnp, numpy as np
    import bayesfoot
    from bayesfoot.models import get_model
    m = get_model("fas8")
    fn = jax.vmap(m.response_function("backward"), in_axes=(0, 0, None))
    f_t, f_am = jnp.linspace(10, 100, 31), jnp.linspace(0.5, 20, 20)
    th0 = jnp.tile(m.default_log_params("backward"), (3, 1))
    mass = jnp.array([60.0, 70.0, 80.0])

    def loss(th):  # two separate batched solves, as in a likelihood with T and apparent mass
        t, _ = fn(th, mass, f_t)
        _, am = fn(th, mass, f_am)
        return jnp.sum(jnp.abs(t - 1.0) ** 2) + jnp.sum(jnp.abs(am - 1.0) ** 2)

    g = jax.grad(loss)
    out = jax.jit(lambda x: jax.lax.fori_loop(0, 10, lambda i, x: x - 1e-6 * g(x), x))(th0)
    print("ok", float(out.sum()))
    """
)


@pytest.mark.parametrize("script", [TWO_SOLVES, MODEL_LOOP], ids=["two-batched-solves", "fas8-likelihood"])
def test_grad_of_two_solves_in_jitted_loop_finishes(script):
    try:
        proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=240)
    except subprocess.TimeoutExpired:
        pytest.fail("jitted loop over the gradient of two batched solves hung (known JAX 0.10.2 failure)")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.startswith("ok")


def test_pinned_jax_version():
    import jax
    import numpyro

    assert jax.__version__ == "0.9.2", "JAX is pinned to 0.9.2 (0.10.2 hangs in NUTS here); see pyproject.toml"
    assert numpyro.__version__ == "0.22.0"

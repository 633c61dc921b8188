import bayesfoot._jax  # noqa: F401  (float64 in JAX before any array is made)

"""bayesfoot._jax: importing bayesfoot changes no JAX setting; its entry points compute in float64."""

import subprocess
import sys

SCRIPT = """
import jax
import bayesfoot.data, bayesfoot.design, bayesfoot.inference, bayesfoot.models, bayesfoot.reports
assert not jax.config.jax_enable_x64, "an import switched JAX to float64"
import numpy as np
from bayesfoot.models import get_model
m = get_model("fas8")
t, am = m.response_function("neutral")(m.default_log_params("neutral"), 70.0, np.array([10.0, 50.0]))
print(jax.config.jax_enable_x64, t.dtype, am.dtype)
"""


def test_imports_leave_jax_alone_and_get_model_switches_on_float64():
    env = {"PATH": "/usr/bin:/bin", "JAX_PLATFORMS": "cpu"}
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "complex128", "complex128"]


def test_the_command_line_asks_jax_for_float64(monkeypatch):
    import os

    from bayesfoot.cli import main

    monkeypatch.setenv("JAX_ENABLE_X64", "0")
    assert main(["model", "list"]) == 0
    assert os.environ["JAX_ENABLE_X64"] == "1"

"""A second process finds the parallel-chain NUTS program in the persistent compilation cache (a named pmap axis:
NumPyro's anonymous one puts an object's address into the program, new in every process)."""

import os
import subprocess
import sys

CHILD = r"""
import sys
from bayesfoot.inference.sampling import configure_host_devices
configure_host_devices(2)
import jax
jax.config.update("jax_compilation_cache_dir", sys.argv[1])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
from jax import monitoring
n = {"hits": 0, "misses": 0}
def count(event, **kw):
    for k in n:
        n[k] += event == "/jax/compilation_cache/cache_" + k
monitoring.register_event_listener(count)
import numpyro
import numpyro.distributions as dist
from bayesfoot.inference import RunConfig
from bayesfoot.inference.sampling import run_nuts
def model():
    numpyro.sample("x", dist.Normal(0.0, 1.0))
cfg = RunConfig(posture="backward", chains=2, warmup=5, draws=5, dense_mass=False)
run_nuts(model, cfg, progress=False)
print(n["hits"], n["misses"])
"""


def test_second_process_compiles_nothing(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}
    runs = [subprocess.run([sys.executable, "-c", CHILD, str(tmp_path)], env=env, capture_output=True, text=True,
                           timeout=300) for _ in range(2)]
    assert all(r.returncode == 0 for r in runs), runs[0].stderr[-2000:]
    (_, cold_misses), (warm_hits, warm_misses) = (map(int, r.stdout.split()[-2:]) for r in runs)
    assert cold_misses > 0 and warm_hits > 0 and warm_misses == 0

"""Single-fit inference stands below orchestration: importing every inference module (and the ``sample``
command) loads neither Dask nor ``bayesfoot.orchestration``."""

from __future__ import annotations

import subprocess
import sys

_CODE = """
import importlib, pkgutil, sys
import bayesfoot.inference as inference
for module in pkgutil.iter_modules(inference.__path__):
    importlib.import_module("bayesfoot.inference." + module.name)
import bayesfoot.cli.sample_cmd
print(" ".join(sorted(m for m in sys.modules
                      if m.split(".")[0] in ("dask", "distributed") or m.startswith("bayesfoot.orchestration"))))
"""


def test_inference_imports_no_orchestration_and_no_dask():
    out = subprocess.run([sys.executable, "-c", _CODE], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == ""

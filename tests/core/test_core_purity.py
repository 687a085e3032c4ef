"""The planning core (every module under ``tjd.core``) is pure: importing and using it
loads no Zenoh, no MCAP, no plotting, and configures no logging."""

from __future__ import annotations

import subprocess
import sys

CODE = """
import importlib, logging, pkgutil, sys
import tjd, tjd.core
for info in pkgutil.walk_packages(tjd.core.__path__, "tjd.core."):
    importlib.import_module(info.name)  # every module of the core, not only what plan() needs
sol = tjd.plan({"id": "p", "joints": ["a"], "waypoints": [[0], [1]],
                "limits": {"velocity": [1], "acceleration": [1]}})
assert sol.ok
bad = sorted(m for m in sys.modules if m.split(".")[0] in ("zenoh", "mcap", "matplotlib"))
print("loaded:", bad)
print("handlers:", len(logging.getLogger().handlers))
"""


def test_core_imports_no_io_libraries():
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "loaded: []" in out.stdout, out.stdout
    assert "handlers: 0" in out.stdout, out.stdout

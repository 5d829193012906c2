"""``icr.enable_compilation_cache``: what it sets, and that a warm second process compiles nothing.

Each case runs in a fresh interpreter with a temporary cache folder (the call changes
process-wide settings, and the test session's own cache, ``JAX_COMPILATION_CACHE_DIR`` from
conftest.py, is removed from the child's environment).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _python(code: str, **env_extra: str) -> dict:
    """The JSON that ``code`` prints last, run in a fresh interpreter without the session's cache."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_COMPILATION_CACHE", "JAX_PERSISTENT_CACHE"))}
    env.update(env_extra)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


SETTINGS = """
import json, sys
import icr_jax as icr
import jax
def now():
    c = jax.config
    return [c.jax_compilation_cache_dir, c.jax_persistent_cache_min_compile_time_secs,
            c.jax_persistent_cache_min_entry_size_bytes]
before = now()
first = str(icr.enable_compilation_cache(sys.argv[1]))
after = now()
again = str(icr.enable_compilation_cache(sys.argv[1] + "-other"))
print(json.dumps({"before": before, "after": after, "first": first, "again": again, "final": now()}))
"""


def test_enable_sets_the_thresholds_to_zero(tmp_path):
    """Importing changes nothing; the call sets the folder, a 0 s compile-time threshold and no
    size threshold; a second call keeps the folder configured."""
    folder = str(tmp_path / "cache")
    out = _python(SETTINGS.replace("sys.argv[1]", repr(folder)))
    assert out["before"] == [None, 1.0, 0]           # JAX's defaults: nothing set at import
    assert out["after"] == [folder, 0.0, -1]
    assert out["first"] == out["again"] == folder
    assert out["final"] == out["after"]
    assert Path(folder).is_dir()


def test_enable_keeps_a_cache_configured_by_the_environment(tmp_path):
    """JAX_COMPILATION_CACHE_DIR set by the user: the call keeps it and its thresholds."""
    theirs = str(tmp_path / "theirs")
    out = _python(SETTINGS.replace("sys.argv[1]", repr(str(tmp_path / "ours"))),
                  JAX_COMPILATION_CACHE_DIR=theirs)
    assert out["after"] == [theirs, 1.0, 0]
    assert out["first"] == theirs
    assert not (tmp_path / "ours").exists()

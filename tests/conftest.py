"""Shared test configuration.

* ``icr_jax.use_native_loops()`` before JAX starts (the native growth kernel is tested).
* float64 for the whole test session (``jax_enable_x64`` is set before anything imports JAX
  computations; the float32 path is tested in a subprocess, see test_properties.py).
* The reference data (icrcpp's meshes and results, see tests/data/README.md) lives in
  ``tests/data/`` (``models/*.obj``, ``ref/*.json``).  ``$ICR_SHARED`` may name another folder
  laid out the same way; tests that need the data fail with a clear message if it is missing.
* ``-n auto`` (pyproject.toml's default) means one xdist worker per CPU, at most 4
  (``pytest_xdist_auto_num_workers`` below).
* Cached loaders of the models for icr_jax and for the independent reference
  (tests/reference/oracle.py), and converters from one neutral case description to both
  libraries' contact / TWS objects.
"""
from __future__ import annotations

import atexit
import os
import shutil
import sys
from functools import lru_cache
from pathlib import Path

import tempfile

TESTS_DIR = Path(__file__).resolve().parent
REPO = TESTS_DIR.parent
for p in (str(REPO), str(TESTS_DIR), str(TESTS_DIR / "reference")):   # the oracle module lives there
    if p not in sys.path:
        sys.path.insert(0, p)

# One persistent compilation cache for the test run, shared by the xdist workers and by the
# subprocesses and notebook kernels that tests start (set before jax loads): a kernel shape
# compiled by one of them is loaded by the others, and again after ``jax.clear_caches()`` below.
# The threshold is low because most kernels here compile in 0.3-3 s.  On CPUs whose cache entries
# jaxlib refuses to reload (jax-ml/jax#38445) this only costs the writes.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:   # the xdist workers inherit the controller's
    _cache = tempfile.mkdtemp(prefix="icr-jax-test-cache-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")

import jax

jax.config.update("jax_enable_x64", True)

from icr_jax.engine._xla_flags import use_native_loops  # noqa: E402

# the tests run as the command line and the notebooks do: XLA's native-loop option in force
# (asked for before anything starts JAX's backends), so the native growth kernel is exercised
use_native_loops()

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import oracle as ref  # noqa: E402

MODELS = ("cup", "Fish_5k", "sphere")


DATA = TESTS_DIR / "data"


def shared_path() -> Path:
    """The folder holding ``models/`` and ``ref/``: ``$ICR_SHARED`` if set, else tests/data."""
    env = os.environ.get("ICR_SHARED")
    return Path(env).resolve() if env else DATA


def require_shared() -> Path:
    """The data folder, or fail with a message naming what is missing."""
    p = shared_path()
    if (p / "models").is_dir() and (p / "ref").is_dir():
        return p
    pytest.fail(f"test data folder {p} lacks models/ or ref/ (ICR_SHARED, if set, must name a "
                f"folder laid out like tests/data/)", pytrace=False)


@pytest.hookimpl(optionalhook=True)   # without pytest-xdist (-p no:xdist) the hook is unknown
def pytest_xdist_auto_num_workers(config):
    """Workers for ``-n auto`` (pyproject.toml's default): one per CPU, at most 4, unless
    ``PYTEST_XDIST_AUTO_NUM_WORKERS`` says otherwise (pytest-xdist then decides).

    One process leaves a core idle while it compiles or waits on a subprocess; more than 4
    would mostly compile the same kernels again (each process compiles its own, or loads them
    from the run's cache) and hold their memory.  ``-n 0`` runs in this process (one test,
    ``-s``, a debugger).
    """
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS"):
        return None
    from icr_jax.grasp._prepare import cpu_count
    return max(1, min(cpu_count(), 4))


@pytest.fixture(scope="session")
def shared() -> Path:
    return require_shared()


def model_path(name: str) -> Path:
    return require_shared() / "models" / f"{name}.obj"


@lru_cache(maxsize=None)
def ref_obj(name: str, center=None) -> "ref.RefObject":
    return ref.load(model_path(name), center=center)


@lru_cache(maxsize=None)
def icr_obj(name: str, center=None):
    import icr_jax as icr
    return icr.load_object(model_path(name), center=center)


@lru_cache(maxsize=None)
def ref_json(name: str) -> dict:
    import json
    with open(require_shared() / "ref" / name) as fh:
        return json.load(fh)


# ----------------------------------------------------------------------------- case descriptions
# A contact is described neutrally as a tuple:
#   ("frictional", mu, edges, centre) | ("soft", mu, edges, mu_t) | ("frictionless",)
# A TWS as ("sphere", radius) | ("insphere", scale) | ("discrete", (T, 6) array as nested tuples)

def icr_contact(desc):
    import icr_jax as icr
    kind = desc[0]
    if kind == "frictional":
        return icr.Frictional(mu=desc[1], edges=desc[2], centre_wrench=desc[3])
    if kind == "soft":
        return icr.SoftFinger(mu=desc[1], edges=desc[2], mu_t=desc[3])
    if kind == "frictionless":
        return icr.Frictionless()
    raise ValueError(desc)


def ref_contact(desc) -> "ref.Contact":
    kind = desc[0]
    if kind == "frictional":
        return ref.Contact("frictional", mu=desc[1], edges=desc[2], centre=desc[3])
    if kind == "soft":
        return ref.Contact("soft", mu=desc[1], edges=desc[2], centre=True, mu_t=desc[3])
    if kind == "frictionless":
        return ref.Contact("frictionless")
    raise ValueError(desc)


def icr_tws(desc):
    import icr_jax as icr
    if desc[0] == "sphere":
        return icr.SphereTWS(radius=desc[1])
    if desc[0] == "insphere":
        return icr.InsphereTWS(scale=desc[1])
    if desc[0] == "discrete":
        return icr.DiscreteTWS(np.array(desc[1], dtype=np.float64))
    raise ValueError(desc)


def ref_tws(desc) -> "ref.TWS":
    if desc[0] in ("sphere", "insphere"):
        return ref.TWS(desc[0], float(desc[1]))
    if desc[0] == "discrete":
        return ref.TWS("discrete", wrenches=tuple(tuple(float(x) for x in t) for t in desc[1]))
    raise ValueError(desc)


def icrcpp_contact(entry):
    """Neutral contact description of an icrcpp_*.json grasp entry."""
    t = entry["contact_type"]
    if t == "Frictional":
        return ("frictional", entry["mu"], entry["L"], True)
    if t == "Soft_Finger":
        return ("soft", entry["mu"], entry["L"], entry["mu_t"])
    if t == "Frictionless":
        return ("frictionless",)
    raise ValueError(t)


def icrcpp_tws(entry):
    if entry["tws"] == "alpha_0.75":
        return ("insphere", 0.75)
    if entry["tws"] == "abs_1e-3":
        return ("sphere", 1e-3)
    raise ValueError(entry["tws"])


def as_sets(regions):
    return [set(int(x) for x in r) for r in regions]


def region_diff(got, want):
    """Human-readable per-region set differences ('' if equal)."""
    out = []
    for n, (g, w) in enumerate(zip(as_sets(got), as_sets(want))):
        if g != w:
            out.append(f"region {n}: extra {sorted(g - w)} missing {sorted(w - g)} (sizes {len(g)} vs {len(w)})")
    if len(got) != len(want):
        out.append(f"{len(got)} regions vs {len(want)}")
    return "; ".join(out)


@lru_cache(maxsize=None)
def sampled_grasps(model: str, center, contact_desc, n_fingers: int, count: int, seed: int,
                   min_insphere: float = 0.0) -> tuple:
    """Seeded force-closure grasps drawn with the reference's own wrenches and hull."""
    o = ref_obj(model, center)
    gs = ref.sample_grasps(o, ref_contact(contact_desc), n_fingers, count, seed, min_insphere)
    return tuple(tuple(g) for g in gs)


@pytest.fixture(scope="module", autouse=True)
def _release_kernels():
    """Drop JAX's compiled kernels after each test module.

    Every compiled kernel holds 500-850 memory mappings in XLA's CPU JIT; Linux allows 65530 per
    process (vm.max_map_count), so a whole run in one process (several hundred kernel shapes)
    crashed inside XLA (SIGSEGV/SIGABRT in compile or serialize) once about 90 were alive.
    """
    yield
    jax.clear_caches()

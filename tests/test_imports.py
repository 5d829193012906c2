"""What ``import icr_jax`` does and exposes.

* No side effects: in a fresh interpreter, importing icr_jax leaves ``os.environ`` (XLA_FLAGS
  included) as it was and imports no JAX; using it (a whole ``compute_icr``, JAX imported by
  then) changes no JAX configuration value and no environment variable either.
* ``use_native_loops()`` is the explicit way to XLA's loop option: before JAX starts it adds the
  option (merged into existing backend options, a user's own value kept) and the probe
  ``native_loops()`` then says the option is in force; after JAX has started it warns and
  changes nothing.
* Submodules load lazily (``icr.data.cup()`` after ``import icr_jax as icr``); ``__all__``
  names exactly the public objects the package holds.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import types
from pathlib import Path

import pytest

import icr_jax as icr
from icr_jax.engine import _xla_flags as xla_flags

REPO = Path(__file__).resolve().parents[1]

SNAPSHOT = """
import json, os, sys
env_fresh = dict(os.environ)
import icr_jax
fresh = {"same_env": dict(os.environ) == env_fresh, "jax": "jax" in sys.modules,
         "modules": sorted(m for m in sys.modules if m.startswith("icr_jax"))}
import jax
def config():
    out = {}
    for k in sorted(jax.config.values):
        v = jax.config.values[k]
        out[k] = repr(getattr(v, "value", v))
    return out
env0, cfg0 = dict(os.environ), config()
cup = icr_jax.data.cup()                   # a submodule the package did not import
res = icr_jax.compute_icr(cup, icr_jax.data.CUP_GRASP)   # the whole pipeline, JAX started
env1, cfg1 = dict(os.environ), config()
modules = sorted(m for m in sys.modules if m.startswith("icr_jax"))
print(json.dumps({"fresh": fresh, "env": [env0, env1], "cfg": [cfg0, cfg1], "modules": modules,
                  "cup": [cup.num_points, len(icr_jax.data.CUP_GRASP)], "sizes": res.sizes.tolist(),
                  "native": icr_jax.native_loops()}))
"""


def _python(code: str, **env_extra: str) -> str:
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env.update(env_extra)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip().splitlines()[-1]


@pytest.mark.parametrize("xla_flags_env", [
    None, pytest.param("--xla_force_host_platform_device_count=2", marks=pytest.mark.slow)])
def test_import_changes_no_environment_variable_and_no_jax_setting(xla_flags_env):
    extra = {} if xla_flags_env is None else {"XLA_FLAGS": xla_flags_env}
    out = json.loads(_python(SNAPSHOT, **extra))
    assert out["fresh"] == {"same_env": True, "jax": False, "modules": ["icr_jax"]}
    before, after = out["env"]
    assert after == before
    assert after.get("XLA_FLAGS") == xla_flags_env
    assert out["cfg"][1] == out["cfg"][0]
    assert len(out["cfg"][0]) > 20                         # the snapshot really saw JAX's settings
    assert {"icr_jax.engine", "icr_jax.data"} <= set(out["modules"])   # ... after real use
    assert out["cup"] == [2911, 4] and min(out["sizes"]) > 0
    assert out["native"] is False       # without use_native_loops() the option is not in force


NATIVE = ("import os, warnings, icr_jax; warnings.simplefilter('error'); "
          "asked = icr_jax.use_native_loops(); "
          "print(repr((asked, os.environ.get('XLA_FLAGS'), icr_jax.native_loops())))")


def test_use_native_loops_before_jax_starts():
    asked, flags, native = eval(_python(NATIVE))
    assert asked is True and native is True
    assert flags == f"--xla_backend_extra_options={xla_flags.OPTION}={xla_flags.THRESHOLD}"


@pytest.mark.slow
def test_use_native_loops_merges_and_keeps_a_users_value():
    given = "--xla_backend_extra_options=xla_cpu_fold_all_constants=1 --xla_force_host_platform_device_count=2"
    _, flags, native = eval(_python(NATIVE, XLA_FLAGS=given))
    assert flags == (f"--xla_backend_extra_options=xla_cpu_fold_all_constants=1,{xla_flags.OPTION}="
                     f"{xla_flags.THRESHOLD} --xla_force_host_platform_device_count=2")
    assert native is True
    own = f"--xla_backend_extra_options={xla_flags.OPTION}=100"
    asked, flags, native = eval(_python(NATIVE, XLA_FLAGS=own))
    assert asked is True and flags == own
    assert native is False              # 100 bytes: loops of real size are not compiled natively


@pytest.mark.slow
def test_use_native_loops_after_jax_started_warns_and_changes_nothing():
    code = ("import os, warnings, jax.numpy as jnp; jnp.zeros(1).block_until_ready(); import icr_jax\n"
            "with warnings.catch_warnings(record=True) as w:\n"
            "    warnings.simplefilter('always'); asked = icr_jax.use_native_loops()\n"
            "print(repr((asked, os.environ.get('XLA_FLAGS'), [str(x.message) for x in w], "
            "icr_jax.native_loops())))")
    asked, flags, messages, native = eval(_python(code))
    assert asked is False and flags is None and native is False
    assert len(messages) == 1 and "before the first JAX computation" in messages[0]


@pytest.mark.parametrize("name", ["data", "analysis", "plot", "sweep", "mesh", "kernels", "engine", "grasp", "api"])
def test_submodules_are_attributes(name):
    mod = getattr(icr, name)
    assert isinstance(mod, types.ModuleType) and mod.__name__ == f"icr_jax.{name}"
    assert name in dir(icr)


def test_unknown_attribute_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no_such_thing"):
        icr.no_such_thing  # noqa: B018
    assert not hasattr(icr, "_private_module")


PUBLIC_AFTER_SUBMODULES = """
import importlib, json, pkgutil, types, icr_jax
OPTIONAL = {"matplotlib", "plotly", "dask", "distributed", "dask_jobqueue", "tqdm"}   # the extras
for m in pkgutil.iter_modules(icr_jax.__path__):
    if m.name == "__main__":
        continue
    try:
        importlib.import_module("icr_jax." + m.name)
    except ModuleNotFoundError as exc:   # a module of an extra that is not installed: left out
        if exc.name.split(".")[0] not in OPTIONAL:
            raise
print(json.dumps(sorted(n for n in icr_jax.__all__ if isinstance(getattr(icr_jax, n), types.ModuleType))))
"""


def test_public_names_stay_themselves_after_their_submodules_load():
    # importing a submodule sets the package attribute of its name: a public name that were
    # also a submodule's name would then be the module, not the function or class
    import pkgutil
    assert not set(icr.__all__) & {m.name for m in pkgutil.iter_modules(icr.__path__)}
    assert json.loads(_python(PUBLIC_AFTER_SUBMODULES)) == []


def test_all_matches_the_public_names():
    for name in icr.__all__:
        assert hasattr(icr, name), name
    assert len(set(icr.__all__)) == len(icr.__all__)
    public = {k for k, v in vars(icr).items()
              if not k.startswith("_") and not isinstance(v, types.ModuleType)}
    assert public - set(icr.__all__) == set()
    assert issubclass(icr.SweepError, icr.ICRError)
    from icr_jax import errors
    exported_errors = {n for n in icr.__all__ if n.endswith("Error")}
    defined = {n for n, v in vars(errors).items() if isinstance(v, type) and issubclass(v, Exception)
               and v.__module__ == errors.__name__}
    assert exported_errors == defined


def test_static_imports_name_the_lazy_exports():
    # static tools (type checkers, editor completion) read the ``if _TYPE_CHECKING:`` imports,
    # the running package reads _EXPORTS: the two must list the same names from the same modules
    import ast
    tree = ast.parse((REPO / "icr_jax" / "__init__.py").read_text())
    blocks = [n for n in tree.body if isinstance(n, ast.If) and getattr(n.test, "id", None) == "_TYPE_CHECKING"]
    assert len(blocks) == 1
    static = {}
    for node in blocks[0].body:
        assert isinstance(node, ast.ImportFrom) and node.level == 1, ast.dump(node)
        static.setdefault(node.module, set()).update(a.name for a in node.names if a.asname is None)
    assert static == {m: set(names) for m, names in icr._EXPORTS.items()}

"""The house rules, read from the source (AST), so that they stay true:

* the import graph of icr_jax's modules is acyclic (imports inside functions count);
* the device modules (decision rule, inclusion tests, growth kernels, zone table) import no
  host stage, nothing above them, and nothing that imports scipy or trimesh, directly or
  through another icr_jax module;
* no module takes another module's private name (``from m import _x`` or ``m._x``); private
  modules (``_welding``) are imported as modules, in the optax manner.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "icr_jax"
DEVICE = {"icr_jax.device._decision", "icr_jax.device._inclusion", "icr_jax.device._inclusion_lp",
          "icr_jax.device._growth_common", "icr_jax.device._growth", "icr_jax.device._growth_native",
          "icr_jax.device._zone_table"}
HOST_ONLY = ("scipy", "trimesh")


def _modules() -> dict:
    """{dotted module name: parsed tree} of every module of icr_jax."""
    out = {}
    for p in sorted(PKG.rglob("*.py")):
        rel = p.relative_to(PKG.parent).with_suffix("")
        name = ".".join(rel.parts[:-1] if rel.parts[-1] == "__init__" else rel.parts)
        out[name] = ast.parse(p.read_text(), str(p))
    return out


MODULES = _modules()


def _resolve(mod: str, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = mod.split(".")
    is_pkg = (PKG.parent / Path(*base) / "__init__.py").exists()
    base = base if is_pkg else base[:-1]
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _edges(mod: str, tree) -> tuple[set, set, list]:
    """(icr_jax modules imported, outside top-level packages imported, private names taken)."""
    inner, outer, private = set(), set(), []
    aliases = {}
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            for a in n.names:
                (inner if a.name.startswith("icr_jax") else outer).add(a.name if a.name.startswith("icr_jax")
                                                                       else a.name.split(".")[0])
        elif isinstance(n, ast.ImportFrom):
            src = _resolve(mod, n)
            if not src.startswith("icr_jax"):
                outer.add(src.split(".")[0])
                continue
            for a in n.names:
                sub = f"{src}.{a.name}"
                if sub in MODULES:                       # a module: an edge to it
                    inner.add(sub)
                    aliases[a.asname or a.name] = sub
                else:
                    inner.add(src)
                    if a.name.startswith("_") and not a.name.startswith("__"):
                        private.append(f"from {src} import {a.name}")
    for n in ast.walk(tree):
        if (isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name) and n.value.id in aliases
                and n.attr.startswith("_") and not n.attr.startswith("__")):
            private.append(f"{aliases[n.value.id]}.{n.attr}")
    inner.discard(mod)
    return {m for m in inner if m in MODULES}, outer, private


GRAPH = {m: _edges(m, t) for m, t in MODULES.items()}


def test_the_rules_see_the_package():
    assert len(MODULES) > 40 and DEVICE <= set(MODULES)
    assert "icr_jax.device._decision" in GRAPH["icr_jax.device._growth"][0] | set().union(
        *(GRAPH[m][0] for m in GRAPH["icr_jax.device._growth"][0]))


def test_import_graph_is_acyclic():
    state, stack, cycles = {}, [], []

    def visit(m):
        state[m] = "open"
        stack.append(m)
        for n in sorted(GRAPH[m][0]):
            if state.get(n) == "open":
                cycles.append(stack[stack.index(n):] + [n])
            elif n not in state:
                visit(n)
        stack.pop()
        state[m] = "done"

    for m in sorted(GRAPH):
        if m not in state:
            visit(m)
    assert not cycles, "import circles: " + "; ".join(" -> ".join(c) for c in cycles)


def _closure(mod: str) -> set:
    seen, todo = set(), [mod]
    while todo:
        m = todo.pop()
        for n in GRAPH[m][0]:
            if n not in seen:
                seen.add(n)
                todo.append(n)
    return seen


@pytest.mark.parametrize("mod", sorted(DEVICE))
def test_device_modules_import_no_host_stage(mod):
    reach = _closure(mod)
    allowed = DEVICE | {"icr_jax", "icr_jax.device", "icr_jax.errors"}
    assert reach <= allowed, f"{mod} reaches {sorted(reach - allowed)}"
    outside = set().union(GRAPH[mod][1], *(GRAPH[m][1] for m in reach))
    assert not outside & set(HOST_ONLY), f"{mod} imports {sorted(outside & set(HOST_ONLY))}"


def test_no_module_takes_another_modules_private_name():
    bad = {m: GRAPH[m][2] for m in GRAPH if GRAPH[m][2]}
    assert not bad, bad

"""Write notebooks/05_functional_core.ipynb (without outputs).

    python notebooks/make_kernels_notebook.py

Edit the cells here, not in the .ipynb, and rerun.  The notebook jits and vmaps the functional
core (icr_jax.kernels) over 64 cup grasps and checks it against compute_icr_batch; it runs in
well under a minute on a 2-core CPU (most of it compiling the two kernels).
"""
from __future__ import annotations

from pathlib import Path

from cells import code, md, write

HERE = Path(__file__).resolve().parent
OUT = HERE / "05_functional_core.ipynb"


CELLS = [
    md("""
# The functional core: jit and vmap over grasps

`compute_icr_batch` is host orchestration: it schedules kernel calls, threads and host
re-decisions for you. `icr_jax.kernels` is the same computation as pure functions on
NamedTuple pytrees, for research code that wants to write its own JAX:

1. `kernels.prepare(obj, grasps, contact, tws, test)`: host work (Qhull, ε, search zones) into
   fixed-shape arrays with a leading batch axis B;
2. `kernels.vertex_tests(p)` and `kernels.grow(p)`: one grasp's device computation, mapped over
   the batch with `jax.vmap` and compiled with `jax.jit`;
3. `kernels.finish(prepared, growth)`: the host's exact float64 decisions of whatever the device
   could not certify, giving the same `BatchResult` as `compute_icr_batch`.
"""),
    code('''
import time

import jax
import numpy as np

import icr_jax as icr
from icr_jax import data, kernels

obj = data.cup()
contact = icr.Frictional(mu=0.5, edges=4)   # 4 cone edges + the centre column: M = 5 wrenches per finger
tws = icr.InsphereTWS(0.75)
grasps = icr.random_grasps(obj, contact, n_fingers=4, count=64, seed=0)
print(obj.name, obj.num_points, "vertices;", grasps.shape[0], "grasps of", grasps.shape[1], "fingers")
'''),
    md("""
## Prepare (host)

Every array leaf of `Prepared` has the batch axis first; the zones are padded to one
`Capacity` (pass your own to make several batches share one compiled shape). The object's wrench
table `W` and neighbour table `nbr` are broadcast views on the host, but `jit` copies them once
per grasp to the device: they are most of a batch's memory.
"""),
    code('''
prepared = kernels.prepare(obj, grasps, contact, tws, test="primitive")
print(prepared.setup.capacity)
for name, leaf in zip(kernels.Prepared._fields, jax.tree.leaves(prepared)):
    print(f"{name:16s} {str(leaf.shape):22s} {leaf.dtype}")
print(f"device copy of the tables: {(prepared.W.size * prepared.W.itemsize + prepared.nbr.size * 4) / 1e6:.0f} MB")
'''),
    md("""
## Vertex tests and growth (device, jit + vmap)

`vertex_tests` decides every (finger, vertex): 1 passes, 0 fails, −1 too close to the threshold
to certify in float32. `grow` grows each finger's region from its seed, through undecided vertices
as if they passed, so that it reaches every vertex whose exact decision could matter.
"""),
    code('''
t = time.perf_counter()
codes = jax.block_until_ready(jax.jit(jax.vmap(kernels.vertex_tests))(prepared))
print(f"vertex_tests: {codes.shape} {codes.dtype} in {time.perf_counter() - t:.1f} s (compile included)")
print({int(c): int((codes == c).sum()) for c in (1, 0, -1)})

t = time.perf_counter()
growth = jax.block_until_ready(jax.jit(jax.vmap(kernels.grow))(prepared))
print(f"grow: masks {growth.masks.shape} in {time.perf_counter() - t:.1f} s (compile included)")
print("undecided members:", int(growth.undecided.sum()), " overflow:", bool(growth.overflow.any()))
'''),
    md("""
## Finish (host, float64) and the check against `compute_icr_batch`

`finish` decides the undecided members exactly and takes each seed's connected component: the
regions are those of `compute_icr_batch`, bit for bit, and the certified codes are the exact
decisions (`explore="all"` keeps every qualifying vertex; the seed is in its region regardless).
"""),
    code('''
res = kernels.finish(prepared, growth)
ref = icr.compute_icr_batch(obj, grasps, contact, tws, test="primitive")
assert np.array_equal(res.masks, ref.masks) and np.array_equal(res.status, ref.status)
print("regions equal to compute_icr_batch for all", len(grasps), "grasps; sizes of the first three:")
print(res.sizes[:3])

every = icr.compute_icr_batch(obj, grasps, contact, tws, test="primitive", explore="all")
seeds = np.zeros(codes.shape, bool)
seeds[np.arange(len(grasps))[:, None], np.arange(grasps.shape[1]), grasps] = True
certified = (np.asarray(codes) != -1) & ~seeds
assert np.array_equal(np.asarray(codes)[certified] == 1, every.masks[certified])
print(f"certified codes equal the exact decisions on {int(certified.sum())} (finger, vertex) pairs")
'''),
]


def main():
    write(CELLS, OUT)


if __name__ == "__main__":
    main()

"""Write the example notebooks of icr_jax (without outputs).

    python notebooks/make_notebooks.py

Edit the cells here, not in the .ipynb files, and rerun; tests/test_notebooks.py executes
every notebook in this folder.
"""
from __future__ import annotations

from pathlib import Path

from cells import code, md, write

HERE = Path(__file__).resolve().parent

SETUP = '''\
import tempfile, time
from pathlib import Path

import numpy as np
from IPython.display import Image, display

import icr_jax as icr
icr.use_native_loops()  # XLA's native loops (faster growth kernel); before any JAX computation
from icr_jax import analysis, data, plot

PICS = Path(tempfile.mkdtemp(prefix="icr_jax_"))  # pictures go to a scratch folder
'''


def _quickstart_object():
    """The introduction, the setup and the cup."""
    return [
        md("""
# icr_jax quickstart: the cup

Independent contact regions (ICR, Krug et al., IROS 2010): for a force-closure grasp with N
fingers, N patches of the surface such that *any* choice of one contact point per patch still
resists every wrench of the task wrench space. This notebook computes them for the paper's cup,
with the primitive test and with the exact LP test, and draws them.
"""),
        code(SETUP),
        md("""
## The object

`data.cup()` loads the bundled mesh (from icrcpp, GPL-3.0). Normals in the file point **into**
the object and are used as given. Torques are taken about the centre of mass (the paper's choice;
`center=None` uses the file origin like icrcpp) and divided by λ, the largest distance of a vertex
from that origin.
"""),
        code('''
obj = data.cup()
print(obj.name, obj.num_points, "vertices,", len(obj.faces), "faces")
print("origin:", obj.origin_kind, obj.origin, " lambda =", round(obj.lam, 5), "m")
print("default grasp:", data.CUP_GRASP)
'''),
    ]


def _quickstart_regions():
    """The regions with the primitive and the LP test, and a warm call's time."""
    return [
        md("""
## Regions with the primitive test (paper Alg. 3)

Defaults: frictional contact μ = 0.5 with an 8-edge cone plus the centre column, and a ball task
wrench space of 0.75 × the grasp's own GWS insphere radius (the paper's Table I setting).
"""),
        code('''
contact = icr.Frictional(mu=0.5, edges=8)
tws = icr.InsphereTWS(0.75)
prim = icr.compute_icr(obj, data.CUP_GRASP, contact=contact, tws=tws, test="primitive")
print("status:", prim.status.label, " sizes:", prim.sizes.tolist(), " total:", prim.num_points)
for n, r in enumerate(prim.regions):
    print(f"finger {n + 1} (seed {data.CUP_GRASP[n]}):", r.tolist())
'''),
        md("""
## The LP test (paper Alg. 2)

The LP test accepts a vertex when some convex combination of its cone's wrenches lies in each
search zone, so its regions contain the primitive ones. icr_jax decides most vertices with
certificates on the device and re-decides the rest in float64 on the host (HiGHS), so the
decisions equal those of an LP solver.
"""),
        code('''
lp = icr.compute_icr(obj, data.CUP_GRASP, contact=contact, tws=tws, test="lp")
print("LP sizes:", lp.sizes.tolist(), " primitive sizes:", prim.sizes.tolist())
print("host re-decisions:", lp.host_decisions, " HiGHS solves:", lp.lp_solves)
assert all(set(p) <= set(l) for p, l in zip(prim.regions, lp.regions))
'''),
        code('''
# a second call reuses the compiled kernels
t = time.perf_counter()
icr.compute_icr(obj, data.CUP_GRASP, contact=contact, tws=tws, test="primitive")
print(f"primitive, warm: {1e3 * (time.perf_counter() - t):.1f} ms")
t = time.perf_counter()
icr.compute_icr(obj, data.CUP_GRASP, contact=contact, tws=tws, test="lp")
print(f"LP, warm: {1e3 * (time.perf_counter() - t):.1f} ms")
'''),
    ]


def _quickstart_pictures():
    """Static pictures and the optional plotly figure."""
    return [
        md("## Pictures"),
        code('''
display(Image(plot.render_png(obj, prim, PICS / "prim.png", views=("front", "back", "top"), dpi=80)))
display(Image(plot.render_png(obj, lp, PICS / "lp.png", views=("front", "back", "top"), dpi=80)))
'''),
        md("""
Interactive 3-D (rotate, zoom, hover for vertex ids) needs plotly: `pip install "icr-jax[plot]"`.
"""),
        code('''
try:
    fig = plot.plotly_figure(obj, lp)
    print("plotly figure with", len(fig.data), "traces; call plot.show(obj, lp) to display it")
except ImportError as exc:
    print(exc)
'''),
    ]


def _quickstart_analysis():
    """Region centres, the uncertainty grasp index and the JSON record."""
    return [
        md("""
## Region centres and the uncertainty grasp index

`analysis.region_centres` gives each region's geodesic medoid; Kim et al.'s uncertainty grasp
index sums the distances from the grasp points to those centres (in metres here).
"""),
        code('''
centres = analysis.region_centres(obj, lp)
print("centres:", centres.tolist())
print(f"uncertainty grasp index: {1e3 * analysis.uncertainty_grasp_index(obj, lp):.2f} mm")
# a grasp at the centres
better = icr.compute_icr(obj, centres, contact=contact, tws=tws, test="lp")
print("regions of the centred grasp:", better.sizes.tolist())
'''),
        md("""
## Saving a result

`to_json()` is what `icr-jax compute --json` writes: regions, num_points, conditions (every
parameter, the origin included) and timings.
"""),
        code('''
j = lp.to_json()
print(sorted(j))
print(j["conditions"])
'''),
    ]


def _quickstart_refinement():
    """Area against edge length, smooth and flat surface models."""
    return [
        md("""
## Regions that converge: refining with the smooth surface model

The cup's own regions are a dozen vertices each (`res.resolved` is False): their areas measure
the mesh more than the grasp. `icr.refine(obj, max_edge)` subdivides the mesh; with
`surface="smooth"` (the default) a new vertex's normal blends its original face's corner normals,
so the areas converge as the edge length goes down, while with `surface="flat"` every original
edge stays a crease and the areas keep shrinking. `bench/convergence.py` measures this on
low-poly meshes.
"""),
        code('''
import matplotlib.pyplot as plt

diag = float(np.linalg.norm(np.ptp(obj.points, axis=0)))
edges = [diag / 20, diag / 40, diag / 80]
curves = {}
for surface in ("smooth", "flat"):
    curves[surface] = []
    for h in edges:
        r = icr.compute_icr(icr.refine(obj, h, surface=surface), data.CUP_GRASP, contact=contact, tws=tws)
        curves[surface].append(analysis.region_areas(r.obj, r.masks) * 1e6)   # mm^2, resolved or not
        print(f"{surface:6s} max edge {1e3 * h:5.2f} mm: {r.obj.num_points:6d} vertices, areas "
              + " ".join(f"{a:6.1f}" for a in curves[surface][-1]) + " mm^2, resolved " + str(r.resolved.tolist()))
fig, ax = plt.subplots(figsize=(6, 3.5))
for surface, style in (("smooth", "-o"), ("flat", "--s")):
    a = np.array(curves[surface])
    for n in range(a.shape[1]):
        ax.plot(1e3 * np.array(edges), a[:, n], style, color=f"C{n}", label=f"finger {n + 1}, {surface}")
ax.set_xscale("log"); ax.set_xlabel("longest edge (mm)"); ax.set_ylabel("region area (mm²)")
ax.legend(fontsize=7, ncol=2); fig.tight_layout(); fig.savefig(PICS / "convergence.png", dpi=90)
display(Image(str(PICS / "convergence.png")))
'''),
    ]


def quickstart():
    """The cup: primitive and LP regions, pictures, region centres, refining and saving a result."""
    return (_quickstart_object() + _quickstart_regions() + _quickstart_pictures() + _quickstart_analysis()
            + _quickstart_refinement())


def sweep():
    return [
        md("""
# A small sweep: region sizes against μ and L

Thirty random force-closure grasps of the cup, their regions computed in batches
(`icr.compute_icr_batch`: one compiled kernel per shape, Qhull in threads) under several
friction coefficients μ and cone resolutions L.
"""),
        code(SETUP + '''
import matplotlib.pyplot as plt
'''),
        code('''
obj = data.cup()
# force closure under the weakest model of the sweep (mu = 0.2, L = 6)
grasps = icr.random_grasps(obj, icr.Frictional(mu=0.2, edges=6), n_fingers=4, count=30, seed=0)
print(grasps.shape, grasps[:3].tolist())
'''),
        code('''
conditions = [(0.2, 8), (0.5, 8), (0.8, 8), (0.5, 6)]
results = {}
for mu, L in conditions:
    t = time.perf_counter()
    b = icr.compute_icr_batch(obj, grasps, contact=icr.Frictional(mu=mu, edges=L), tws=icr.InsphereTWS(0.75))
    ok = b.status == icr.Status.OK
    results[mu, L] = b
    print(f"mu={mu} L={L}: {ok.sum()}/{len(ok)} OK, mean region size {b.sizes[ok].mean():5.2f}, "
          f"median ICR points {np.median(b.num_points[ok]):5.1f}  ({time.perf_counter() - t:.1f} s incl. compile)")
'''),
        code('''
fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
bins = np.arange(0, 45, 2)
for mu in (0.2, 0.5, 0.8):
    b = results[mu, 8]
    axes[0].hist(b.sizes[b.status == icr.Status.OK].ravel(), bins=bins, histtype="step", lw=2, label=f"μ = {mu}")
axes[0].set(title="L = 8", xlabel="region size (vertices)", ylabel="regions")
for L in (6, 8):
    b = results[0.5, L]
    axes[1].hist(b.sizes[b.status == icr.Status.OK].ravel(), bins=bins, histtype="step", lw=2, label=f"L = {L}")
axes[1].set(title="μ = 0.5", xlabel="region size (vertices)")
for ax in axes:
    ax.legend()
fig.tight_layout()
plt.show()
'''),
        md("""
More friction widens every cone, so regions grow with μ; a finer cone (larger L) approximates
the true friction cone better and also gives slightly larger regions. The batch results are the
same as calling `compute_icr` grasp by grasp:
"""),
        code('''
b = results[0.5, 8]
i = int(np.flatnonzero(b.status == icr.Status.OK)[0])
single = icr.compute_icr(obj, grasps[i], contact=icr.Frictional(mu=0.5, edges=8), tws=icr.InsphereTWS(0.75))
assert all(np.array_equal(x, y) for x, y in zip(b.regions[i], single.regions))
print("grasp", grasps[i].tolist(), "sizes", single.sizes.tolist())
'''),
    ]


def _contact_frictionless():
    """The introduction, the setup and a 7-finger frictionless grasp."""
    return [
        md("""
# Contact models and task wrench spaces

* frictionless point contacts (one wrench per contact: force closure needs at least 7 fingers),
* frictional point contacts (a linearised Coulomb cone),
* soft fingers (the cone plus torsion about the normal),

and two task wrench spaces: a ball, and a finite set of wrenches (its convex hull).
"""),
        code(SETUP),
        code('''
obj = data.cup()
sphere = icr.SphereTWS(radius=0.03)   # absolute radius in the lambda-scaled wrench space
'''),
        md("""
## Frictionless, 7 fingers

Seven normal forces leave little margin: the GWS insphere radii are two orders of magnitude
smaller than with friction, so the task here is a ball of half the grasp's own insphere radius.
Of 40 random force-closure grasps we keep the one with the largest insphere.
"""),
        code('''
frictionless = icr.Frictionless()
candidates = icr.random_grasps(obj, frictionless, n_fingers=7, count=40, seed=0)
W = icr.primitive_wrenches(obj, frictionless)
radii = [icr.grasp_wrench_space(W[g]).insphere_radius for g in candidates]
g7 = candidates[int(np.argmax(radii))]
r7 = icr.compute_icr(obj, g7, contact=frictionless, tws=icr.InsphereTWS(0.5))
print("grasp", g7.tolist())
print("sizes", r7.sizes.tolist(), " insphere radius", round(r7.insphere_radius, 4))
display(Image(plot.render_png(obj, r7, PICS / "frictionless.png", views=("front", "back", "top"), dpi=70)))
'''),
    ]


def _contact_friction_models():
    """Frictional and soft-finger contacts on the same grasp."""
    return [
        md("## Frictional and soft-finger contacts on the same grasp"),
        code('''
grasp = data.CUP_GRASP
models = {
    "frictional mu=0.5": icr.Frictional(mu=0.5, edges=8),
    "soft finger mu=0.5, mu_t=0.5": icr.SoftFinger(mu=0.5, edges=8, mu_t=0.5),
}
res = {}
for name, c in models.items():
    res[name] = icr.compute_icr(obj, grasp, contact=c, tws=sphere)
    print(f"{name:30s} wrenches per contact: {c.num_columns()}, sizes {res[name].sizes.tolist()}")
'''),
        code('''
for name, r in res.items():
    display(Image(plot.render_png(obj, r, PICS / f"{name.split()[0]}.png", views=("front", "back"), dpi=70,
                                  title=name)))
'''),
    ]


def _contact_tws():
    """A ball against finite task wrench spaces."""
    return [
        md("""
## A ball against a finite task wrench space

`DiscreteTWS` takes wrenches (T, 6) in the same scaled units as the grasp's wrenches. The 12
wrenches ±r·e_k span a cross-polytope inscribed in the ball of radius r: a smaller task, so its
regions contain the ball's. A task that only asks to hold the cup against gravity (a downward
force, with a little torque either way) is smaller still in most directions.
"""),
        code('''
r = sphere.radius
axes = np.concatenate([np.eye(6), -np.eye(6)]) * r
cross = icr.DiscreteTWS(axes)
gravity = icr.DiscreteTWS(np.array([[0, 0, -r, 0, 0, 0], [0, 0, -r, r / 4, 0, 0], [0, 0, -r, 0, r / 4, 0]]))
frictional = models["frictional mu=0.5"]
for name, t in [("ball", sphere), ("cross-polytope", cross), ("gravity", gravity)]:
    out = icr.compute_icr(obj, grasp, contact=frictional, tws=t)
    print(f"{name:15s} sizes {out.sizes.tolist()}  total {out.num_points}")
    if name == "ball":
        ball = out
    if name == "cross-polytope":  # a subset of the ball: every region grows or stays
        assert all(set(a) <= set(b) for a, b in zip(ball.regions, out.regions))
'''),
    ]


def contact_models():
    """Frictionless, frictional and soft-finger contacts; ball and finite task wrench spaces."""
    return _contact_frictionless() + _contact_friction_models() + _contact_tws()


NOTEBOOKS = {
    "01_quickstart.ipynb": quickstart,
    "02_sweep.ipynb": sweep,
    "03_contact_models.ipynb": contact_models,
}


def main():
    for name, make in NOTEBOOKS.items():
        write(make(), HERE / name)


if __name__ == "__main__":
    main()

"""Write notebooks/04_tasks_and_planar.ipynb (without outputs).

    python notebooks/make_task_notebook.py

Edit the cells here, not in the .ipynb, and rerun.  The notebook runs in well under 2 minutes
on a 2-core CPU (the grasp search over 1000 candidates takes most of it).
"""
from __future__ import annotations

from pathlib import Path

from cells import code, md, write

HERE = Path(__file__).resolve().parent
OUT = HERE / "04_tasks_and_planar.ipynb"


CELLS = [
    md("""
# Task wrench spaces from the object, and planar objects

Krug et al. (IROS 2010) model a task by the wrenches the environment can exert on the object
(Sec. II-E): frictionless point disturbances of total magnitude F_D at any surface point,
OWS_D (a scaled version of Pollard's Object Wrench Space), enlarged for gravity F_grav by
scaling its force part by (1 + F_grav / F_D) (Borst et al.; valid with torques about the centre
of mass).  This notebook

1. builds that task for the paper's cup and reproduces the Sec. IV-B example (primitive test,
   μ = 0.8, L = 8, F_G = 10, F_D = 0.6, F_grav = 1.5);
2. reproduces the Sec. III-A comparison with Roa & Suárez on a 60-point ellipse: their single,
   intersected search region per finger collapses for μ ≳ 0.27, the primitive search zones do not.
"""),
    code('''
import sys, tempfile, time
from pathlib import Path

import numpy as np
import matplotlib
import matplotlib.pyplot as plt
from IPython.display import Image, display

try:
    import icr_jax as icr
except ImportError:                      # run from a checkout that is not installed
    sys.path.insert(0, str(Path.cwd().parent))
    import icr_jax as icr
icr.use_native_loops()  # XLA's native loops (faster growth kernel); before any JAX computation
from icr_jax import data
from icr_jax.grasp import best_containing_grasp

try:
    from icr_jax.plot import render_png
except ImportError:                      # the picture module is optional
    render_png = None
PICS = Path(tempfile.mkdtemp(prefix="icr_jax_tasks_"))


def show(fig, name):
    """Show a matplotlib figure as a PNG (works with any backend, inline or headless)."""
    fig.savefig(PICS / name, dpi=90)
    plt.close(fig)
    display(Image(str(PICS / name)))


'''),
    md("""
## 1. The cup with OWS_D and gravity (paper Sec. IV-B)

`ows_tws(obj, force=F_D, gravity=F_grav)` returns a `DiscreteTWS`: the zero wrench (disturbances
of total magnitude *at most* F_D) and, for every vertex s, `(c F_D n_s, p_s × F_D n_s / λ)` with
c = 1 + F_grav / F_D, λ = `obj.lam` and torques about the centre of mass.  The grasp forces'
magnitude F_G is the contact model's `force=`; the paper requires F_D ≤ F_G (pass `contact=`
to have it checked).  For 6-D sets this large `reduce="auto"` keeps every point: nearly all of
them are hull vertices (2524 of 2912 for the cup) and Qhull would need ~17 s to find that out.
"""),
    code('''
obj = data.cup(center="mass")                                # torques about the centre of mass
contact = icr.Frictional(mu=0.8, edges=8, force=10)          # F_G = 10, centre column included
tws = icr.ows_tws(obj, force=0.6, gravity=1.5, contact=contact)
print(obj.num_points, "vertices; origin:", obj.origin_kind, "; lambda =", round(obj.lam, 5))
print("TWS:", tws.wrenches.shape, "wrenches; max |force| =", np.linalg.norm(tws.wrenches[:, :3], axis=1).max().round(3),
      "; max |torque/lambda| =", np.linalg.norm(tws.wrenches[:, 3:], axis=1).max().round(3))
'''),
    md("""
The paper does not publish its grasp.  Our selection rule: draw 1000 random 4-vertex grasps with
`np.random.default_rng(0)`, keep those that are force closure and contain the TWS, and take the one
with the largest containment margin min_h (b_h − ε_h), i.e. the grasp that holds the task with
the most room to spare (this favours well-spread contacts).
"""),
    code('''
t0 = time.perf_counter()
grasp, margin, n_ok, idx = best_containing_grasp(obj, contact, tws, n_fingers=4, candidates=1000, seed=0)
P = obj.points[grasp]
dmin = min(np.linalg.norm(P[i] - P[j]) for i in range(4) for j in range(i + 1, 4))
print(f"{n_ok} of 1000 candidates contain the TWS; best: candidate {idx}, grasp {grasp.tolist()}, "
      f"margin {margin:.3f}, closest contacts {dmin:.3f} m apart ({time.perf_counter() - t0:.1f} s)")
'''),
    code('''
t0 = time.perf_counter()
res = icr.compute_icr(obj, grasp, contact=contact, tws=tws, test="primitive")   # compiles
first = time.perf_counter() - t0
times = []
for _ in range(5):
    t0 = time.perf_counter()
    res = icr.compute_icr(obj, grasp, contact=contact, tws=tws, test="primitive")
    times.append(time.perf_counter() - t0)
print("status:", res.status.label, " sizes:", res.sizes.tolist())
print(f"{res.num_points} ICR points (paper: 52, for its own grasp) in {np.median(times):.3f} s "
      f"median of 5 warm runs (paper: 0.41 s in Matlab); first call, with compilation: {first:.2f} s")
print("timing of the last run:", {k: round(v, 4) for k, v in res.timing_s.items()})
'''),
    code('''
if render_png is not None:
    display(Image(render_png(obj, res, PICS / "cup_ows.png", views=("front", "back", "top"), dpi=80,
                             title=f"cup, OWS_D (F_D = 0.6, F_grav = 1.5), primitive test: {res.num_points} points")))
else:
    fig = plt.figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    ax.scatter(*obj.points.T, s=1, c="0.8")
    for n, r in enumerate(res.regions):
        ax.scatter(*obj.points[r].T, s=8, label=f"finger {n + 1}: {len(r)}")
    ax.scatter(*obj.points[grasp].T, s=80, c="k", marker="s")
    ax.legend(); show(fig, "cup_ows.png")
'''),
    md("""
Larger tasks never give larger regions: the task without gravity contains fewer wrenches, so its
regions contain ours.
"""),
    code('''
for F_D, F_g in [(0.3, 0.0), (0.6, 0.0), (0.6, 1.5)]:
    r = icr.compute_icr(obj, grasp, contact=contact, tws=icr.ows_tws(obj, force=F_D, gravity=F_g))
    print(f"F_D = {F_D}, F_grav = {F_g}: sizes {r.sizes.tolist()}, {r.num_points} points")
'''),
    md("""
## 2. Planar objects: Roa–Suárez vs. the primitive search zones (paper Sec. III-A, Fig. 4)

`icr.ellipse(a=2, b=1, n=60)` is a planar object (K = 3 wrenches (f_x, f_y, τ_z/λ)) with ring
neighbours.  The paper's planar example has cones of **two edges**, so the centre column is off
(`centre_wrench=False`).  The grasp (not published) is [8, 22, 38, 52]: two fingers on each long
side, symmetric, at parameter angles 48°, 132°, 228°, 312°; it is force closure for every μ in
the sweep.  The task is a small ball (radius 10⁻³).

`test="roa"` is Roa & Suárez's rule: one search region per finger, the intersection of all its
primitive zones, and a vertex qualifies if one primitive wrench lies strictly inside it.
"""),
    code('''
ell = icr.ellipse(2.0, 1.0, 60)
GRASP = [8, 22, 38, 52]
ball = icr.SphereTWS(1e-3)
mus = np.round(np.arange(0.10, 0.605, 0.01), 2)
tests = ("primitive", "lp", "roa")
sizes = {t: [] for t in tests}
for mu in mus:
    c = icr.Frictional(mu=float(mu), centre_wrench=False)
    for t in tests:
        sizes[t].append(icr.compute_icr(ell, GRASP, contact=c, tws=ball, test=t).num_points)
sizes = {t: np.array(v) for t, v in sizes.items()}
collapse = mus[np.argmax(sizes["roa"] <= len(GRASP))] if np.any(sizes["roa"] <= len(GRASP)) else None
print("Roa-Suarez regions are only the seeds from mu =", collapse, "on (paper: mu >= 0.27)")
print("smallest total of ours over the sweep: primitive", sizes["primitive"].min(), ", LP", sizes["lp"].min())
'''),
    code('''
fig, ax = plt.subplots(figsize=(7, 3.8))
for t, style in zip(tests, ("o-", "s--", "^-")):
    ax.plot(mus, sizes[t], style, ms=3.5, label={"primitive": "primitive zones (Alg. 3)",
                                                 "lp": "primitive zones, LP test (Alg. 2)",
                                                 "roa": "Roa–Suárez (intersected region)"}[t])
ax.axvline(0.27, color="0.5", ls=":", label="paper: Roa–Suárez empty for μ ≥ 0.27")
ax.axhline(len(GRASP), color="0.8", lw=0.8)
ax.set_xlabel("friction coefficient μ (2-edge cones)"); ax.set_ylabel("ICR points (all 4 regions)")
ax.set_title("60-point ellipse, grasp [8, 22, 38, 52]"); ax.legend(fontsize=8); fig.tight_layout()
show(fig, "sweep.png")
'''),
    code('''
def draw(ax, obj, res, title):
    P = obj.points
    ring = np.vstack([P, P[:1]])
    ax.fill(ring[:, 0], ring[:, 1], color="0.92"); ax.plot(ring[:, 0], ring[:, 1], color="0.5", lw=0.8)
    for n, r in enumerate(res.regions):
        ax.scatter(*P[r].T, s=22, color=f"C{n}", zorder=3)
        ax.scatter(*P[res.grasp[n]], s=120, color=f"C{n}", edgecolor="k", marker="s", zorder=4)
    ax.plot(0, 0, "k+"); ax.set_aspect("equal"); ax.set_axis_off()
    ax.set_title(f"{title}: {res.sizes.tolist()}", fontsize=9)

fig, axes = plt.subplots(2, 3, figsize=(11, 4.6))
for row, mu in zip(axes, (0.2, 0.4)):
    c = icr.Frictional(mu=mu, centre_wrench=False)
    for ax, t in zip(row, tests):
        draw(ax, ell, icr.compute_icr(ell, GRASP, contact=c, tws=ball, test=t), f"μ = {mu}, {t}")
fig.tight_layout(); show(fig, "ellipse_regions.png")
'''),
    md("""
`bench/roa_ellipse.py` runs the same sweep, refines the collapse by bisection (μ ≈ 0.2718) and
records it in `bench/results/roa_ellipse.json`; it also shows that the seeds themselves stop
passing the Roa–Suárez test from μ = 0.25 on (the seed is always kept in its region).
"""),
]


def main():
    write(CELLS, OUT)


if __name__ == "__main__":
    main()

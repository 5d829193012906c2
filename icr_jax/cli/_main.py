"""The ``icr-jax`` command line.

    icr-jax compute cup --json out/cup.json --png out/cup.png
    icr-jax compute model.obj --grasp 12 345 678 910 --test lp --json out/r.json
    icr-jax render out/r.json --model model.obj --png out/r.png

Exit status: 0 on success; 1 when the computation cannot be done (missing or broken mesh,
bad grasp, grasp not force closure, TWS not contained, unwritable output: any
:class:`~icr_jax.errors.ICRError` or OSError), reported as one line
``icr-jax: error: <message>`` on stderr; 2 for a usage error (unknown option, bad value).

Extension points.  A subcommand is a :class:`Command`; each module of
:data:`COMMAND_MODULES` lists its own in a ``COMMANDS`` tuple, and :func:`default_commands` gathers
them.  A program adds one of its own by passing ``commands=cli.default_commands() + (Command(...),)``
to :func:`main` or :func:`build_parser`.  The
option groups used by ``compute`` (:func:`add_model_arguments`, :func:`add_contact_arguments`,
:func:`add_tws_arguments`, :func:`add_test_arguments`, :func:`add_output_arguments`) and their
readers (:func:`load_model`, :func:`contact_from_args`, :func:`tws_from_args`) are public so
that other subcommands take the same options with the same spelling.  ``compute`` and
``render`` are in :mod:`icr_jax.cli._compute`, what ``compute`` prints and saves in
:mod:`icr_jax.cli._report`.
"""
from __future__ import annotations

import argparse
import importlib
import math
import os
import sys
import warnings
from typing import Callable, NamedTuple, Optional, Sequence


from icr_jax.cli._report import write_json

__all__ = ["main", "build_parser", "default_commands", "Command", "COMMAND_MODULES", "CLIError",
           "add_model_arguments", "add_contact_arguments", "add_tws_arguments", "add_test_arguments",
           "add_output_arguments", "load_model", "contact_from_args", "tws_from_args", "write_json",
           "enable_x64_if", "add_ids_argument", "add_resolution_arguments", "number_type", "vertex_id_type",
           "resolution_type", "point_type", "parse_views", "is_bundled", "MODEL_HELP", "add_picture_arguments"]

PROG = "icr-jax"


class CLIError(Exception):
    """A failure to report as one line on stderr with exit status 1."""


class Command(NamedTuple):
    """A subcommand.

    Attributes:
      name: the word after ``icr-jax``.
      help: one line for ``icr-jax --help``.
      configure: adds the subcommand's arguments to its ``ArgumentParser``.
      run: does the work; returns the exit status (0).  It may raise ``ICRError``, ``OSError``
        or :class:`CLIError` for a one-line error with exit status 1.
      description: the longer text of ``icr-jax NAME --help`` (default: ``help``).
    """

    name: str
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    description: str = ""


#: The modules whose ``COMMANDS`` tuples make up ``icr-jax`` (in the order ``--help`` lists them).
COMMAND_MODULES = ("icr_jax.cli._compute", "icr_jax.cli._sweep")


def default_commands() -> tuple:
    """The subcommands of ``icr-jax``: the ``COMMANDS`` of every module of COMMAND_MODULES."""
    return tuple(cmd for mod in COMMAND_MODULES for cmd in importlib.import_module(mod).COMMANDS)


# ----------------------------------------------------------------------------- value types

def number_type(kind: str, lo: Optional[float] = None, hi: Optional[float] = None, lo_open: bool = False):
    def parse(text: str):
        try:
            v = int(text) if kind == "int" else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'an integer' if kind == 'int' else 'a number'}, "
                                             f"got {text!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise argparse.ArgumentTypeError(f"must be {'>' if lo_open else '>='} {lo:g}, got {text}")
        if hi is not None and v > hi:
            raise argparse.ArgumentTypeError(f"must be <= {hi:g}, got {text}")
        return v
    parse.__name__ = kind  # argparse names the type in its messages
    return parse


def vertex_id_type(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a vertex id is a whole number, got {text!r}") from None
    return v  # range is checked against the mesh (an ICRError, exit 1)


# ----------------------------------------------------------------------------- option groups

MODEL_HELP = ("a mesh file (.obj, .stl, .ply, .off, .glb, .gltf; corners at one position are welded, "
              "see --normals), or the word 'cup' for the bundled cup of the paper")


def add_model_arguments(p: argparse.ArgumentParser, positional: bool = True) -> None:
    """MODEL and --center."""
    if positional:
        p.add_argument("model", metavar="MODEL", help=MODEL_HELP)
    p.add_argument("--center", choices=("mass", "centroid", "file"), default="mass",
                   help="torque origin: 'mass' = centre of mass of the closed mesh (the paper's choice), "
                        "'centroid' = mean of the vertices, 'file' = the file's own origin (what icrcpp "
                        "uses). Every result records it under conditions.origin (default: %(default)s)")
    p.add_argument("--normals", choices=("auto", "file", "geometry"), default="auto",
                   help="inward vertex normals: 'auto' = the file's where each welded vertex has one "
                        "consistent near-unit normal (renormalised, turned inwards), else the surface's "
                        "angle-weighted ones; 'file' = the file's exactly, strict (icrcpp reproduction); "
                        "'geometry' = always the surface's (default: %(default)s)")


def add_ids_argument(p: argparse.ArgumentParser) -> None:
    """--ids: the numbering in which the --grasp ids are read."""
    p.add_argument("--ids", choices=("object", "file"), default="object",
                   help="numbering of the --grasp ids typed: 'object' = the welded object's ids, the ones "
                        "everything printed and saved uses (and random grasps, sweeps and the PNG legend); "
                        "'file' = positions in the file's vertex list. The same for a clean file. Output is "
                        "always in object ids; where they differ the JSON adds 'file_ids' "
                        "(default: %(default)s)")


def resolution_type(text: str):
    """argparse type of --resolution: a length in mesh units, 'auto' or 'none'."""
    t = text.strip().lower()
    if t in ("auto", "none"):
        return t
    return number_type("float", 0.0, lo_open=True)(text)


def add_resolution_arguments(p: argparse.ArgumentParser) -> None:
    """--resolution, --surface, --crease-angle: the surface the regions are computed on."""
    from icr_jax.mesh._refinement import AUTO_CELLS, CREASE_ANGLE

    g = p.add_argument_group("surface (refinement)")
    g.add_argument("--resolution", type=resolution_type, default=None, metavar="LENGTH|auto|none",
                   help="refine the mesh until every edge is at most LENGTH (mesh units) long; 'auto' = "
                        f"sqrt(surface area / {AUTO_CELLS}) (about {5 * AUTO_CELLS} vertices), where region areas have "
                        "converged (bench/convergence.py); 'none' = the mesh as given. Default: 'auto' for a "
                        "file, 'none' for the bundled cup")
    g.add_argument("--surface", choices=("smooth", "flat"), default="smooth",
                   help="normals of the vertices refining adds: 'smooth' = blended from the original faces' "
                        "corner normals, creases kept sharp; 'flat' = each face's own normal "
                        "(default: %(default)s)")
    g.add_argument("--crease-angle", type=number_type("float", 0.0, 180.0), default=CREASE_ANGLE, metavar="DEG",
                   dest="crease_angle",
                   help="with --surface smooth: an edge whose two faces' normals differ by more than DEG "
                        "degrees stays sharp (default: %(default)s)")


def point_type(text: str):
    """argparse type of one --points entry: X,Y,Z."""
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"a contact point is X,Y,Z (three numbers), got {text!r}")
    return tuple(number_type("float")(t) for t in parts)


def add_contact_arguments(p: argparse.ArgumentParser) -> None:
    """--contact, --mu, --edges, --mu-t, --force, --no-centre-wrench."""
    g = p.add_argument_group("contact model (the same for every finger)")
    g.add_argument("--contact", choices=("frictional", "frictionless", "soft"), default="frictional",
                   help="'frictional': point contact with Coulomb friction; 'frictionless': normal force "
                        "only (needs at least 7 fingers for force closure in 3-D); 'soft': frictional plus "
                        "torsion about the normal (default: %(default)s)")
    g.add_argument("--mu", type=number_type("float", 0.0), default=0.5, metavar="MU",
                   help="friction coefficient, >= 0 (frictional and soft; default: %(default)s)")
    g.add_argument("--edges", type=number_type("int", 3), default=8, metavar="L",
                   help="number of edges L of the linearised friction cone, >= 3 (default: %(default)s)")
    g.add_argument("--mu-t", type=number_type("float", 0.0), default=0.5, metavar="MU_T", dest="mu_t",
                   help="torsional friction coefficient of the soft finger: the two torsion columns carry "
                        "+-MU_T x force about the normal (soft only; default: %(default)s)")
    g.add_argument("--force", type=number_type("float", 0.0, lo_open=True), default=1.0, metavar="F",
                   help="magnitude F of every cone column, > 0 (default: %(default)s)")
    g.add_argument("--no-centre-wrench", dest="centre_wrench", action="store_false",
                   help="drop the centre column (0, 0, F) that precedes the L cone edges (kept by default, "
                        "as in icrcpp)")


def add_tws_arguments(p: argparse.ArgumentParser) -> None:
    """--tws, --radius, --scale."""
    g = p.add_argument_group("task wrench space (in the lambda-scaled wrench space)")
    g.add_argument("--tws", choices=("insphere", "sphere"), default="insphere",
                   help="'insphere': a ball of SCALE x the grasp's own GWS insphere radius (the paper's "
                        "Table I); 'sphere': a ball of absolute radius RADIUS (default: %(default)s)")
    g.add_argument("--radius", type=number_type("float", 0.0), default=1e-3, metavar="RADIUS",
                   help="ball radius for --tws sphere, >= 0 (default: %(default)s, as icrcpp's example)")
    g.add_argument("--scale", type=number_type("float", 0.0, 1.0), default=0.75, metavar="SCALE",
                   help="fraction of the insphere radius for --tws insphere, in [0, 1] (default: %(default)s)")


def add_test_arguments(p: argparse.ArgumentParser) -> None:
    """--test, --explore, --x64."""
    g = p.add_argument_group("algorithm")
    g.add_argument("--test", choices=("primitive", "lp", "roa"), default="primitive",
                   help="inclusion test: 'primitive' = one primitive wrench per search zone (paper Alg. 3); "
                        "'lp' = any convex combination of a vertex's wrenches (Alg. 2, exact: the same "
                        "decisions as an LP solver); 'roa' = Roa and Suarez's single search region per "
                        "finger (default: %(default)s)")
    g.add_argument("--explore", choices=("connected", "all"), default="connected",
                   help="'connected': each region is the connected set of qualifying vertices around its "
                        "seed (the paper's breadth-first growth); 'all': every qualifying vertex of the mesh "
                        "(default: %(default)s)")
    g.add_argument("--x64", action="store_true",
                   help="run JAX in float64 (jax_enable_x64). The regions are the same either way; "
                        "float32 is faster")


def add_picture_arguments(g) -> None:
    """--views, --dpi, --title: how a PNG is drawn (compute --png and render)."""
    g.add_argument("--views", type=parse_views, default="regions", metavar="V1,V2,...",
                   help="camera views for the PNG: 'regions' (one per finger, facing its region) or "
                        "comma-separated names: front, back, side, left, top, bottom, iso (default: %(default)s)")
    g.add_argument("--dpi", type=number_type("int", 20, 1000), default=110,
                   help="PNG resolution in dots per inch; each view is 4 inches wide (default: %(default)s)")
    g.add_argument("--title", default=None, help="PNG title (default: model, contact, TWS, test, ICR points)")


def add_output_arguments(p: argparse.ArgumentParser, json_required: bool = False) -> None:
    """--json, --png, --views, --dpi, --title, --quiet."""
    g = p.add_argument_group("output")
    g.add_argument("--json", metavar="OUT.json", required=json_required,
                   help="write the result as JSON: regions (0-based vertex ids, one list per finger), "
                        "num_points, sizes, status, conditions (every parameter, the origin included) and "
                        "timing_s; parent directories are created")
    g.add_argument("--png", metavar="OUT.png",
                   help="also draw the regions on the mesh into this PNG (needs matplotlib); parent "
                        "directories are created")
    add_picture_arguments(g)
    g.add_argument("-q", "--quiet", action="store_true",
                   help="print nothing on success (errors still go to stderr)")


# ----------------------------------------------------------------------------- readers

def enable_x64_if(args: argparse.Namespace) -> None:
    if getattr(args, "x64", False):
        import jax
        jax.config.update("jax_enable_x64", True)


def is_bundled(name: str) -> bool:
    """Whether MODEL names the bundled cup (the word 'cup', no such file here)."""
    return name == "cup" and not os.path.exists(name)


def load_model(name: str, center: str = "mass", normals: str = "auto", resolution=None,
               surface: str = "smooth", crease_angle: Optional[float] = None):
    """The GraspObject named on the command line ('cup' or a path), refined as asked
    (``resolution``: a length, "auto", "none" or None; as :func:`icr_jax.load_object`)."""
    from icr_jax import data
    from icr_jax.mesh._load import load_object
    from icr_jax.mesh._refinement import CREASE_ANGLE

    c = None if center == "file" else center
    if is_bundled(name):
        name = data.path("cup.obj")
    return load_object(name, center=c, normals=normals, resolution=resolution, surface=surface,
                       crease_angle=CREASE_ANGLE if crease_angle is None else crease_angle)


def contact_from_args(args: argparse.Namespace):
    from icr_jax.grasp._contact import Frictional, Frictionless, SoftFinger

    if args.contact == "frictionless":
        return Frictionless(force=args.force)
    if args.contact == "soft":
        return SoftFinger(mu=args.mu, edges=args.edges, force=args.force, centre_wrench=args.centre_wrench,
                          mu_t=args.mu_t)
    return Frictional(mu=args.mu, edges=args.edges, force=args.force, centre_wrench=args.centre_wrench)


def tws_from_args(args: argparse.Namespace):
    from icr_jax.grasp._tws import InsphereTWS, SphereTWS

    if args.tws == "sphere":
        return SphereTWS(radius=args.radius)
    return InsphereTWS(scale=args.scale)


def parse_views(text: str) -> tuple:
    """argparse type of --views: comma-separated names from icr_jax.plot.VIEWS."""
    from icr_jax.plot._render import VIEWS

    if text.strip() == "regions":
        return "regions"
    views = tuple(v.strip() for v in text.split(",") if v.strip())
    bad = [v for v in views if v not in VIEWS]
    if not views or bad:
        raise argparse.ArgumentTypeError(f"unknown view {bad[0] if bad else text!r}; choose from "
                                         f"{', '.join(VIEWS)}")
    return views


# ----------------------------------------------------------------------------- main

HOST_DEVICE_FLAG = "--xla_force_host_platform_device_count"


def split_host_cpu(n=None) -> bool:
    """Ask XLA for ``n`` CPU devices (default: the CPUs available) before JAX starts its backend.

    On a CPU one device runs a growth kernel on about one core (its loop of small steps is not
    split by XLA's thread pool); compute_icr_batch spreads the finger problems over all local
    devices, so with one device per core every core runs kernels (bench/host_devices.py compares
    the two; the bench scripts call this too).  Returns whether the flag was set: not when
    ``n`` <= 1, when XLA_FLAGS already names a device count, or when JAX's backend has started
    in this process (the flag would be ignored; e.g. ``cli.main`` called from a program that
    used JAX already).
    """
    if n is None:
        try:
            n = len(os.sched_getaffinity(0))
        except AttributeError:  # pragma: no cover - not on Linux
            n = os.cpu_count() or 1
    from icr_jax.engine._xla_flags import backends_started

    flags = os.environ.get("XLA_FLAGS", "")
    if n <= 1 or HOST_DEVICE_FLAG in flags or backends_started():
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {HOST_DEVICE_FLAG}={int(n)}".strip()
    return True


def build_parser(commands: Optional[Sequence[Command]] = None) -> argparse.ArgumentParser:
    """The full parser, one subparser per Command (default: :func:`default_commands`)."""
    from icr_jax import __version__

    p = argparse.ArgumentParser(
        prog=PROG,
        description="Independent contact regions (ICR) for force-closure grasps on triangle meshes "
                    "(Krug et al., IROS 2010), computed with JAX.",
        epilog="Run 'icr-jax COMMAND --help' for a command's options. Exit status: 0 success, 1 error "
               "(one line on stderr), 2 usage error.")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    p.add_argument("--no-compile-cache", action="store_true",
                   help="do not keep compiled kernels in ~/.cache/icr_jax/jax (JAX's persistent "
                        "compilation cache; later runs of the same shapes then start faster)")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    sub.required = True
    for cmd in (default_commands() if commands is None else commands):
        sp = sub.add_parser(cmd.name, help=cmd.help, description=cmd.description or cmd.help)
        cmd.configure(sp)
        sp.set_defaults(_run=cmd.run, _parser=sp)
    return p


def main(argv: Optional[Sequence[str]] = None, commands: Optional[Sequence[Command]] = None) -> int:
    """Entry point of ``icr-jax``; returns the exit status (argparse exits 2 on usage errors).

    ``commands``: the subcommands to offer (default: :func:`default_commands`)."""
    from icr_jax.engine._xla_flags import use_native_loops; use_native_loops()  # noqa: E702 - before JAX starts
    parser = build_parser(commands)
    args = parser.parse_args(argv)
    if not args.no_compile_cache:
        from icr_jax.engine._cache import enable_compilation_cache
        enable_compilation_cache()
    with warnings.catch_warnings():
        warnings.showwarning = _one_line_warning
        return _run(args)


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    """A warning as the command line shows it: ``warning: <message>`` on one line of stderr."""
    print(f"warning: {' '.join(str(message).split())}", file=sys.stderr if file is None else file)


def _run(args) -> int:
    from icr_jax.errors import ICRError

    try:
        return int(args._run(args) or 0)
    except argparse.ArgumentTypeError as exc:  # a value checked after parsing (e.g. --views)
        args._parser.error(str(exc))
    except (ICRError, CLIError, OSError) as exc:
        msg = " ".join(str(exc).split()) or type(exc).__name__
        if isinstance(exc, OSError) and exc.filename and str(exc.filename) not in msg:
            msg += f": {exc.filename}"
        print(f"{PROG}: error: {msg}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:  # pragma: no cover
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

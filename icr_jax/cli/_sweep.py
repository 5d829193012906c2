"""The ``icr-jax sweep`` subcommand (its :data:`COMMANDS`, gathered by :func:`icr_jax.cli.default_commands`).

    icr-jax sweep cup --mu 0.2 0.5 0.8 --edges 6 8 10 --test primitive lp --count 1000 --out DIR
    icr-jax sweep cup ... --workers 2                  (a LocalCluster of 2 worker processes)
    icr-jax sweep cup ... --scheduler tcp://host:8786  (an existing Dask cluster)

Every option that takes several values spans a grid: every combination is one condition
(:func:`icr_jax.sweep.grid`); conditions with the same contact model share their grasps.  Run it
again with the same arguments after an interruption and it resumes where it stopped; with other
arguments into the same folder it refuses (exit status 1).
"""
from __future__ import annotations

import argparse
import sys

from icr_jax.cli._main import (HOST_DEVICE_FLAG, CLIError, Command, add_model_arguments, enable_x64_if, load_model,
                               number_type, split_host_cpu)
from icr_jax.cli._report import say
from icr_jax.engine._method import DEFAULT_BATCH_SIZE

__all__ = []


def _dask_arguments(p: argparse.ArgumentParser) -> None:
    d = p.add_argument_group("Dask (pip install 'icr-jax[cluster]')")
    x = d.add_mutually_exclusive_group()
    x.add_argument("--workers", type=number_type("int", 1), default=None, metavar="N",
                   help="run the chunks on a dask LocalCluster of N single-threaded worker processes")
    x.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the chunks on the Dask cluster of this scheduler (e.g. tcp://host:8786)")
    d.add_argument("--worker-writes", action="store_true", dest="worker_writes",
                   help="the workers write the chunk files into --out themselves (it must be storage "
                        "they share with this process, at the same path)")


def _configure(p: argparse.ArgumentParser) -> None:
    add_model_arguments(p)
    g = p.add_argument_group("sweep")
    g.add_argument("--out", required=True, metavar="DIR",
                   help="output folder: header.json (the arguments), chunk-GG-KKKKKK.json (grasps and "
                        "results of chunk K of contact model G, written atomically), summary.json; "
                        "timing-*.json hold the seconds spent and are not part of the result")
    g.add_argument("--count", type=number_type("int", 1), required=True, metavar="N",
                   help="random force-closure grasps per contact model")
    g.add_argument("--fingers", type=number_type("int", 1), default=4, metavar="K",
                   help="fingers per grasp (default: %(default)s)")
    g.add_argument("--seed", type=number_type("int", 0), default=0, metavar="S",
                   help="the sweep's seed; chunk k of a contact model draws from a seed derived from (S, "
                        "contact model, k) (default: %(default)s)")
    g.add_argument("--chunk-size", type=number_type("int", 1), default=64, metavar="K", dest="chunk_size",
                   help="grasps per chunk file and per task (default: %(default)s)")
    g.add_argument("--batch-size", type=number_type("int", 1), default=DEFAULT_BATCH_SIZE, metavar="B",
                   dest="batch_size",
                   help="grasps per kernel call inside a chunk (speed only; default: %(default)s)")
    g.add_argument("--parallel", type=number_type("int", 1), default=None, metavar="P",
                   help="without Dask: chunks computed at once in this process (speed only; default 2 on "
                        "two or more CPUs, else 1; 1 keeps each chunk's timing file its own)")
    g.add_argument("--host-devices", type=number_type("int", 1), default=None, metavar="N", dest="host_devices",
                   help=f"split the CPU into N JAX devices ({HOST_DEVICE_FLAG}=N) in this process and in the "
                        "--workers it starts; speed only. Default: the CPUs this process may use; 1 turns it off")
    g.add_argument("--progress", choices=("bar", "lines", "none"), default=None,
                   help="a progress bar on stderr, a line per chunk, or nothing (default: bar on a "
                        "terminal, else lines)")
    _dask_arguments(p)
    c = p.add_argument_group("conditions (each option with several values spans the grid)")
    c.add_argument("--contact", nargs="+", choices=("frictional", "frictionless", "soft"), default=["frictional"],
                   help="contact models (default: frictional)")
    c.add_argument("--mu", nargs="+", type=number_type("float", 0.0), default=[0.5], metavar="MU",
                   help="friction coefficients (frictional, soft; default: 0.5)")
    c.add_argument("--edges", nargs="+", type=number_type("int", 3), default=[8], metavar="L",
                   help="friction cone edges (default: 8)")
    c.add_argument("--mu-t", type=number_type("float", 0.0), default=0.5, metavar="MU_T", dest="mu_t",
                   help="torsional friction of the soft finger (default: %(default)s)")
    c.add_argument("--force", type=number_type("float", 0.0, lo_open=True), default=1.0, metavar="F",
                   help="magnitude of every cone column (default: %(default)s)")
    c.add_argument("--no-centre-wrench", dest="centre_wrench", action="store_false",
                   help="drop the centre column (0, 0, F) before the L cone edges")
    c.add_argument("--tws", choices=("insphere", "sphere"), default="insphere",
                   help="'insphere': SCALE x the grasp's insphere radius; 'sphere': radius RADIUS")
    c.add_argument("--scale", nargs="+", type=number_type("float", 0.0, 1.0), default=[0.75], metavar="SCALE",
                   help="insphere TWS: fractions of each grasp's GWS insphere radius (default: 0.75)")
    c.add_argument("--radius", nargs="+", type=number_type("float", 0.0), default=[1e-3], metavar="RADIUS",
                   help="sphere TWS: radii in the scaled wrench space (default: 1e-3)")
    c.add_argument("--test", nargs="+", choices=("primitive", "lp", "roa"), default=["primitive"],
                   help="inclusion tests, run on the same grasps (default: primitive)")
    c.add_argument("--explore", nargs="+", choices=("connected", "all"), default=["connected"],
                   help="region exploration modes (default: connected)")
    c.add_argument("--x64", action="store_true", help="run JAX in float64 (the regions are the same)")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")


def _unique(values):
    out = []
    for v in values:
        if v not in out:
            out.append(v)
    return out


def conditions_from_args(args: argparse.Namespace) -> list:
    """The grid of the command line's lists (contact models: kind x edges x mu)."""
    from icr_jax.grasp._contact import Frictional, Frictionless, SoftFinger
    from icr_jax.sweep._driver import grid
    from icr_jax.grasp._tws import InsphereTWS, SphereTWS

    contacts = []
    for kind in _unique(args.contact):
        if kind == "frictionless":
            contacts.append(Frictionless(force=args.force))
            continue
        for L in _unique(args.edges):
            for mu in _unique(args.mu):
                if kind == "soft":
                    contacts.append(SoftFinger(mu=mu, edges=L, force=args.force, centre_wrench=args.centre_wrench,
                                               mu_t=args.mu_t))
                else:
                    contacts.append(Frictional(mu=mu, edges=L, force=args.force, centre_wrench=args.centre_wrench))
    tws = ([SphereTWS(radius=r) for r in _unique(args.radius)] if args.tws == "sphere"
           else [InsphereTWS(scale=s) for s in _unique(args.scale)])
    return grid(contacts, tws, _unique(args.test), _unique(args.explore))


def _check_mode(args) -> None:
    """Refuse option combinations that do not fit the execution mode (before anything runs)."""
    if args.workers is None and args.scheduler is None:
        if args.worker_writes:
            raise CLIError("--worker-writes needs --workers or --scheduler")
    elif args.parallel is not None:
        raise CLIError("--parallel is for a sweep in this process; with --workers or --scheduler each "
                       "worker computes one chunk at a time")


def _client(args):
    if args.workers is None and args.scheduler is None:
        return None, None
    try:
        from icr_jax.sweep._cluster import local_client, connect
    except ImportError as exc:
        raise CLIError(f"--workers and --scheduler need Dask: pip install 'icr-jax[cluster]' ({exc})") from None
    return (local_client(args.workers) if args.workers is not None else connect(args.scheduler))


def _run(args: argparse.Namespace) -> int:
    _check_mode(args)                   # a refused command changes nothing in the process
    # before anything starts JAX's backend.  The LocalCluster's worker processes (--workers)
    # inherit the flag on purpose: each worker's kernels spread over the cores, which the other
    # workers leave idle while they draw grasps or compile (faster than one device per worker:
    # bench/README.md, "Sweeps on Dask")
    split_host_cpu(args.host_devices)
    from icr_jax.sweep._driver import run_sweep

    enable_x64_if(args)
    conds = conditions_from_args(args)
    obj = load_model(args.model, args.center, args.normals)
    mode = args.progress or ("bar" if sys.stderr.isatty() else "lines")
    progress = print if mode == "lines" and not args.quiet else None
    client, cluster = _client(args)
    try:
        s = run_sweep(obj, args.out, conditions=conds, count=args.count, n_fingers=args.fingers, seed=args.seed,
                      chunk_size=args.chunk_size, dtype="float64" if args.x64 else None, progress=progress,
                      bar=mode == "bar" and not args.quiet, client=client, worker_writes=args.worker_writes,
                      parallel=args.parallel, batch_size=args.batch_size)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    say(args, f"{s['num_grasps']} results ({len(conds)} conditions) in {s['num_chunks']} chunks "
               f"({s['computed_chunks']} computed now, {s['skipped_chunks']} already done)")
    for c in s["conditions"]:
        d = c["condition"]
        pts = c["icr_points"]
        name = f"{d['contact']['kind']} " + " ".join(f"{k} {v}" for k, v in sorted(d["contact"].items())
                                                     if k in ("mu", "mu_t", "edges"))
        name += ", " + " ".join(f"{v}" if k == "kind" else f"{k} {v}" for k, v in d["tws"].items()
                                if k not in ("sha256", "wrench_dim"))
        name += f", {d['test']}, {d['explore']}"
        counts = ", ".join(f"{v} {k}" for k, v in c["status_counts"].items() if v)
        mean = f"; ICR points mean {pts['mean']:.2f}" if c["num_ok"] else ""
        say(args, f"  {name}: {counts}{mean}")
    say(args, f"wrote {args.out}")
    return 0


#: This module's subcommands (see :func:`icr_jax.cli.default_commands`).
COMMANDS = (Command(
    "sweep", "regions of many random grasps over a grid of conditions, written incrementally and resumable",
    _configure, _run,
    description="For every combination of the listed conditions, compute the independent contact regions "
                "of COUNT random force-closure grasps of FINGERS fingers (the same grasps for conditions "
                "with the same contact model), in chunks of --chunk-size grasps each written atomically "
                "into --out. Killed midway and started again with the same arguments, a sweep resumes and "
                "ends with exactly the files of an uninterrupted run, in one process or on Dask workers "
                "(--workers, --scheduler). Example: icr-jax sweep cup --mu 0.2 0.5 0.8 --edges 6 8 10 "
                "--test primitive lp --count 1000 --out out/table1"),)

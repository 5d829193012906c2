"""The ``icr-jax sweep`` subcommand (registered with :func:`icr_jax.cli.register_command`).

    icr-jax sweep cup --out out/sweep --count 1000 --fingers 4 --seed 0 --chunk-size 50

Draws random force-closure grasps (deterministic for the seed), computes their regions in
chunks and writes them incrementally into the --out folder (see :mod:`icr_jax.sweep`).  Run it
again with the same arguments after an interruption and it resumes where it stopped; with other
arguments into the same folder it refuses (exit status 1).
"""
from __future__ import annotations

import argparse

from .cli import (HOST_DEVICE_FLAG, _number, _out, add_contact_arguments, add_model_arguments,
                  add_test_arguments, add_tws_arguments, contact_from_args, enable_x64_if, load_model,
                  register_command, split_host_cpu, tws_from_args)

__all__ = []


def _configure(p: argparse.ArgumentParser) -> None:
    add_model_arguments(p)
    g = p.add_argument_group("sweep")
    g.add_argument("--out", required=True, metavar="DIR",
                   help="output folder: header.json (arguments, conditions, grasps), chunk-NNNNNN.json "
                        "(results, written atomically one chunk at a time), summary.json; timing-*.json "
                        "hold the seconds spent and are not part of the result")
    g.add_argument("--count", type=_number("int", 1), required=True, metavar="N",
                   help="number of random force-closure grasps")
    g.add_argument("--fingers", type=_number("int", 1), default=4, metavar="K",
                   help="fingers per grasp (default: %(default)s)")
    g.add_argument("--seed", type=_number("int", 0), default=0, metavar="S",
                   help="random seed of the grasps (numpy PCG64; default: %(default)s)")
    g.add_argument("--chunk-size", type=_number("int", 1), default=64, metavar="K", dest="chunk_size",
                   help="grasps per chunk file; a resumed sweep recomputes at most the unfinished chunk "
                        "(default: %(default)s)")
    g.add_argument("--batch-size", type=_number("int", 1), default=64, metavar="B", dest="batch_size",
                   help="grasps per kernel call inside a chunk (speed only; default: %(default)s)")
    g.add_argument("--host-devices", type=_number("int", 1), default=None, metavar="N", dest="host_devices",
                   help="split the CPU into N JAX devices so that the kernels run on N cores (XLA_FLAGS="
                        f"{HOST_DEVICE_FLAG}=N); speed only, the results do not change. Default: the CPUs "
                        "this process may use; 1 turns it off. Takes effect in a fresh process (JAX not "
                        "started yet) whose XLA_FLAGS does not already set a device count")
    add_contact_arguments(p)
    add_tws_arguments(p)
    add_test_arguments(p)
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")


def _run(args: argparse.Namespace) -> int:
    split_host_cpu(args.host_devices)   # first: before anything starts JAX's backend
    from .sweep import run_sweep

    enable_x64_if(args)
    contact = contact_from_args(args)
    tws = tws_from_args(args)
    obj = load_model(args.model, args.center)
    say = None if args.quiet else print
    s = run_sweep(obj, args.out, count=args.count, n_fingers=args.fingers, seed=args.seed, contact=contact,
                  tws=tws, test=args.test, explore=args.explore, chunk_size=args.chunk_size,
                  dtype="float64" if args.x64 else None, progress=say, batch_size=args.batch_size)
    c = s["status_counts"]
    pts = s["icr_points"]
    _out(args, f"{s['num_grasps']} grasps in {s['num_chunks']} chunks ({s['computed_chunks']} computed now, "
               f"{s['skipped_chunks']} already done): " + ", ".join(f"{v} {k}" for k, v in c.items() if v))
    if s["num_ok"]:
        _out(args, f"ICR points per grasp: mean {pts['mean']:.1f}, median {pts['median']:.1f}, "
                   f"min {pts['min']}, max {pts['max']}; total {pts['total']}")
    import jax
    _out(args, f"kernels ran on {jax.local_device_count()} {jax.default_backend()} device(s)")
    _out(args, f"wrote {args.out}")
    return 0


register_command(
    "sweep", "regions of many random grasps, written incrementally and resumable", _configure, _run,
    description="Draw COUNT random force-closure grasps of FINGERS fingers (deterministic for --seed), "
                "compute their independent contact regions in chunks of --chunk-size grasps and write "
                "each chunk atomically into --out. Killed midway and started again with the same "
                "arguments, a sweep resumes and ends with exactly the files of an uninterrupted run; "
                "other arguments into the same folder are refused. Example: icr-jax sweep cup --out "
                "out/sweep --count 200 --seed 0 --chunk-size 50")

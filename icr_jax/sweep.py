"""Durable sweeps: many random grasps of one object, written incrementally and resumable.

A sweep draws ``count`` random force-closure grasps (:func:`icr_jax.random_grasps`, deterministic
for the seed), computes them with :func:`icr_jax.compute_icr_batch` in chunks of ``chunk_size``
grasps, and writes into one folder:

* ``header.json``: the sweep's arguments (model fingerprint, contact model, TWS, test, explore,
  dtype, count, fingers, seed, chunk size), the conditions and the drawn grasps.  Written once,
  atomically.  A later run into the same folder with other arguments is refused
  (:class:`~icr_jax.errors.SweepError`); with the same arguments it resumes.
* ``chunk-000000.json``, ``chunk-000001.json``, ...: the results of each chunk of grasps, each
  written to a temporary name in the folder, fsync'ed and renamed into place (``os.replace``), so
  a file either exists whole or not at all.  A resumed sweep skips every chunk file that exists
  and computes only the missing ones.
* ``summary.json``: counts and region sizes over the whole sweep, written at the end.
* ``timing-000000.json``, ..., ``timing-summary.json``: seconds spent (not part of the result).

Everything except the timing files is a function of the arguments alone: no timestamps, no
timings, keys sorted, floats written with Python's shortest round-trip ``repr``, so the same
inputs and seed give byte-identical files, whether the sweep ran in one go or was killed and
resumed any number of times.  :func:`load_sweep` merges the chunks back into arrays.

    >>> import icr_jax as icr
    >>> from icr_jax import data, sweep
    >>> summary = sweep.run_sweep(data.cup(), "out/sweep", count=100, seed=0, chunk_size=25)
    >>> res = sweep.load_sweep("out/sweep")
    >>> res.sizes.shape
    (100, 4)
"""
from __future__ import annotations

import glob
import hashlib
import json
import math
import os
import time
from typing import Callable, NamedTuple, Optional

import numpy as np

from .errors import SweepError
from .mesh import GraspObject
from .result import Status

__all__ = ["run_sweep", "load_sweep", "SweepResult", "sweep_arguments", "FORMAT", "object_fingerprint"]

FORMAT = "icr-jax-sweep/1"
HEADER = "header.json"
SUMMARY = "summary.json"
_STATUS_LABELS = {int(s): s.label for s in Status}
# bytes of drawn hulls a sweep keeps for its chunks (about 2000 cup grasps at L = 8)
HULL_MEMORY = 256 << 20


# ----------------------------------------------------------------------------- files

def _dumps(payload) -> bytes:
    """Canonical JSON bytes: sorted keys, no NaN (written as null), one trailing newline.

    Lists of lists (grasps, result records) go one item per line, compact; the rest is indented.
    """
    def enc(x):
        return json.dumps(x, sort_keys=True, separators=(",", ":"), allow_nan=False, ensure_ascii=True)

    lines = ["{"]
    keys = sorted(payload)
    for i, k in enumerate(keys):
        v = payload[k]
        comma = "," if i < len(keys) - 1 else ""
        if isinstance(v, list) and v and all(isinstance(x, (list, dict)) for x in v):
            items = [f"  {enc(x)}" for x in v]
            lines.append(f" {enc(k)}: [\n" + ",\n".join(items) + f"\n ]{comma}")
        else:
            lines.append(f" {enc(k)}: {enc(v)}{comma}")
    lines.append("}")
    return ("\n".join(lines) + "\n").encode()


def _fsync_dir(path: str) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - e.g. platforms without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def atomic_write(path: str, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically: a temporary file in the same folder, fsync, os.replace."""
    folder = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(folder, f".{os.path.basename(path)}.tmp-{os.getpid()}")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    _fsync_dir(folder)


def _read_json(path: str):
    try:
        with open(path, "rb") as fh:
            return json.loads(fh.read().decode("utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SweepError(f"cannot read {path}: {exc}") from None


def chunk_path(out: str, k: int) -> str:
    return os.path.join(out, f"chunk-{k:06d}.json")


def _num(x) -> Optional[float]:
    x = float(x)
    return x if math.isfinite(x) else None


# ----------------------------------------------------------------------------- arguments

def object_fingerprint(obj: GraspObject) -> str:
    """sha256 of the object's file-frame points, normals, faces and torque origin (hex)."""
    h = hashlib.sha256()
    for a in (obj.file_points(), obj.normals, obj.faces, obj.origin):
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def sweep_arguments(obj: GraspObject, count: int, n_fingers: int, seed: int, contact, tws, test: str,
                    explore: str, chunk_size: int, dtype: str) -> dict:
    """The JSON-ready arguments that define a sweep (what a resumed run must repeat exactly)."""
    return {
        "model": obj.name,
        "object_sha256": object_fingerprint(obj),
        "num_vertices": obj.num_points,
        "origin": obj.origin_kind,
        "count": int(count),
        "fingers": int(n_fingers),
        "seed": int(seed),
        "contact": contact.describe(),
        "tws": tws.describe(),
        "test": test,
        "explore": explore,
        "chunk_size": int(chunk_size),
        "dtype": dtype,
    }


def _check_int(name, v, lo):
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < lo:
        raise SweepError(f"{name} must be an integer >= {lo}, got {v!r}")
    return int(v)


def _differences(old: dict, new: dict, prefix: str = "") -> list:
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k, "<missing>"), new.get(k, "<missing>")
        if isinstance(a, dict) and isinstance(b, dict):
            out += _differences(a, b, prefix + k + ".")
        elif a != b:
            out.append(f"{prefix}{k}: {a!r} there, {b!r} now")
    return out


# ----------------------------------------------------------------------------- chunks

def _chunk_payload(k: int, start: int, batch) -> dict:
    records = []
    for i in range(len(batch.status)):
        records.append({
            "index": start + i,
            "grasp": [int(x) for x in batch.grasps[i]],
            "status": _STATUS_LABELS.get(int(batch.status[i]), str(int(batch.status[i]))),
            "message": batch.messages[i],
            "regions": [[int(v) for v in np.flatnonzero(m)] for m in batch.masks[i]],
            "sizes": [int(x) for x in batch.sizes[i]],
            "insphere_radius": _num(batch.insphere_radius[i]),
            "tws_radius": _num(batch.tws_radius[i]),
            "qhull_options": batch.qhull_options[i],
            "host_decisions": int(batch.host_decisions[i]),
            "lp_solves": int(batch.lp_solves[i]),
        })
    return {"format": FORMAT, "chunk": k, "start": start, "count": len(records), "results": records}


def _chunk_ok(path: str, k: int, start: int, grasps: np.ndarray) -> bool:
    """A chunk file is complete and belongs to this sweep (same index, same grasps)."""
    try:
        with open(path, "rb") as fh:
            p = json.loads(fh.read().decode("utf-8"))
        res = p["results"]
        return (p.get("format") == FORMAT and p.get("chunk") == k and p.get("start") == start
                and len(res) == len(grasps)
                and all(r["grasp"] == [int(x) for x in g] for r, g in zip(res, grasps)))
    except (OSError, ValueError, KeyError, TypeError):
        return False


def _summary(results: list, n_chunks: int) -> dict:
    counts = {s.label: 0 for s in Status}
    pts = []
    sizes = []
    for r in results:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
        if r["status"] == Status.OK.label:
            pts.append(sum(r["sizes"]))
            sizes.extend(r["sizes"])
    ok = len(pts)
    return {
        "format": FORMAT,
        "num_grasps": len(results),
        "num_chunks": n_chunks,
        "status_counts": counts,
        "num_ok": ok,
        "icr_points": {"total": int(sum(pts)), "mean": _num(np.mean(pts)) if ok else None,
                       "median": _num(np.median(pts)) if ok else None,
                       "min": int(min(pts)) if ok else None, "max": int(max(pts)) if ok else None},
        "region_size": {"mean": _num(np.mean(sizes)) if sizes else None,
                        "min": int(min(sizes)) if sizes else None, "max": int(max(sizes)) if sizes else None},
    }


# ----------------------------------------------------------------------------- the sweep

def run_sweep(obj: GraspObject, out, count: int, n_fingers: int = 4, seed: int = 0, contact=None, tws=None,
              test: str = "primitive", explore: str = "connected", chunk_size: int = 64, dtype=None,
              progress: Optional[Callable[[str], None]] = None, **batch_kwargs) -> dict:
    """Run (or resume) a sweep into the folder ``out``; returns the summary.

    Args:
      obj: the object.  count, n_fingers, seed: as :func:`icr_jax.random_grasps`.
      contact, tws, test, explore, dtype: as :func:`icr_jax.compute_icr_batch` (defaults alike).
      chunk_size: grasps per chunk file (and per ``compute_icr_batch`` call).
      progress: called with one line per chunk (e.g. ``print``).
      batch_kwargs: further keywords for ``compute_icr_batch`` (``threads``, ``lanes``, ...); they
        change speed, not results, and are not part of the sweep's identity.
    Raises:
      SweepError: ``out`` holds a sweep with other arguments, or files it cannot read.
      ICRError: bad arguments (contact model, TWS, options), or too few force-closure grasps.
    """
    from .batch import compute_icr_batch, random_grasps
    from .icr import check_options, default_contact, default_tws, float_dtype

    if not isinstance(obj, GraspObject):
        raise SweepError(f"a sweep needs a GraspObject (icr.load_object), got {type(obj).__name__}")
    contact = default_contact() if contact is None else contact
    tws = default_tws() if tws is None else tws
    check_options(contact, tws, test, explore, "auto", obj)
    for k in ("hulls", "prepared"):
        if k in batch_kwargs:
            raise SweepError(f"run_sweep draws its own grasps and computes their hulls; {k}= cannot be given")
    count = _check_int("count", count, 1)
    n_fingers = _check_int("fingers", n_fingers, 1)
    seed = _check_int("seed", seed, 0)
    chunk_size = _check_int("chunk_size", chunk_size, 1)
    dt = float_dtype(dtype).name
    args = sweep_arguments(obj, count, n_fingers, seed, contact, tws, test, explore, chunk_size, dt)
    say = progress or (lambda line: None)

    out = os.fspath(out)
    if os.path.exists(out) and not os.path.isdir(out):
        raise SweepError(f"--out {out} exists and is not a folder")
    os.makedirs(out, exist_ok=True)
    for tmp in glob.glob(os.path.join(out, ".*.tmp-*")):  # left by a killed run
        try:
            os.remove(tmp)
        except OSError:  # pragma: no cover
            pass

    hpath = os.path.join(out, HEADER)
    if os.path.exists(hpath):
        header = _read_json(hpath)
        if not isinstance(header, dict) or header.get("format") != FORMAT:
            raise SweepError(f"{hpath} is not an icr-jax sweep header (format {FORMAT})")
        diff = _differences(header.get("arguments", {}), args)
        if diff:
            raise SweepError(f"{out} holds a sweep with other arguments; use another --out or the same "
                             f"arguments to resume. Differences: " + "; ".join(diff))
        grasps = np.asarray(header["grasps"], dtype=np.int64).reshape(count, n_fingers)
        hulls = [None] * count
        say(f"resuming the sweep in {out}")
    else:
        t0 = time.perf_counter()
        # the hulls Qhull made while drawing are handed to the chunks' batches, so each grasp's
        # hull is computed once (as much time again as all the rest of the batch); kept within
        # HULL_MEMORY, the remaining chunks (and a resumed sweep) compute theirs again
        grasps, hulls = random_grasps(obj, contact, n_fingers=n_fingers, count=count, seed=seed,
                                      return_hulls=True, hull_memory=HULL_MEMORY)
        from .icr import conditions
        header = {"format": FORMAT, "arguments": args,
                  "conditions": conditions(obj, contact, tws, test, explore, dt),
                  "grasps": [[int(x) for x in g] for g in grasps]}
        atomic_write(hpath, _dumps(header))
        _write_timing(out, "draw", {"random_grasps": time.perf_counter() - t0})

    n_chunks = -(-count // chunk_size)
    done = skipped = 0
    t_all = time.perf_counter()
    for k in range(n_chunks):
        start = k * chunk_size
        rows = grasps[start:start + chunk_size]
        path = chunk_path(out, k)
        if os.path.exists(path) and _chunk_ok(path, k, start, rows):
            skipped += 1
            continue
        t0 = time.perf_counter()
        batch = compute_icr_batch(obj, rows, contact=contact, tws=tws, test=test, explore=explore,
                                  dtype=dt, hulls=hulls[start:start + chunk_size], **batch_kwargs)
        atomic_write(path, _dumps(_chunk_payload(k, start, batch)))
        hulls[start:start + chunk_size] = [None] * len(rows)   # done with them: free the memory
        secs = time.perf_counter() - t0
        _write_timing(out, f"{k:06d}", {"chunk": k, "seconds": secs,
                                         **{k2: float(v) for k2, v in batch.timing_s.items()}})
        done += 1
        ok = int(np.sum(batch.status == Status.OK))
        say(f"chunk {k + 1}/{n_chunks}: grasps {start}..{start + len(rows) - 1}, {ok} ok, "
            f"{int(batch.sizes.sum())} ICR points, {secs:.2f} s")
    res = load_sweep(out)
    summary = _summary(res.records, n_chunks)
    atomic_write(os.path.join(out, SUMMARY), _dumps(summary))
    _write_timing(out, "summary", {"computed_chunks": done, "skipped_chunks": skipped,
                                   "seconds": time.perf_counter() - t_all})
    summary = dict(summary, computed_chunks=done, skipped_chunks=skipped)
    return summary


def _write_timing(out: str, tag: str, payload: dict) -> None:
    try:
        atomic_write(os.path.join(out, f"timing-{tag}.json"), _dumps(payload))
    except (OSError, ValueError):  # timings are informative only
        pass


# ----------------------------------------------------------------------------- reading

class SweepResult(NamedTuple):
    """The merged results of a sweep folder (B grasps of N fingers).

    Attributes:
      header: the header (arguments, conditions, grasps).
      index: (B,) grasp indices present (all of 0..count-1 unless ``partial``).
      grasps: (B, N) int64.  status: (B,) int8 :class:`Status` codes.  sizes: (B, N) int64.
      insphere_radius, tws_radius: (B,) float (nan where none).
      messages, qhull_options: lists of B strings.  host_decisions, lp_solves: (B,) int64.
      records: the raw per-grasp records, in index order.
      missing_chunks: chunk numbers without a file (empty for a complete sweep).
    """

    header: dict
    index: np.ndarray
    grasps: np.ndarray
    status: np.ndarray
    sizes: np.ndarray
    insphere_radius: np.ndarray
    tws_radius: np.ndarray
    messages: list
    qhull_options: list
    host_decisions: np.ndarray
    lp_solves: np.ndarray
    records: list
    missing_chunks: list

    @property
    def complete(self) -> bool:
        return not self.missing_chunks

    @property
    def regions(self) -> list:
        """B tuples of N sorted int64 arrays of vertex ids."""
        return [tuple(np.asarray(r, dtype=np.int64) for r in rec["regions"]) for rec in self.records]

    def masks(self) -> np.ndarray:
        """(B, N, S) bool region masks (memory B x N x S: mind big meshes)."""
        S = int(self.header["arguments"]["num_vertices"])
        m = np.zeros(self.grasps.shape + (S,), bool)
        for b, rec in enumerate(self.records):
            for n, r in enumerate(rec["regions"]):
                m[b, n, r] = True
        return m


def load_sweep(out, partial: bool = False) -> SweepResult:
    """Merge a sweep folder's chunk files.

    Args:
      out: the folder.
      partial: accept a sweep with missing chunks (only the finished grasps are returned).
    Raises:
      SweepError: no header, unreadable or inconsistent files, or missing chunks (unless ``partial``).
    """
    out = os.fspath(out)
    hpath = os.path.join(out, HEADER)
    if not os.path.isfile(hpath):
        raise SweepError(f"{out} holds no sweep (no {HEADER})")
    header = _read_json(hpath)
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise SweepError(f"{hpath} is not an icr-jax sweep header (format {FORMAT})")
    a = header["arguments"]
    count, K, N = int(a["count"]), int(a["chunk_size"]), int(a["fingers"])
    grasps_all = np.asarray(header["grasps"], dtype=np.int64).reshape(count, N)
    records, missing = [], []
    for k in range(-(-count // K)):
        path = chunk_path(out, k)
        if not os.path.exists(path):
            missing.append(k)
            continue
        p = _read_json(path)
        start = k * K
        want = grasps_all[start:start + K]
        try:
            res = p["results"]
            good = (p.get("chunk") == k and p.get("start") == start and len(res) == len(want)
                    and all(r["grasp"] == [int(x) for x in g] for r, g in zip(res, want)))
        except (KeyError, TypeError):
            good = False
        if not good:
            raise SweepError(f"{path} does not belong to the sweep in {hpath} (chunk {k}, grasps {start}..)")
        records.extend(res)
    if missing and not partial:
        raise SweepError(f"the sweep in {out} is incomplete: {len(missing)} of {-(-count // K)} chunks missing "
                         f"(first: {chunk_path(out, missing[0])}); run it again with the same arguments to finish")
    codes = {s.label: int(s) for s in Status}
    nan = float("nan")
    return SweepResult(
        header=header,
        index=np.array([r["index"] for r in records], dtype=np.int64),
        grasps=np.array([r["grasp"] for r in records], dtype=np.int64).reshape(-1, N),
        status=np.array([codes.get(r["status"], -1) for r in records], dtype=np.int8),
        sizes=np.array([r["sizes"] for r in records], dtype=np.int64).reshape(-1, N),
        insphere_radius=np.array([nan if r["insphere_radius"] is None else r["insphere_radius"] for r in records]),
        tws_radius=np.array([nan if r["tws_radius"] is None else r["tws_radius"] for r in records]),
        messages=[r["message"] for r in records],
        qhull_options=[r["qhull_options"] for r in records],
        host_decisions=np.array([r["host_decisions"] for r in records], dtype=np.int64),
        lp_solves=np.array([r["lp_solves"] for r in records], dtype=np.int64),
        records=records,
        missing_chunks=missing,
    )


"""The files of a sweep folder (icr_jax.sweep): canonical JSON, atomic writes, reading back.

Each result file is canonical JSON (keys sorted, no NaN, Python's shortest round-trip floats,
lists of records one per line), so equal contents are equal bytes.
"""
from __future__ import annotations

import contextlib
import glob
import hashlib
import json
import math
import os
import time
import uuid
from typing import NamedTuple, Optional

import numpy as np

from icr_jax.errors import InvalidOptionError, SweepError
from icr_jax.mesh._object import GraspObject
from icr_jax.result import Status

FORMAT = "icr-jax-sweep/2"
OLD_FORMATS = ("icr-jax-sweep/1",)
HEADER = "header.json"
SUMMARY = "summary.json"


def canonical_json(payload, pretty: bool = False) -> str:
    """Sorted keys, no NaN, ASCII.  ``pretty``: a dict of one key per line, its lists of lists or
    dicts one item per line (compact), and one trailing newline."""
    def enc(x):
        return json.dumps(x, sort_keys=True, separators=(",", ":"), allow_nan=False, ensure_ascii=True)

    if not pretty:
        return enc(payload)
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
    return "\n".join(lines) + "\n"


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
    # a name of its own (exclusive create, the umask's permissions): two processes, workers on
    # other hosts or in containers with the same pid, may write one chunk at once on a retry
    tmp = os.path.join(folder, f".{os.path.basename(path)}.tmp-{os.getpid()}-{uuid.uuid4().hex[:12]}")
    try:
        with open(tmp, "xb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise
    _fsync_dir(folder)


def write_timing(out: str, tag: str, payload: dict) -> None:
    try:
        atomic_write(os.path.join(out, f"timing-{tag}.json"), canonical_json(payload, pretty=True).encode())
    except (OSError, ValueError):  # timings are informative only
        pass


def read_json(path: str):
    try:
        with open(path, "rb") as fh:
            return json.loads(fh.read().decode("utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SweepError(f"cannot read {path}: {exc}") from None


def sweep_id(arguments: dict) -> str:
    """sha256 of a sweep's canonical arguments (hex): every chunk file names its sweep by it."""
    return hashlib.sha256(canonical_json(arguments).encode()).hexdigest()


def chunk_name(g: int, k: int) -> str:
    return f"chunk-{g:02d}-{k:06d}.json"


def folder_path(out) -> str:
    """``out`` as a path string (InvalidOptionError for what is not a path)."""
    try:
        return os.fspath(out)
    except TypeError:
        raise InvalidOptionError(f"a sweep folder must be a path (str or os.PathLike), got {type(out).__name__}") from None


def object_fingerprint(obj: GraspObject) -> str:
    """sha256 of the object's file-frame points, normals, faces and torque origin (hex)."""
    h = hashlib.sha256()
    for a in (obj.file_points(), obj.normals, obj.faces, obj.origin):
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def differences(old: dict, new: dict, prefix: str = "") -> list:
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k, "<missing>"), new.get(k, "<missing>")
        if isinstance(a, dict) and isinstance(b, dict):
            out += differences(a, b, prefix + k + ".")
        elif a != b:
            out.append(f"{prefix}{k}: {a!r} there, {b!r} now")
    return out


# the arguments a header must hold for its chunk files to be read (sweep_arguments writes them all)
HEADER_KEYS = ("count", "chunk_size", "fingers", "num_vertices", "conditions", "groups")


def read_header(out: str) -> dict:
    """The header of the sweep folder ``out`` (a dict with its ``arguments``).

    Raises:
      SweepError: no header, an older format (which this version cannot read or resume), another
        format, or arguments that lack what the chunk files are read with.
    """
    hpath = os.path.join(out, HEADER)
    if not os.path.isfile(hpath):
        raise SweepError(f"{out} holds no sweep (no {HEADER})")
    header = read_json(hpath)
    fmt = header.get("format") if isinstance(header, dict) else None
    if fmt in OLD_FORMATS:
        raise SweepError(f"{out} holds a sweep of the older format {fmt} (grasps drawn up front into the "
                         f"header), which this version cannot read or resume; load it with an older icr_jax "
                         f"or start the sweep in a new folder")
    if fmt != FORMAT:
        raise SweepError(f"{hpath} is not an icr-jax sweep header of format {FORMAT} (it says {fmt!r})")
    a = header.get("arguments")
    lacking = [k for k in HEADER_KEYS if k not in a] if isinstance(a, dict) else list(HEADER_KEYS)
    if lacking:
        raise SweepError(f"{hpath} is damaged: its arguments lack {', '.join(lacking)}")
    counts_ok = all(type(a[k]) is int and a[k] >= 1 for k in ("count", "chunk_size", "fingers", "num_vertices"))
    conds, groups = a["conditions"], a["groups"]
    # the groups partition the conditions: each condition in exactly one group
    groups_ok = isinstance(conds, list) and isinstance(groups, list) and all(
        isinstance(m, list) and _ids_ok(m, len(conds)) for m in groups) and \
        sorted(i for m in groups for i in m) == list(range(len(conds)))
    if not (counts_ok and groups_ok):
        raise SweepError(f"{hpath} is damaged: its counts are not integers >= 1, or its groups do not "
                         f"name its conditions")
    return header


def open_folder(out: str, args: dict, say) -> None:
    """Create ``out`` with its header, or check that its header holds these arguments.

    Nothing in a folder that is refused is touched; the temporary files of a killed run are
    removed only once the folder is this sweep's."""
    if os.path.exists(out) and not os.path.isdir(out):
        raise SweepError(f"--out {out} exists and is not a folder")
    os.makedirs(out, exist_ok=True)
    hpath = os.path.join(out, HEADER)
    resuming = os.path.exists(hpath)
    if resuming:
        diff = differences(read_header(out)["arguments"], args)
        if diff:
            raise SweepError(f"{out} holds a sweep with other arguments; use another --out or the same "
                             f"arguments to resume. Differences: " + "; ".join(diff))
        say(f"resuming the sweep in {out}")
    else:
        # chunk files without a header belong to no known sweep: adopting them would mix sweeps
        strays = sorted(glob.glob(os.path.join(out, "chunk-*.json")))
        if strays:
            raise SweepError(f"{out} holds chunk files ({os.path.basename(strays[0])}, ...) but no {HEADER}: "
                             f"use an empty folder, or the folder of the sweep they came from")
    for tmp in glob.glob(os.path.join(out, ".*.tmp-*")):  # left by a killed run
        try:
            os.remove(tmp)
        except OSError:  # pragma: no cover
            pass
    if not resuming:
        atomic_write(hpath, canonical_json({"format": FORMAT, "arguments": args}, pretty=True).encode())


def _is_num(x) -> bool:
    return x is None or (isinstance(x, (int, float)) and not isinstance(x, bool))


RECORD_KEYS = ("condition", "index", "status", "message", "regions", "sizes", "insphere_radius",
               "tws_radius", "qhull_options")
_LABELS = frozenset(s.label for s in Status)


def _ids_ok(ids, S: int) -> bool:
    """Whether ``ids`` is a list of JSON integers (Python ints, not bools) in 0..S-1."""
    return isinstance(ids, list) and all(type(v) is int for v in ids) and (not ids or (min(ids) >= 0 and max(ids) < S))


def _record_problem(r, N: int, S: int) -> Optional[str]:
    """Why ``r`` is not a well-formed result record of N fingers on S vertices; None if it is."""
    if not isinstance(r, dict):
        return "a record is not an object"
    lacking = [k for k in RECORD_KEYS if k not in r]
    if lacking:
        return f"a record lacks {', '.join(lacking)}"
    if not (isinstance(r["status"], str) and r["status"] in _LABELS):
        return f"a record has the unknown status {r['status']!r}"
    regions, sizes = r["regions"], r["sizes"]
    if not (isinstance(regions, list) and len(regions) == N and isinstance(sizes, list) and len(sizes) == N):
        return f"a record lacks its {N} regions or sizes"
    if not all(_ids_ok(reg, S) and type(n) is int and n == len(reg) for reg, n in zip(regions, sizes)):
        return "a record's regions and sizes do not agree or name no vertex"
    if not (isinstance(r["message"], str) and _is_num(r["insphere_radius"]) and _is_num(r["tws_radius"])
            and isinstance(r["qhull_options"], str)):
        return "a record's message, radii or Qhull options are not a string and numbers"
    return None


def _chunk_problem(p, args: dict, sid: str, g: int, k: int) -> Optional[str]:
    """Why the payload ``p`` is not chunk k of group g of the sweep ``sid``; None if it is.

    Every field that ``load_sweep`` reads is checked, so a damaged chunk is recomputed on
    resume (or named by load_sweep) instead of failing later."""
    K, count = args["chunk_size"], args["count"]
    N, S = args["fingers"], args["num_vertices"]
    start, n = k * K, min(K, count - k * K)
    if not isinstance(p, dict):
        return "it is not a JSON object"
    if (p.get("format"), p.get("sweep"), p.get("group"), p.get("chunk"), p.get("start"), p.get("count")) \
            != (FORMAT, sid, g, k, start, n):
        return "its format, sweep, group, chunk or range differ"
    grasps, results = p.get("grasps"), p.get("results")
    if not (isinstance(grasps, list) and len(grasps) == n and isinstance(results, list)):
        return "its grasps or records are not those of the chunk"
    if not all(_ids_ok(row, S) and len(row) == N for row in grasps):
        return f"a grasp is not {N} vertex ids"
    for r in results:
        why = _record_problem(r, N, S)
        if why:
            return why
    want = sorted((ci, start + i) for ci in args["groups"][g] for i in range(n))
    try:
        if sorted((r["condition"], r["index"]) for r in results) != want:
            return "its grasps or records are not those of the chunk"
    except (KeyError, TypeError):
        return "its grasps or records are not those of the chunk"
    return None


def check_chunk(out: str, args: dict, sid: str, g: int, k: int) -> bool:
    """Chunk k of group g has a complete file of this sweep."""
    path = os.path.join(out, chunk_name(g, k))
    if not os.path.exists(path):
        return False
    try:
        p = read_json(path)
    except SweepError:
        return False
    return _chunk_problem(p, args, sid, g, k) is None


def chunk_arrived(check, out: str, g: int, k: int, wait_s: float = 10.0) -> bool:
    """``check(g, k)``, retried for ``wait_s`` seconds after a miss, the folder listed between
    tries: a network file system's client may serve a name it saw missing from its cache until
    it reads the folder again."""
    deadline = time.monotonic() + wait_s
    while not check(g, k):
        if time.monotonic() > deadline:
            return False
        os.listdir(out)
        time.sleep(0.2)
    return True


# ----------------------------------------------------------------------------- reading

class SweepResult(NamedTuple):
    """The results of one condition of a sweep folder (B grasps of N fingers).

    Attributes:
      condition: the condition's description (contact, tws, test, explore).
      index: (B,) grasp indices present (all of 0..count-1 unless partial).
      grasps: (B, N) int64.  status: (B,) int8 :class:`Status` codes.  sizes: (B, N) int64.
      insphere_radius, tws_radius: (B,) float (nan where none).
      messages, qhull_options: lists of B strings.  (The host re-decisions and LP solves, which
      depend on the kernel shapes a process used, are in the chunks' timing files.)
      records: the raw per-grasp records, in index order.  num_vertices: S.
    """

    condition: dict
    index: np.ndarray
    grasps: np.ndarray
    status: np.ndarray
    sizes: np.ndarray
    insphere_radius: np.ndarray
    tws_radius: np.ndarray
    messages: list
    qhull_options: list
    records: list
    num_vertices: int

    @property
    def regions(self) -> list:
        """B tuples of N sorted int64 arrays of vertex ids."""
        return [tuple(np.asarray(r, dtype=np.int64) for r in rec["regions"]) for rec in self.records]

    def masks(self) -> np.ndarray:
        """(B, N, S) bool region masks (memory B x N x S: mind big meshes)."""
        m = np.zeros(self.grasps.shape + (self.num_vertices,), bool)
        for b, rec in enumerate(self.records):
            for n, r in enumerate(rec["regions"]):
                m[b, n, r] = True
        return m


class SweepResults(NamedTuple):
    """A sweep folder read back: the header and one :class:`SweepResult` per condition."""

    header: dict
    results: list
    missing_chunks: list

    @property
    def complete(self) -> bool:
        return not self.missing_chunks

    @property
    def conditions(self) -> list:
        return self.header["arguments"]["conditions"]

    def __getitem__(self, i) -> SweepResult:
        return self.results[i]

    def __len__(self) -> int:
        return len(self.results)

    def select(self, **match) -> list:
        """The results whose condition matches every keyword: ``test``, ``explore``, or a field of
        the contact or TWS description (``mu=0.5, edges=8``; ``contact_kind=``, ``tws_kind=``).
        A condition without a field (``mu`` of a frictionless contact) does not match it; a
        keyword that no condition has is an InvalidOptionError (a misspelt field matches nothing)."""
        def fields(c) -> dict:
            return {**c["contact"], **c["tws"], "test": c["test"], "explore": c["explore"],
                    "contact_kind": c["contact"]["kind"], "tws_kind": c["tws"]["kind"]}

        rows = [(r, fields(r.condition)) for r in self.results]
        known = {k for _, f in rows for k in f} - {"kind"}
        if "kind" in match:
            raise InvalidOptionError("select takes contact_kind= or tws_kind=, not kind=")
        unknown = sorted(set(match) - known)
        if unknown:
            raise InvalidOptionError(f"no condition of this sweep has {', '.join(unknown)}; its fields: "
                                     f"{', '.join(sorted(known))}")
        return [r for r, f in rows if all(k in f and f[k] == v for k, v in match.items())]


def _result_of(cond: dict, records: list, grasps: dict, N: int, S: int) -> SweepResult:
    codes = {s.label: int(s) for s in Status}
    nan = float("nan")
    idx = [r["index"] for r in records]
    return SweepResult(
        condition=cond, index=np.array(idx, dtype=np.int64),
        grasps=np.array([grasps[i] for i in idx], dtype=np.int64).reshape(-1, N),
        status=np.array([codes.get(r["status"], -1) for r in records], dtype=np.int8),
        sizes=np.array([r["sizes"] for r in records], dtype=np.int64).reshape(-1, N),
        insphere_radius=np.array([nan if r["insphere_radius"] is None else r["insphere_radius"] for r in records]),
        tws_radius=np.array([nan if r["tws_radius"] is None else r["tws_radius"] for r in records]),
        messages=[r["message"] for r in records], qhull_options=[r["qhull_options"] for r in records],
        records=records, num_vertices=S)


def load_sweep(out, partial: bool = False) -> SweepResults:
    """Read a sweep folder's chunk files back, per condition.

    Args:
      out: the folder.
      partial: accept a sweep with missing chunks (only the finished grasps are returned).
    Raises:
      SweepError: no header, an older format, unreadable or inconsistent files, or missing chunks
        (unless ``partial``).
    """
    out = folder_path(out)
    header = read_header(out)
    hpath = os.path.join(out, HEADER)
    a = header["arguments"]
    sid, N, S = sweep_id(a), int(a["fingers"]), int(a["num_vertices"])
    n_chunks = -(-int(a["count"]) // int(a["chunk_size"]))
    per_cond = {ci: [] for ci in range(len(a["conditions"]))}
    grasps = [dict() for _ in a["groups"]]
    missing = []
    for g, members in enumerate(a["groups"]):
        for k in range(n_chunks):
            path = os.path.join(out, chunk_name(g, k))
            if not os.path.exists(path):
                missing.append((g, k))
                continue
            p = read_json(path)
            why = _chunk_problem(p, a, sid, g, k)
            if why:
                raise SweepError(f"{path} does not belong to the sweep in {hpath} (group {g}, chunk {k}): {why}")
            for i, row in enumerate(p["grasps"]):
                grasps[g][p["start"] + i] = row
            for r in p["results"]:
                per_cond[r["condition"]].append(r)
    if missing and not partial:
        g, k = missing[0]
        raise SweepError(f"the sweep in {out} is incomplete: {len(missing)} of {n_chunks * len(a['groups'])} "
                         f"chunks missing (first: {os.path.join(out, chunk_name(g, k))}); run it again with the "
                         f"same arguments to finish")
    group_of = {ci: g for g, members in enumerate(a["groups"]) for ci in members}
    results = [_result_of(c, sorted(per_cond[ci], key=lambda r: r["index"]), grasps[group_of[ci]], N, S)
               for ci, c in enumerate(a["conditions"])]
    return SweepResults(header=header, results=results, missing_chunks=missing)


def _num(x) -> Optional[float]:
    x = float(x)
    return x if math.isfinite(x) else None


def summary_of(res: SweepResults, n_chunks: int) -> dict:
    """Counts and region sizes per condition (JSON-ready)."""
    per = []
    for r in res.results:
        counts = {s.label: 0 for s in Status}
        for rec in r.records:
            counts[rec["status"]] = counts.get(rec["status"], 0) + 1
        ok = r.status == int(Status.OK)
        pts = r.sizes[ok].sum(axis=1)
        sizes = r.sizes[ok].ravel()
        per.append({
            "condition": r.condition, "num_grasps": len(r.records), "status_counts": counts, "num_ok": int(ok.sum()),
            "icr_points": {"total": int(pts.sum()), "mean": _num(pts.mean()) if pts.size else None,
                           "median": _num(np.median(pts)) if pts.size else None,
                           "min": int(pts.min()) if pts.size else None, "max": int(pts.max()) if pts.size else None},
            "region_size": {"mean": _num(sizes.mean()) if sizes.size else None,
                            "min": int(sizes.min()) if sizes.size else None,
                            "max": int(sizes.max()) if sizes.size else None}})
    return {"format": FORMAT, "num_chunks": n_chunks * len(res.header["arguments"]["groups"]),
            "num_grasps": sum(p["num_grasps"] for p in per), "conditions": per}

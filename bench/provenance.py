"""Which code and which machine a benchmark measured (shared by the bench scripts)."""
from __future__ import annotations

import os
import platform

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def library_state():
    """Which icr_jax code was measured: git HEAD, whether icr_jax/ had uncommitted edits, a hash of its sources."""
    import hashlib
    import subprocess as sp
    root = os.path.join(HERE, "..")
    h = hashlib.sha256()
    for fn in sorted(os.listdir(os.path.join(root, "icr_jax"))):
        if fn.endswith(".py"):
            with open(os.path.join(root, "icr_jax", fn), "rb") as fh:
                h.update(fn.encode() + fh.read())
    try:
        head = sp.run(["git", "-C", root, "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
        dirty = bool(sp.run(["git", "-C", root, "status", "--porcelain", "--", "icr_jax"], capture_output=True,
                            text=True).stdout.strip())
    except OSError:
        head, dirty = "", None
    return {"git_head": head, "icr_jax_uncommitted_edits": dirty, "icr_jax_sources_sha256": h.hexdigest()[:16]}


def machine_info():
    import jax
    info = {"platform": platform.platform(), "python": platform.python_version(),
            "cpu_count": os.cpu_count(), "cpus_available": len(os.sched_getaffinity(0)),
            "processor": platform.processor() or "", "jax": jax.__version__,
            "jax_backend": jax.default_backend(), "jax_devices": [str(d) for d in jax.devices()],
            "numpy": np.__version__,
            # the persistent compilation cache in use (host_devices.compile_cache), if any
            "compile_cache": jax.config.jax_compilation_cache_dir}
    try:
        import scipy
        info["scipy"] = scipy.__version__
        with open("/proc/cpuinfo") as fh:
            names = [l.split(":", 1)[1].strip() for l in fh if l.startswith("model name")]
        if names:
            info["cpu_model"] = names[0]
    except Exception:
        pass
    return info

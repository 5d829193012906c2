"""bench/device.py, the prepared accelerator check, runs on the CPU with a tiny batch: the
functional core's regions equal compute_icr_batch's, and the result file has its figures."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_device_bench_runs_on_the_cpu(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    p = subprocess.run([sys.executable, str(REPO / "bench" / "device.py"), "--sizes", "4", "--out", str(tmp_path)],
                       capture_output=True, text=True, env=env, cwd=REPO, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    out = json.loads((tmp_path / "device.json").read_text())
    assert out["platform"] == "cpu" and [r["B"] for r in out["rows"]] == [4]
    row = out["rows"][0]
    assert row["core_equals_batch"] is True and row["equals_cpu_first_64"] is None
    assert row["core_device_grasps_per_s"] > 0 and row["batch_grasps_per_s"] > 0
    assert "regions checked: True" in p.stdout

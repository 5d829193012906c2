"""compute_icr_batch spread over two (forced) CPU devices (jit of shard_map) gives the regions of one device."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from conftest import model_path

SCRIPT = textwrap.dedent("""
    import sys, numpy as np, jax
    import icr_jax as icr
    assert jax.local_device_count() == 2, jax.devices()
    obj = icr.load_object(sys.argv[1], center=None)
    c = icr.Frictional(0.5, 6)
    g = icr.random_grasps(obj, c, 4, 6, seed=4)
    for kernel in ("auto", "lanes"):   # auto: the native kernel where XLA compiles loops natively
        one = icr.compute_icr_batch(obj, g, contact=c, devices=1, batch_size=3, kernel=kernel)
        two = icr.compute_icr_batch(obj, g, contact=c, devices=2, batch_size=3, kernel=kernel)
        assert np.array_equal(one.masks, two.masks), kernel
        assert np.array_equal(one.status, two.status)
        assert one.sizes.sum() > 24, one.sizes
    print("ok")
""")


@pytest.mark.slow
def test_two_devices_same_regions():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(model_path("sphere"))], env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().endswith("ok")

"""The exporters never import torch or the model (the watcher and light installs rely on it)."""
from __future__ import annotations

import subprocess
import sys


def test_exporters_stay_torch_free():
    code = ("import sys, numpy as np, simdiff, exporters, exporters.verify\n"
            "from exporters import write_usd, write_bvh, write_npz, write_preview\n"
            "from exporters.rig import build_rig\n"
            "j = np.tile(simdiff.skeleton.TEMPLATE_JOINTS, (3, 1, 1))\n"
            "build_rig(simdiff.Motion(joints=j))\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'smplx')))")
    import simdiff.skeleton  # noqa: F401  (the child process imports it by attribute)

    out = subprocess.run([sys.executable, "-c", "import simdiff.skeleton\n" + code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"

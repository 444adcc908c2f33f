"""The edge path needs no torch: import and run it in a fresh interpreter where importing torch fails."""

import subprocess
import sys
import textwrap


def test_edge_modules_work_with_torch_blocked(tmp_path):
    code = textwrap.dedent("""
        import sys
        sys.modules["torch"] = None  # any 'import torch' now raises ImportError
        import numpy as np
        import mirrorstereo.match, mirrorstereo.segment, mirrorstereo.recon, mirrorstereo.io, mirrorstereo.rig
        from mirrorstereo.runtime.remap import RemapRectifier
        u, v = np.meshgrid(np.arange(8, dtype=np.float32), np.arange(6, dtype=np.float32))
        left, right = RemapRectifier((u, v), (7 - u, v), frame_size=(8, 6))(np.full((6, 8, 3), 9, np.uint8))
        assert left.shape == (6, 8, 3) and int(left[2, 3, 0]) == 9
        assert "torch" not in [m for m in sys.modules if sys.modules[m] is not None]
        print("ok")
    """)
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and result.stdout.strip() == "ok", result.stderr

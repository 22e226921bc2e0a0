"""docs/examples/fly_onnx.py flies an exported policy to its target with onnxruntime and NumPy, torch unimportable."""
import subprocess
import sys

import pytest

from flock_torchrl.export import main
from tests.helpers import REPO

BLOCK_TORCH = "import runpy, sys; sys.modules['torch'] = None; sys.argv = sys.argv[1:]; runpy.run_path(sys.argv[0])"


@pytest.mark.integration
def test_the_example_flies_the_exported_free_policy_to_the_target_without_torch(tmp_path, capsys):
    main(["pretrained:free_per_maddpg", str(tmp_path / "flock.onnx")])
    done = subprocess.run([sys.executable, "-c", BLOCK_TORCH, str(REPO / "docs/examples/fly_onnx.py"),
                           str(tmp_path / "flock.onnx")], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert done.returncode == 0, done.stderr[-2000:]
    distances = [float(x) for x in done.stdout.split("[")[-1].rstrip("]\n").split()]
    assert len(distances) == 3 and max(distances) < 0.25  # started ~1.7 away; the goal lattice is ~0.1 wide

"""What many tests share: the repository root, the command lines in subprocesses, comparisons of runs."""
import functools
import json
import math
import os
import select
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

REPO = Path(__file__).resolve().parents[1]


def run_cli(module: str, *args: str, timeout: int = 600, check: bool = True) -> subprocess.CompletedProcess:
    """``python -m module *args`` from the repository root: its exit status, stdout and stderr.

    The command runs in a child forked from a process with torch, TorchRL, Hydra and the package imported
    (``tests/cli_zygote.py``): the same process boundary as a fresh interpreter (exit status, file descriptors,
    signals), without its ~5 s of imports per command. The tests that need a fresh interpreter (entry points, an
    installed wheel, a process to signal) start one themselves.
    """
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    with tempfile.TemporaryDirectory() as scratch:
        out, err = Path(scratch, "stdout"), Path(scratch, "stderr")
        out.touch()
        err.touch()
        status = _zygote().run({"module": module, "args": list(args), "env": env, "out": str(out), "err": str(err)},
                               timeout)
        proc = subprocess.CompletedProcess([module, *args], status, out.read_text(errors="replace"),
                                           err.read_text(errors="replace"))
    if check and proc.returncode != 0:
        raise AssertionError(f"{module} {args} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}")
    return proc


class _Zygote:
    """The test process's end of ``tests/cli_zygote.py``, started on the first command."""

    def __init__(self) -> None:
        env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
        self.proc = subprocess.Popen([sys.executable, "-m", "tests.cli_zygote"], cwd=REPO, env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

    def run(self, request: dict, timeout: float) -> int:
        self.proc.stdin.write(json.dumps(request) + "\n")
        self.proc.stdin.flush()
        pid = json.loads(self.proc.stdout.readline())["pid"]
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        if not ready:
            os.kill(pid, signal.SIGKILL)
            self.proc.stdout.readline()
            raise subprocess.TimeoutExpired([request["module"], *request["args"]], timeout)
        return json.loads(self.proc.stdout.readline())["status"]


@functools.cache
def _zygote() -> _Zygote:
    return _Zygote()


def assert_identical(a, b, where="payload"):
    """Every tensor torch.equal, every number equal (NaN == NaN), the same keys all the way down."""
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and sorted(map(str, a)) == sorted(map(str, b)), (where, set(a) ^ set(b))
        for key in a:
            assert_identical(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_identical(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b), where
    else:
        assert a == b, (where, a, b)


def without_config(payload: dict) -> dict:
    """The payload less its config (a resumed run records ``resume=``) and the checksum that covers the config."""
    return {key: value for key, value in payload.items() if key not in ("config", "checksum")}


def csv_rows(run_dir: Path) -> dict[str, str]:
    root = run_dir / "csv" / "scalars"
    return {str(p.relative_to(root)): p.read_text() for p in sorted(root.rglob("*.csv")) if "perf" not in p.parts}


def tensorboard_scalars(run_dir):
    """Every scalar series as TensorBoard (and flock-report) reads it, perf/* (wall-clock timings) left out."""
    events = EventAccumulator(str(run_dir / "tensorboard"), size_guidance={"scalars": 0})
    events.Reload()
    return {tag: [(e.step, e.value) for e in events.Scalars(tag)]
            for tag in events.Tags()["scalars"] if not tag.startswith("perf/")}


def one_line_error(capsys, main, argv: list[str]) -> str:
    """``main(argv)`` exits with status 2 after one line on stderr, ``error: ...``; returns that line."""
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    return lines[0]

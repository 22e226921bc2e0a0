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
    """``python -m module *args`` from the repository root: its exit status, stdout and stderr (see :func:`start_cli`)."""
    proc = start_cli(module, *args).wait(timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"{module} {args} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}")
    return proc


def start_cli(module: str, *args: str) -> "CliRun":
    """Starts ``python -m module *args`` from the repository root and returns at once.

    The command runs in a child forked from a process with torch, TorchRL, Hydra and the package imported
    (``tests/cli_zygote.py``): the same process boundary as a fresh interpreter (exit status, file descriptors,
    signals), without its ~5 s of imports per command. One command at a time per test process. The tests of
    entry points and of an installed wheel start a fresh interpreter themselves.
    """
    return CliRun(_zygote(), module, list(args))


class CliRun:
    """A command started by :func:`start_cli`: its ``pid``, signals, and its end."""

    def __init__(self, zygote: "_Zygote", module: str, args: list[str]) -> None:
        self._zygote, self.args = zygote, [module, *args]
        self._scratch = tempfile.TemporaryDirectory()
        self._out, self._err = Path(self._scratch.name, "stdout"), Path(self._scratch.name, "stderr")
        self._out.touch()
        self._err.touch()
        if module == "flock_torchrl.evaluate" and not any(a.startswith(("hydra.run.dir=", "-")) for a in args):
            # Hydra's own files of a flock-eval job (.hydra/, evaluate.log) go to the scratch directory, not to
            # the repository's outputs/
            args = [*args, f"hydra.run.dir={self._scratch.name}/hydra"]
        env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
        self.pid = zygote.start({"module": module, "args": args, "env": env, "out": str(self._out),
                                 "err": str(self._err)})
        self.returncode: int | None = None

    def send_signal(self, number: int) -> None:
        os.kill(self.pid, number)

    def poll(self) -> int | None:
        """The exit status if the command has ended, else ``None``."""
        if self.returncode is None:
            self.returncode = self._zygote.status(timeout=0)
        return self.returncode

    def wait(self, timeout: float) -> subprocess.CompletedProcess:
        """Waits for the end (killing the command after ``timeout`` s); its status, stdout and stderr."""
        if self.returncode is None:
            self.returncode = self._zygote.status(timeout)
        if self.returncode is None:
            os.kill(self.pid, signal.SIGKILL)
            self._zygote.status(None)
            raise subprocess.TimeoutExpired(self.args, timeout)
        proc = subprocess.CompletedProcess(self.args, self.returncode, self._out.read_text(errors="replace"),
                                           self._err.read_text(errors="replace"))
        self._scratch.cleanup()
        return proc


class _Zygote:
    """The test process's end of ``tests/cli_zygote.py``, started on the first command."""

    def __init__(self) -> None:
        env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
        # unbuffered: select() on the pipe must see every answer that has not been read yet
        self.proc = subprocess.Popen([sys.executable, "-m", "tests.cli_zygote"], cwd=REPO, env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0)

    def start(self, request: dict) -> int:
        self.proc.stdin.write((json.dumps(request) + "\n").encode())
        return json.loads(self.proc.stdout.readline())["pid"]

    def status(self, timeout: float | None) -> int | None:
        """The running command's exit status, or ``None`` if it is still running after ``timeout`` s."""
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        return json.loads(self.proc.stdout.readline())["status"] if ready else None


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

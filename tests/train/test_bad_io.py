"""Run directories that cannot be written, a full disk, a missing resume directory: one line naming the path."""
import errno
import os
import stat

import pytest
import torch

from flock_torchrl.hydra_app import _run_dir
from flock_torchrl.train import _claim
from flock_torchrl import checkpoint
from flock_torchrl.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from tests.helpers import run_cli

SMOKE = ["experiment=smoke", "train.progress=false"]


def _one_line_error(capsys, call) -> str:
    with pytest.raises(SystemExit) as stop:
        call()
    assert stop.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    return lines[0]


def test_full_disk_keeps_the_previous_checkpoint_and_leaves_no_temporary_file(tmp_path, monkeypatch):
    path = tmp_path / "checkpoints" / "last.pt"
    save_checkpoint({"counters": {"episodes": 40}, "weights": torch.arange(5.0)}, path)

    def full_disk(obj, handle):
        handle.write(b"PK\x03\x04 half a checkpoint")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(checkpoint.torch, "save", full_disk)
    with pytest.raises(CheckpointError) as error:
        save_checkpoint({"counters": {"episodes": 80}}, path)
    assert str(error.value).startswith(f"cannot write checkpoint {str(path)!r}: no space left on the device (")
    monkeypatch.undo()
    assert sorted(p.name for p in path.parent.iterdir()) == ["last.pt"]
    previous = load_checkpoint(path)
    assert previous["counters"]["episodes"] == 40 and torch.equal(previous["weights"], torch.arange(5.0))


def test_checkpoint_under_a_file_names_the_path(tmp_path):
    (tmp_path / "file").write_text("")
    path = tmp_path / "file" / "checkpoints" / "last.pt"
    with pytest.raises(CheckpointError, match=rf"cannot write checkpoint '{path}': Not a directory"):
        save_checkpoint({}, path)


def test_run_dir_under_a_file_is_one_line(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    run_dir = tmp_path / "file" / "run"
    line = _one_line_error(capsys, lambda: _claim(run_dir, fresh=True))
    assert line == f"error: cannot write run directory {str(run_dir)!r}: Not a directory"


def test_a_run_dir_that_is_a_file_is_named_so(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    line = _one_line_error(capsys, lambda: _claim(tmp_path / "file", fresh=True))
    assert line == f"error: cannot write run directory {str(tmp_path / 'file')!r}: it is a file, not a directory"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a chmod 555 directory")
def test_read_only_run_dir_is_one_line(tmp_path, capsys):
    read_only = tmp_path / "ro"
    read_only.mkdir()
    read_only.chmod(stat.S_IRUSR | stat.S_IXUSR | stat.S_IRGRP | stat.S_IXGRP | stat.S_IROTH | stat.S_IXOTH)
    try:
        line = _one_line_error(capsys, lambda: _claim(read_only / "run", fresh=True))
    finally:
        read_only.chmod(stat.S_IRWXU)
    assert line == f"error: cannot write run directory {str(read_only / 'run')!r}: Permission denied"


def test_missing_resume_directory_is_one_line_and_not_created(tmp_path, capsys):
    missing = tmp_path / "nonexistent"
    line = _one_line_error(capsys, lambda: _run_dir(str(missing), "outputs/x"))
    assert str(missing) in line and "does not exist" in line
    assert not missing.exists()


@pytest.mark.integration
def test_cli_bad_run_dirs_are_one_line(tmp_path):
    (tmp_path / "file").write_text("")
    cases = {f"resume={tmp_path / 'nonexistent'}": str(tmp_path / "nonexistent"),
             f"hydra.run.dir={tmp_path / 'file' / 'run'}": str(tmp_path / "file" / "run")}
    for arg, named in cases.items():
        out = run_cli("flock_torchrl.train", *SMOKE, arg, check=False, timeout=120)
        lines = out.stderr.strip().splitlines()
        assert out.returncode == 2 and len(lines) == 1 and named in lines[0], (arg, out.stderr[-2000:])
    assert not (tmp_path / "nonexistent").exists()

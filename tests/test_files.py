"""Output files are written whole or not at all; a failed write is one line naming the path and the reason."""
import errno
import shutil

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

from flock_torchrl import files  # noqa: E402
from flock_torchrl.files import (  # noqa: E402
    WriteFailedError,
    format_size,
    write_atomically,
    write_bytes_atomically,
    write_figure_atomically,
    write_path_atomically,
)


@pytest.fixture
def full_disk(monkeypatch):
    """Every temporary file is /dev/full: its writes fail with ENOSPC, as on a full disk."""
    monkeypatch.setattr(files, "_open_temporary", lambda path: open("/dev/full", "wb"))  # noqa: SIM115


def _names(directory):
    return sorted(p.name for p in directory.iterdir())


def test_a_full_disk_keeps_the_earlier_file_removes_the_temporary_and_names_the_space(tmp_path, monkeypatch):
    target = tmp_path / "metrics.json"
    target.write_text("earlier")
    real_open = files._open_temporary
    monkeypatch.setattr(files, "_open_temporary", lambda path: (real_open(path), open("/dev/full", "wb"))[1])
    with pytest.raises(WriteFailedError) as error:
        write_bytes_atomically(target, b"x" * 100_000, what="metrics")
    free = shutil.disk_usage(tmp_path).free
    message = str(error.value)
    assert message.startswith(f"cannot write metrics {str(target)!r}: no space left on the device (about 100.0 kB "
                              f"needed, {format_size(free)} free)")
    assert "\n" not in message
    assert target.read_text() == "earlier" and _names(tmp_path) == ["metrics.json"]


def test_torchs_zip_writer_failure_reads_as_a_full_disk(tmp_path):
    def torch_writer(handle):
        handle.write(b"PK\x03\x04")
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 64 vs 0")

    with pytest.raises(WriteFailedError, match=r"no space left on the device \(more than 4 B needed"):
        write_atomically(tmp_path / "last.pt", torch_writer, what="checkpoint")
    assert _names(tmp_path) == []


def test_a_figure_on_a_full_disk_leaves_no_empty_image(tmp_path, full_disk):
    figure = plt.figure()
    with pytest.raises(WriteFailedError, match="cannot write figure .*trajectory.png.*no space left"):
        write_figure_atomically(figure, tmp_path / "trajectory.png")
    plt.close(figure)
    assert _names(tmp_path) == []


def test_a_path_writer_that_fails_leaves_nothing(tmp_path):
    def fails_half_way(tmp):
        tmp.write_bytes(b"GIF89a")
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(WriteFailedError, match="cannot write animation .*episode.gif.*no space left"):
        write_path_atomically(tmp_path / "episode.gif", fails_half_way, what="animation")
    assert _names(tmp_path) == []


def test_a_path_under_a_file_or_a_directory_in_the_way_is_named(tmp_path):
    (tmp_path / "file").write_text("")
    with pytest.raises(WriteFailedError, match=r"cannot write file '.*file/x.json': Not a directory"):
        write_bytes_atomically(tmp_path / "file" / "x.json", b"{}")
    (tmp_path / "dir.png").mkdir()
    with pytest.raises(WriteFailedError, match=r"dir.png': it is a directory"):
        write_bytes_atomically(tmp_path / "dir.png", b"")


def test_format_size_against_hand_computed_values():
    assert [format_size(n) for n in (0, 999, 1000, 1_250_000, 3e9)] == ["0 B", "999 B", "1.0 kB", "1.2 MB", "3.0 GB"]

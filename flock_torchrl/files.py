"""Output files written whole or not at all.

Every file the commands leave behind (checkpoints, exported policies, figures, GIFs, metrics, tables) goes through
:func:`write_atomically`: the bytes go to a hidden temporary file next to the target, are flushed to disk, then
renamed over it. A failed write (full disk, read-only directory, a path under a file) removes the temporary file,
leaves any earlier file at the path untouched, and raises :class:`WriteFailedError` with one line naming the path,
the reason and, when the disk is full, the space needed and the space free.

torch's zip writer reports a full disk as ``RuntimeError: [enforce fail at inline_container.cc:...] unexpected
pos ...``, not as ``OSError``; such errors are read as the write failures they are.
"""
from __future__ import annotations

import contextlib
import errno
import io
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

__all__ = [
    "WriteFailedError", "format_size", "write_atomically", "write_bytes_atomically", "write_figure_atomically",
    "write_path_atomically", "write_text_atomically",
]

# Phrases of torch's C++ stream writer (caffe2/serialize/inline_container.cc) when the stream refuses bytes.
_TORCH_WRITER_FAILURES = ("unexpected pos", "inline_container", "PytorchStreamWriter failed")


class WriteFailedError(RuntimeError):
    """An output file could not be written; the message is one line, and nothing was left half-written."""


def format_size(n_bytes: float) -> str:
    """A byte count for people: ``'512 B'``, ``'3.4 MB'``, ``'1.2 GB'``.

    Examples:
        >>> format_size(512), format_size(3_400_000), format_size(1.2e9)
        ('512 B', '3.4 MB', '1.2 GB')
    """
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n_bytes >= scale:
            return f"{n_bytes / scale:.1f} {unit}"
    return f"{int(n_bytes)} B"


def _free_bytes(path: Path) -> int | None:
    """Free space on the file system of ``path``'s nearest existing ancestor (``None`` when it cannot be read)."""
    for candidate in (path, *path.parents):
        if candidate.exists():
            with contextlib.suppress(OSError):
                return shutil.disk_usage(candidate if candidate.is_dir() else candidate.parent).free
            return None
    return None


def _make_parent(path: Path) -> None:
    """Creates ``path``'s parent directories; a file in the way is named (``mkdir`` would say 'File exists')."""
    for ancestor in path.parents:
        if ancestor.exists():
            if not ancestor.is_dir():
                raise NotADirectoryError(errno.ENOTDIR, "Not a directory", str(ancestor))
            break
    path.parent.mkdir(parents=True, exist_ok=True)


def _open_temporary(path: Path) -> BinaryIO:
    """Opens the temporary file a write goes to first (a seam for fault-injection tests)."""
    return open(path, "wb")


def _is_disk_full(error: BaseException) -> bool:
    if isinstance(error, OSError):
        return error.errno in (errno.ENOSPC, errno.EDQUOT)
    return isinstance(error, RuntimeError) and any(phrase in str(error) for phrase in _TORCH_WRITER_FAILURES)


def _reason(error: BaseException, path: Path, written: int, size_hint: int | None) -> str:
    if _is_disk_full(error):
        free = _free_bytes(path.parent)
        needed = max(size_hint or 0, written)
        need = f"about {format_size(needed)} needed" if size_hint else f"more than {format_size(written)} needed"
        have = "" if free is None else f", {format_size(free)} free"
        return f"no space left on the device ({need}{have}); free some space or write elsewhere"
    if isinstance(error, OSError):
        return error.strerror or str(error)
    return str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__


def write_atomically(path: str | Path, write: Callable[[BinaryIO], None], *, size_hint: int | None = None,
                     what: str = "file") -> Path:
    """Writes ``path`` by calling ``write(handle)`` on a temporary file that replaces ``path`` only once complete.

    Args:
        path: the file to write; its parent directories are created.
        write: writes the whole content to the binary handle it is given.
        size_hint: the expected size in bytes, named in the message when the disk is full.
        what: what the file is, for the message (``"checkpoint"``, ``"figure"``, ...).

    Returns:
        ``path``, as a :class:`~pathlib.Path`.

    Raises:
        WriteFailedError: the write failed; the temporary file is gone and an earlier ``path`` is intact.

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as d:
        ...     out = write_atomically(Path(d) / "a.bin", lambda handle: handle.write(b"abc"))
        ...     out.read_bytes(), sorted(p.name for p in Path(d).iterdir())
        (b'abc', ['a.bin'])
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    handle: BinaryIO | None = None
    try:
        _make_parent(path)
        if path.is_dir():
            raise IsADirectoryError(errno.EISDIR, "it is a directory", str(path))
        handle = _open_temporary(tmp)
        write(handle)
        handle.flush()
        os.fsync(handle.fileno())
        handle.close()
        os.replace(tmp, path)
    except (OSError, RuntimeError) as error:
        written = 0
        if handle is not None:
            with contextlib.suppress(OSError, ValueError):
                written = handle.tell()
            with contextlib.suppress(OSError, RuntimeError):
                handle.close()
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise WriteFailedError(f"cannot write {what} {str(path)!r}: {_reason(error, path, written, size_hint)}") from None
    return path


def write_path_atomically(path: str | Path, write: Callable[[Path], None], *, what: str = "file") -> Path:
    """:func:`write_atomically` for writers that take a file name (matplotlib animations, other libraries).

    ``write(tmp)`` must write the whole content to the temporary path ``tmp`` it is given (same suffix as ``path``).

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as d:
        ...     write_path_atomically(Path(d) / "a.txt", lambda tmp: tmp.write_text("hi")).read_text()
        'hi'
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        _make_parent(path)
        write(tmp)
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except (OSError, RuntimeError, ValueError) as error:
        written = tmp.stat().st_size if tmp.is_file() else 0
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise WriteFailedError(f"cannot write {what} {str(path)!r}: {_reason(error, path, written, None)}") from None
    return path


def write_bytes_atomically(path: str | Path, data: bytes, *, what: str = "file") -> Path:
    """:func:`write_atomically` of ``data``.

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as d:
        ...     write_bytes_atomically(Path(d) / "x", b"1").read_bytes()
        b'1'
    """
    return write_atomically(path, lambda handle: handle.write(data), size_hint=len(data), what=what)


def write_text_atomically(path: str | Path, text: str, *, what: str = "file") -> Path:
    """:func:`write_atomically` of ``text`` encoded as UTF-8.

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as d:
        ...     write_text_atomically(Path(d) / "m.json", "{}").read_text()
        '{}'
    """
    return write_bytes_atomically(path, text.encode("utf-8"), what=what)


def write_figure_atomically(figure: object, path: str | Path, **savefig_kwargs: object) -> Path:
    """Saves a matplotlib ``figure`` to ``path`` (format from the suffix) through :func:`write_atomically`.

    The image is rendered in memory first, so a failed write leaves no empty or partial image behind.

    Examples:
        >>> import tempfile
        >>> import matplotlib
        >>> matplotlib.use("Agg")
        >>> import matplotlib.pyplot as plt
        >>> figure = plt.figure()
        >>> with tempfile.TemporaryDirectory() as d:
        ...     write_figure_atomically(figure, Path(d) / "f.png").stat().st_size > 0
        True
    """
    path = Path(path)
    buffer = io.BytesIO()
    figure.savefig(buffer, format=path.suffix.lstrip(".") or "png", **savefig_kwargs)  # type: ignore[attr-defined]
    return write_bytes_atomically(path, buffer.getvalue(), what="figure")


"""Text files in and out: UTF-8 input as common tools export it, atomic output with the
permissions ``open()`` would give (docs/conventions.md, "Files")."""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path

__all__ = ["read_text", "data_lines", "write_text_atomic", "default_file_mode"]


def read_text(path: str | os.PathLike, error: Callable[[str], Exception]) -> str:
    """The text of a UTF-8 file, with a leading byte-order mark removed and CRLF or CR line
    ends turned into LF.

    Parameters
    ----------
    path : path of the file
    error : callable
        Makes the exception to raise from a one-line reason; the exception names the file.

    Raises
    ------
    Exception
        ``error(reason)`` when the file cannot be read, is UTF-16 or otherwise not UTF-8
        text, or holds NUL bytes.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise error(f"cannot read ({err.strerror or err})") from err
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff"):
        raise error("UTF-16 text, expected UTF-8 (save the file as UTF-8)")
    if b"\x00" in raw:
        raise error("a binary file, not text (it holds NUL bytes)")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise error(f"not UTF-8 text (undecodable byte at offset {err.start})") from err
    return text.replace("\r\n", "\n").replace("\r", "\n")


def data_lines(text: str) -> list[str]:
    """The lines of ``text`` without the blank lines that end it.

    A blank line before the last non-blank one is kept (a reader reports it as an empty row).
    """
    lines = text.split("\n")
    while lines and not lines[-1].strip():
        lines.pop()
    return lines


def default_file_mode() -> int:
    """``0o666`` less the process umask: the mode ``open(path, "w")`` gives a new file."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def _target_mode(path: Path) -> int:
    """The mode the written file gets: that of the file it replaces, else the default."""
    try:
        return stat.S_IMODE(path.stat().st_mode)
    except OSError:
        return default_file_mode()


def write_text_atomic(path: str | os.PathLike, write: Callable | str) -> None:
    """Write a text file through a temporary file in the same folder and a rename.

    An error leaves no file behind (and an existing file unchanged); a failure of the file
    system is an :class:`OSError` naming ``path``. The file gets the mode ``open()`` would
    give it: an existing file keeps its mode, a new one gets ``0o666 & ~umask``.

    Parameters
    ----------
    path : path of the file
    write : str or callable
        The text, or a function that writes it to the open text stream it is given.
    """
    path = Path(path)
    mode = _target_mode(path)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent if str(path.parent) else ".",
                                   prefix=f".{path.name}.", suffix=".tmp")
    except OSError as err:
        raise OSError(f"cannot write {path}: {err.strerror or err}") from err
    try:
        with os.fdopen(fd, "w", newline="", encoding="utf-8") as fh:
            if callable(write):
                write(fh)
            else:
                fh.write(write)
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException as err:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(err, OSError):
            raise OSError(f"cannot write {path}: {err.strerror or err}") from err
        raise

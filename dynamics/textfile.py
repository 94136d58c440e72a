"""Text files in and out (docs/conventions.md, "Files").

Reading: UTF-8 input as common tools export it, from regular files only, in chunks (Ctrl-C
stops a read) and up to a size limit per kind of file. Writing: regular files only (a
symbolic link is written through to its target), through temporary files renamed into place,
with the permissions ``open()`` would give.
"""

from __future__ import annotations

import codecs
import errno
import os
import stat
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["read_text", "read_lines", "data_lines", "write_text_atomic", "write_files",
           "StagedFiles", "OutputPathError", "output_problem", "folder_problem",
           "file_kind", "size_text", "default_file_mode", "TEXT_MAX_BYTES", "CHUNK_BYTES"]

TEXT_MAX_BYTES = 16 * 2**20
"""Default size limit of a text file read whole (16 MiB)."""
CHUNK_BYTES = 2**20
"""Files are read in chunks of this size (1 MiB): Ctrl-C stops a read between two chunks."""


# ----------------------------------------------------------------------------- kinds, sizes
def file_kind(mode: int) -> str:
    """What a file of ``st_mode`` ``mode`` is, for messages ("a regular file", "a folder",
    "a character device", ...)."""
    for test, name in ((stat.S_ISREG, "a regular file"), (stat.S_ISDIR, "a folder"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "a special file"


def size_text(n: int) -> str:
    """``n`` bytes in the largest binary unit that divides it evenly (``8 GiB``, ``16 MiB``),
    else in bytes."""
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size and n % size == 0:
            return f"{n // size} {unit}"
    return f"{n:,} bytes"


# ----------------------------------------------------------------------------- reading
def _chunks(path: Path, error: Callable[[str], Exception], limit: int,
            what: str) -> Iterator[bytes]:
    """The bytes of a regular file, chunk by chunk, refusing anything else and anything
    beyond ``limit`` bytes."""
    try:  # O_NONBLOCK: opening a FIFO does not wait for a writer (it is refused below)
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as err:
        raise error(f"cannot read ({err.strerror or err})") from err
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise error(f"{file_kind(st.st_mode)}, not a regular file")
        if st.st_size > limit:
            raise error(f"{st.st_size:,} bytes, more than the limit of {size_text(limit)} "
                        f"for {what}")
        total = 0
        while True:
            try:
                chunk = os.read(fd, CHUNK_BYTES)
            except OSError as err:
                raise error(f"cannot read ({err.strerror or err})") from err
            if not chunk:
                return
            total += len(chunk)
            if total > limit:
                raise error(f"more than the limit of {size_text(limit)} for {what}")
            yield chunk
    finally:
        os.close(fd)


def _text_pieces(path: Path, error: Callable[[str], Exception], limit: int,
                 what: str) -> Iterator[str]:
    """The decoded text of the file, piece by piece, with a leading byte-order mark removed
    and CRLF or CR line ends turned into LF."""
    decoder = codecs.getincrementaldecoder("utf-8")("strict")
    offset = 0  # bytes of the file before the current chunk
    head = b""  # the first bytes, until the byte-order marks can be told
    carry = ""  # a CR at the end of a piece: the LF of a CRLF may start the next
    started = False

    def decode(data: bytes, final: bool) -> str:
        pending = len(decoder.getstate()[0])
        try:
            return decoder.decode(data, final)
        except UnicodeDecodeError as err:
            at = offset - pending + err.start
            raise error(f"not UTF-8 text (undecodable byte at offset {at})") from err

    def lines(text: str) -> str:
        nonlocal carry
        text = carry + text
        carry = ""
        if text.endswith("\r"):
            text, carry = text[:-1], "\r"
        return text.replace("\r\n", "\n").replace("\r", "\n")

    def opening(data: bytes) -> bytes:
        """The first bytes: UTF-16 refused, a UTF-8 byte-order mark removed."""
        nonlocal offset
        if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
            raise error("UTF-16 text, expected UTF-8 (save the file as UTF-8)")
        if data.startswith(codecs.BOM_UTF8):
            data, offset = data[3:], 3
        return data

    def piece(data: bytes) -> str:
        nonlocal offset
        if b"\x00" in data:
            raise error("a binary file, not text (it holds NUL bytes)")
        text = decode(data, False)
        offset += len(data)
        return lines(text) if text else ""

    for chunk in _chunks(path, error, limit, what):
        if not started:
            head += chunk
            if len(head) < 3:
                continue
            chunk, started = opening(head), True
        text = piece(chunk)
        if text:
            yield text
    if not started and head:  # a file of fewer than 3 bytes
        text = piece(opening(head))
        if text:
            yield text
    tail = carry + decode(b"", True)
    if tail:
        yield tail.replace("\r\n", "\n").replace("\r", "\n")


def read_text(path: str | os.PathLike, error: Callable[[str], Exception],
              limit: int = TEXT_MAX_BYTES, what: str = "a text file") -> str:
    """The text of a UTF-8 file, with a leading byte-order mark removed and CRLF or CR line
    ends turned into LF.

    Parameters
    ----------
    path : path of the file
    error : callable
        Makes the exception to raise from a one-line reason; the exception names the file.
    limit : int
        Largest size [bytes] read.
    what : str
        The kind of file, for the message on a file beyond ``limit`` ("a model file").

    Raises
    ------
    Exception
        ``error(reason)`` when the file cannot be read, is not a regular file (a folder, a
        device, a FIFO), is larger than ``limit``, is UTF-16 or otherwise not UTF-8 text, or
        holds NUL bytes.
    """
    return "".join(_text_pieces(Path(path), error, limit, what))


def read_lines(path: str | os.PathLike, error: Callable[[str], Exception], limit: int,
               what: str = "a text file", max_line: int = 2**20) -> Iterator[str]:
    """The lines of a UTF-8 file (without their line ends), read chunk by chunk: the checks
    and the errors of :func:`read_text`, raised as the reading reaches them, and a line
    longer than ``max_line`` characters is an error naming it. A file that ends with a line
    end has no empty last line."""
    rest, count = "", 0

    def too_long() -> Exception:
        return error(f"line {count + 1} is longer than {max_line:,} characters (not a file "
                     f"of this kind?)")

    for piece in _text_pieces(Path(path), error, limit, what):
        parts = (rest + piece).split("\n")
        rest = parts.pop()
        for line in parts:
            if len(line) > max_line:
                raise too_long()
            count += 1
            yield line
        if len(rest) > max_line:
            raise too_long()
    if rest:
        yield rest


def data_lines(text: str) -> list[str]:
    """The lines of ``text`` without the blank lines that end it.

    A blank line before the last non-blank one is kept (a reader reports it as an empty row).
    """
    lines = text.split("\n")
    while lines and not lines[-1].strip():
        lines.pop()
    return lines


# ----------------------------------------------------------------------------- writing
class OutputPathError(OSError):
    """A path that is not written: it names something other than a regular file (a folder,
    a device, a FIFO, a socket), or a loop of symbolic links."""


def default_file_mode() -> int:
    """``0o666`` less the process umask: the mode ``open(path, "w")`` gives a new file."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def _target(path: Path) -> Path:
    """The file a write of ``path`` replaces: ``path`` with its symbolic links followed."""
    return Path(os.path.realpath(path))


def output_problem(path: str | os.PathLike) -> str | None:
    """Why ``path`` cannot be written as a regular file (``None``: it can be, as far as its
    kind goes). A symbolic link is judged by its target: a regular file or a path that does
    not exist yet is written through the link."""
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None
    except OSError as err:
        if err.errno == errno.ELOOP:
            return "a loop of symbolic links"
        return None  # the write reports what stops it
    if stat.S_ISREG(st.st_mode):
        return None
    kind = file_kind(st.st_mode)
    via = f" (through the symbolic link to {_target(path)})" if path.is_symlink() else ""
    return f"{kind}{via}, not a regular file"


def folder_problem(folder: str | os.PathLike) -> str | None:
    """Why no file can be created in ``folder`` (``None``: a probe file could be created
    and removed there). A folder that does not exist is judged by its nearest existing
    parent, in which it would be created."""
    folder = Path(folder) if str(folder) else Path(".")
    probe_dir = folder
    while not probe_dir.exists():
        if probe_dir.is_symlink():
            return f"{probe_dir} is a broken symbolic link"
        if probe_dir.parent == probe_dir:
            break
        probe_dir = probe_dir.parent
    if not probe_dir.is_dir():
        return f"{probe_dir} is not a folder"
    try:
        fd, probe = tempfile.mkstemp(dir=probe_dir, prefix=".mcpm-probe-")
    except OSError as err:
        return f"cannot create a file in {probe_dir} ({err.strerror or err})"
    os.close(fd)
    os.unlink(probe)
    return None


class StagedFiles:
    """Files written to temporary files beside their targets and renamed into place together
    by :meth:`commit`; :meth:`discard` removes the temporary files and the folders this
    object created. :func:`write_files` is the context manager that does one or the other."""

    def __init__(self, folder: str | os.PathLike | None = None):
        self._staged: list[tuple[str, Path, Path, int]] = []  # tmp, target, name, mode
        self._created: list[Path] = []
        if folder is not None:
            self._make_folder(Path(folder))

    def _make_folder(self, folder: Path) -> None:
        missing = []
        p = folder
        while not p.exists() and not p.is_symlink() and p.parent != p:
            missing.append(p)
            p = p.parent
        for p in reversed(missing):
            try:
                p.mkdir()
            except FileExistsError:
                continue
            except OSError as err:
                self.discard()
                raise OSError(f"cannot create the folder {folder}: {err.strerror or err}") \
                    from err
            self._created.append(p)

    def write(self, path: str | os.PathLike, write: Callable | str | bytes,
              binary: bool = False) -> None:
        """Write ``path``'s temporary file now: ``write`` is its text (bytes with
        ``binary``) or a function that writes it to the open stream it is given.

        Raises
        ------
        OutputPathError
            ``path`` is not a regular file (its symbolic links followed).
        OSError
            Naming ``path``: the file system refused.
        """
        path = Path(path)
        why = output_problem(path)
        if why is not None:
            raise OutputPathError(f"cannot write {path}: {why}")
        target = _target(path)
        try:
            mode = stat.S_IMODE(target.stat().st_mode)
        except OSError:
            mode = default_file_mode()
        try:
            fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.",
                                       suffix=".tmp")
        except OSError as err:
            raise OSError(f"cannot write {path}: {err.strerror or err}") from err
        self._staged.append((tmp, target, path, mode))
        try:
            if binary:
                with os.fdopen(fd, "wb") as fh:
                    write(fh) if callable(write) else fh.write(write)
            else:
                with os.fdopen(fd, "w", newline="", encoding="utf-8") as fh:
                    write(fh) if callable(write) else fh.write(write)
            os.chmod(tmp, mode)
        except OSError as err:
            raise OSError(f"cannot write {path}: {err.strerror or err}") from err

    def commit(self) -> None:
        """Rename every temporary file over its target."""
        while self._staged:
            tmp, target, path, _ = self._staged[0]
            try:
                os.replace(tmp, target)
            except OSError as err:
                raise OSError(f"cannot write {path}: {err.strerror or err}") from err
            self._staged.pop(0)
        self._created.clear()

    def discard(self) -> None:
        """Remove the temporary files, then the folders created here if they are empty."""
        for tmp, *_ in self._staged:
            try:
                os.unlink(tmp)
            except OSError:
                pass
        self._staged.clear()
        for p in reversed(self._created):
            try:
                p.rmdir()
            except OSError:
                break
        self._created.clear()


@contextmanager
def write_files(folder: str | os.PathLike | None = None) -> Iterator[StagedFiles]:
    """``with write_files(folder) as out: out.write(path, text) ...``: every file written or
    none. ``folder`` (with its missing parents) is created first; on any error, Ctrl-C
    included, the temporary files are removed and so are the folders created, and no target
    is changed."""
    staged = StagedFiles(folder)
    try:
        yield staged
        staged.commit()
    except BaseException:
        staged.discard()
        raise


def write_text_atomic(path: str | os.PathLike, write: Callable | str) -> None:
    """Write a text file through a temporary file in the same folder and a rename.

    An error leaves no file behind (and an existing file unchanged); a failure of the file
    system is an :class:`OSError` naming ``path``. Only regular files are written: a folder,
    a device, a FIFO or a socket is an :class:`OutputPathError`, and a symbolic link is
    written through (its target is replaced, the link stays). The file gets the mode
    ``open()`` would give it: an existing file keeps its mode, a new one gets
    ``0o666 & ~umask``.

    Parameters
    ----------
    path : path of the file
    write : str or callable
        The text, or a function that writes it to the open text stream it is given.
    """
    with write_files() as out:
        out.write(path, write)

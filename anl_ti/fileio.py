"""Atomic writes: a half-written output never appears under its final name."""
import errno
import os
import stat
import tempfile
from pathlib import Path
from typing import BinaryIO, Callable

from anl_ti.errors import AnlError


_FILE_MODE = 0o666


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | Path, write: Callable[[BinaryIO], None]) -> None:
    """Call `write` on a temporary file beside `path`, then rename it into place."""
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise AnlError(f"{path}: directory {directory} does not exist")
    handle, temporary = tempfile.mkstemp(dir=directory, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(temporary, _FILE_MODE & ~_current_umask())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def write_together(contents: list[tuple[str | Path, bytes]]) -> None:
    """Paired outputs: write every (path, bytes) to a temporary file beside it, then rename them all into
    place, so that none appears until every one is whole, and a failed write leaves the old files as they were."""
    temporaries = []
    try:
        for path, data in contents:
            path = Path(path)
            directory = path.parent if str(path.parent) else Path(".")
            handle, temporary = tempfile.mkstemp(dir=directory, prefix=f".{path.name}.", suffix=".tmp")
            temporaries.append(temporary)
            with os.fdopen(handle, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.chmod(temporary, _FILE_MODE & ~_current_umask())
        for path, _ in contents:  # the one failure os.replace can meet here, checked before any rename
            if Path(path).is_dir():
                raise IsADirectoryError(errno.EISDIR, "is a directory", str(path))
        for (path, _), temporary in zip(contents, temporaries):
            os.replace(temporary, path)
    except OSError as exc:
        where = exc.filename or ", ".join(str(path) for path, _ in contents)
        raise AnlError(f"{where}: cannot write ({exc.strerror})") from None
    finally:
        for temporary in temporaries:
            Path(temporary).unlink(missing_ok=True)


def check_input_file(path: str | Path, what: str) -> None:
    """An input must be a regular file: a folder or a missing path is named as such, and a FIFO or a
    device is refused before it is opened (reading one could block forever or never end)."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise AnlError(f"{path}: no such {what}") from None
    except OSError as exc:
        raise AnlError(f"{path}: cannot read the {what} ({exc.strerror})") from None
    if stat.S_ISDIR(mode):
        raise AnlError(f"{path}: is a directory, not a {what}")
    if stat.S_ISFIFO(mode):
        raise AnlError(f"{path}: is a FIFO (named pipe), not a {what}; give a regular file")
    if not stat.S_ISREG(mode):
        raise AnlError(f"{path}: is not a regular file (a device or socket), not a {what}")
    if not os.access(path, os.R_OK):
        raise AnlError(f"{path}: is not readable")

"""Atomic file writes: a reader (or a crash) never sees half a file.

Everything puppetrig writes goes through here: a temporary file in the destination's folder, flushed
to disk, then ``os.replace`` onto the destination (atomic on POSIX and Windows within one file system).
`write_atomic` writes text or bytes; `atomic_path` hands a temporary path with the destination's suffix to
writers that want a file name rather than data (matplotlib's ``savefig``, imageio, ``np.savez``).

Errors are one-line `ConfigError`s naming the path: a missing folder, a folder that cannot be written.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from kinematics.config import ConfigError

#: The mode of every file written: mkstemp's 0600 would make a rig, a plot or a preview private to its writer.
FILE_MODE = 0o644


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `path` (same suffix, for writers that go by it); on success move it onto `path`.

    Nothing is left behind on failure: the temporary file is removed and `path` keeps its old content.
    """
    path = Path(path)
    parent = path.parent
    if not parent.is_dir():
        raise ConfigError([f"{path}: folder {parent} does not exist; create it first or choose another path"])
    try:
        fd, tmp_name = tempfile.mkstemp(dir=parent, prefix=f".{path.stem}.", suffix=path.suffix or ".tmp")
    except OSError as exc:
        raise ConfigError([f"{path}: cannot write in {parent}: {exc.strerror}"]) from None
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, FILE_MODE)
        with open(tmp, "rb+") as f:  # the data is on disk before the name points at it
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        raise ConfigError([f"{path}: cannot write: {exc.strerror or exc}"]) from None
    finally:
        tmp.unlink(missing_ok=True)  # gone already after the rename


def write_atomic(path: str | Path, data: str | bytes) -> None:
    """Write `data` (text as UTF-8, or bytes) to `path` atomically. Raises `ConfigError` (one line)."""
    payload = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    with atomic_path(path) as tmp:
        tmp.write_bytes(payload)

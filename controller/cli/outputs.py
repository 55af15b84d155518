"""Output paths, checked before a command reads or moves anything: one line naming the flag and the path.

Form: `check_output(flag, path, ...) -> Path` for a file a command will write (its folder must exist and be
writable, the path must not be a folder nor one of the command's inputs); `check_output_folder(flag, path)
-> Path` for a folder a command writes into (it may be created, inside a folder that exists). Each raises
`kinematics.ConfigError`, which the CLI prints as one line with exit status 2. The writes themselves stay
atomic (`kinematics.files`); this only makes a bad path fail before the run rather than after it.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from kinematics import ConfigError


def check_output(flag: str, path: str | Path, suffixes: Iterable[str] | None = None,
                 inputs: Iterable[str | Path] = (), in_place: bool = False, example: str | None = None) -> Path:
    """`path` as a file that can be written, or a `ConfigError` naming `flag` (``--out``, ``OUT``) and the path.

    suffixes : the suffixes allowed (lower case, with the dot), or None for any.
    inputs : files the command reads; writing over one of them is refused.
    in_place : the file is written where it stands (a log flushed as it goes), not replaced atomically, so an
        existing file must itself be writable.
    example : a file name to suggest when `path` is a folder.
    """
    path = Path(path)
    where = f"{flag}: {path}"
    if suffixes is not None:
        suffixes = tuple(suffixes)
        if path.suffix.lower() not in suffixes:
            raise ConfigError([f"{where}: unknown suffix {path.suffix or '(none)'!r}; use {', '.join(suffixes)}"])
    if path.is_dir():
        name = example or f"out{suffixes[0] if suffixes else ''}"
        raise ConfigError([f"{where}: is a folder; give a file name, such as {path / name}"])
    folder = path.parent
    _check_folder(where, folder)
    for source in inputs:
        if _same_file(path, Path(source)):
            raise ConfigError([f"{where}: is an input of this command; writing it would replace {Path(source).name}"])
    if in_place and path.exists() and not os.access(path, os.W_OK):
        raise ConfigError([f"{where}: cannot be overwritten (permission denied); choose another path"])
    return path


def check_output_folder(flag: str, path: str | Path) -> Path:
    """`path` as a folder to write into (made later if missing, inside a folder that exists), or a `ConfigError`."""
    path = Path(path)
    where = f"{flag}: {path}"
    if path.exists() and not path.is_dir():
        raise ConfigError([f"{where}: is a file, not a folder; name a folder to write into"])
    if path.is_dir():
        if not os.access(path, os.W_OK | os.X_OK):
            raise ConfigError([f"{where}: cannot write in this folder (permission denied); choose another"])
        return path
    _check_folder(where, path.parent, hint="create it, or name a folder inside one that exists")
    return path


def _check_folder(where: str, folder: Path, hint: str = "create it first or choose another path") -> None:
    if not folder.exists():
        raise ConfigError([f"{where}: folder {folder} does not exist; {hint}"])
    if not folder.is_dir():
        raise ConfigError([f"{where}: {folder} is a file, not a folder"])
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ConfigError([f"{where}: cannot write in folder {folder} (permission denied); choose another path"])


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False

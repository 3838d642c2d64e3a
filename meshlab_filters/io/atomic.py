"""Atomic file output: write to a temporary file beside the target, then rename.

A run killed at any moment leaves either the old file or the new one, never a
half-written file, so a re-run can trust every file it finds.

Outputs get the permissions of any other new file: ``0o666`` less the umask
(``0o644`` under the usual umask 022), as :func:`open` gives. The temporary is
created with that mode by the kernel (``os.open(..., 0o666)``), so the umask is
never read or changed here (``os.umask`` sets it for every thread at once).
"""
from __future__ import annotations

import contextlib
import os
import secrets
from pathlib import Path

#: Mode asked for new files; the kernel removes the umask's bits (as for ``open(path, "w")``).
FILE_MODE = 0o666


def _new_temporary(directory: Path, prefix: str, suffix: str) -> str:
    """Create an empty file with a new random name in ``directory``; return its path.

    Unlike :func:`tempfile.mkstemp` (always mode ``0o600``) the file gets
    ``FILE_MODE`` less the process's umask, so the renamed output honours it.
    """
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    for _ in range(100):
        name = directory / f"{prefix}{secrets.token_hex(6)}{suffix}"
        try:
            fd = os.open(name, flags, FILE_MODE)
        except FileExistsError:
            continue
        os.close(fd)
        return str(name)
    raise FileExistsError(f"{directory}: no free temporary file name for {prefix}*{suffix}")


@contextlib.contextmanager
def atomic_path(path, *, suffix: str | None = None):
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    The temporary name keeps the target's extension (or ``suffix``) so that
    writers which choose the format by extension (pymeshlab, numpy) work.
    The yielded path is absolute (it does not depend on the working
    directory). On error the temporary file is removed and ``path`` is left
    untouched. The output's mode is ``0o666`` less the umask.
    """
    path = Path(path).absolute()
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix if suffix is None else suffix
    tmp = _new_temporary(path.parent, f".{path.stem}.", ".tmp" + suffix)
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path, text: str, *, encoding: str = "utf-8") -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text, encoding=encoding)


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)


def atomic_save_npy(path, array) -> None:
    """Save a numpy array to ``path`` (``.npy``) atomically."""
    import numpy as np

    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.save(fh, array, allow_pickle=False)


def remove_stale_temporaries(folder) -> int:
    """Delete temporaries left by a killed run in ``folder`` (recursively); return count."""
    n = 0
    for p in Path(folder).rglob(".*.tmp*"):
        if p.is_file():
            p.unlink()
            n += 1
    return n

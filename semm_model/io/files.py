"""Files from outside, read where they enter: only regular files (a device or a pipe such as /dev/zero or
/proc/self/fd/0 never ends), never more than the caller's bound, one sentence (the caller's error) when not."""

from __future__ import annotations

import os
import stat
from pathlib import Path

from ..errors import SEMMError


def read_regular(path, limit: int, error: type[SEMMError], what: str = "file", whole: bool = True) -> bytes:
    """The bytes of the regular file `path`: a longer file is refused (`whole`) or read to `limit` bytes only."""
    try:  # O_NONBLOCK: opening a FIFO with no writer would otherwise wait for ever
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except (OSError, ValueError) as exc:  # ValueError: a NUL in the path
        raise error(f"cannot read {path} ({getattr(exc, 'strerror', None) or exc}); check that the {what} is "
                    "there") from None
    with os.fdopen(fd, "rb") as f:
        info = os.fstat(f.fileno())
        if not stat.S_ISREG(info.st_mode):
            raise error(f"{path} is not a regular file (a device, pipe or folder); give a {what} on disk")
        if whole and info.st_size > limit:
            raise error(f"{path} holds {info.st_size} bytes, more than a {what} may ({limit}); is it the right file?")
        chunks, total = [], 0
        try:  # in pieces of its size (f.read(n) takes n bytes at once), 1 MB at a time where that is 0 (/proc)
            while total <= limit and (chunk := f.read(min(limit + 1 - total, max(info.st_size + 1 - total, 1 << 20)))):
                chunks.append(chunk)
                total += len(chunk)
        except OSError as exc:
            raise error(f"cannot read {path} ({exc.strerror})") from None
        data = b"".join(chunks)
    if whole and len(data) > limit:  # a file that grew, or a /proc file whose size reads as 0
        raise error(f"{path} holds more than the {limit} bytes a {what} may; is it the right file?")
    return data[:limit]


def inside(folder: Path, relative: str) -> Path | None:
    """`folder / relative` when it resolves (symlinks followed) to a file inside `folder`, else None: a
    file's references (a glTF buffer's URI) may not reach /etc/passwd or /proc."""
    if not relative or relative.startswith(("/", "\\")) or ":" in relative or "\0" in relative:
        return None  # an absolute path, a drive (C:), a scheme (file:, http:) or no path at all
    try:
        base = Path(folder).resolve()
        target = (base / relative).resolve()
    except (OSError, RuntimeError):  # a symlink loop, a name too long
        return None
    return target if target.is_relative_to(base) and target != base else None

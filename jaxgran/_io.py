"""Files that never half-exist: every file the package writes goes through :func:`atomic`."""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import tempfile


@contextlib.contextmanager
def atomic(path, mode="w", **open_kw):
    """Open a temporary file beside ``path`` for writing; on success flush it to disk and
    ``os.replace`` it onto ``path`` (atomic on POSIX), on any exception delete it. A write
    that fails or is killed half-way leaves the previous ``path`` as it was. The temporary
    name is short (:func:`temporary_prefix` + 8 random characters + ``.tmp``), so any name
    the folder allows for ``path`` works; errors name ``path``, not the temporary file. A
    ``path`` that is a symbolic link is written through: its target is replaced, the link
    stays."""
    path = os.fspath(path)
    if os.path.islink(path):  # write through a link (its target is the file meant), keep it
        path = os.path.realpath(path)
    folder = os.path.dirname(path) or "."
    if os.path.isdir(path):
        raise IsADirectoryError(errno.EISDIR, "is a directory, not a file", path)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=temporary_prefix(path), suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; an ordinary file is wanted
        with os.fdopen(fd, mode, **open_kw) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        try:
            os.replace(tmp, path)
        except OSError as err:  # named for the file asked for
            raise OSError(err.errno, err.strerror, path) from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def temporary_prefix(path) -> str:
    """``.jg`` + 8 hex digits of the target's name: :func:`atomic`'s temporary files for
    ``path`` start with it (short whatever the name, and findable after a killed write)."""
    name = os.path.basename(os.fspath(path))
    return ".jg" + hashlib.sha256(os.fsencode(name)).hexdigest()[:8]


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def check_writable(path, what):
    """Raise ``ValueError`` unless a file can be written at ``path`` (checked before a long
    computation, so that it does not fail only at the end)."""
    path = os.fspath(path)
    if not path:
        raise ValueError(f"{what}: the path is empty")
    if os.path.isdir(path):
        raise ValueError(f"{what}: {path!r} is a directory, not a file")
    folder = os.path.dirname(path) or "."
    if not os.path.isdir(folder):
        raise ValueError(f"{what}: the folder {folder!r} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ValueError(f"{what}: the folder {folder!r} is not writable")
    if os.path.exists(path) and not os.access(path, os.W_OK):
        raise ValueError(f"{what}: {path!r} is not writable")
    name = os.path.basename(path)
    try:
        limit = os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        limit = 255
    if len(os.fsencode(name)) > limit:
        raise ValueError(
            f"{what}: the file name is {len(os.fsencode(name))} bytes, more than the "
            f"{limit} its folder allows"
        )

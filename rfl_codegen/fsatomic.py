"""Writes that are all or nothing: single files (figures, reports) and whole folders (C packages).

A file is written to a temporary sibling and renamed over its target.  A folder
is built complete as a hidden sibling ``.<name>.rfl-new-XXXX`` and swapped in
with one ``renameat2(RENAME_EXCHANGE)`` (Linux, through libc); where that call
is missing or the file system refuses it, the old folder is first renamed
aside to ``.<name>.rfl-old-XXXX`` and the new one renamed in, and a run killed
between those two renames is repaired by :func:`recover_folder` on the next
run.  Imports nothing of rfl_codegen but the errors.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

from .errors import RflError

_AT_FDCWD = -100
_RENAME_EXCHANGE = 2
NEW_TAG, OLD_TAG = ".rfl-new-", ".rfl-old-"


def _libc_renameat2():
    if os.environ.get("RFL_NO_RENAME_EXCHANGE") == "1":  # the tests' switch to the portable fallback
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


def exchange(a: str | Path, b: str | Path) -> bool:
    """Swap the paths ``a`` and ``b`` atomically; False if this platform or file system cannot."""
    fn = _libc_renameat2()
    if fn is None:
        return False
    if fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV):
        return False
    raise OSError(err, os.strerror(err), str(b))


def fsync_dir(path: str | Path) -> None:
    """Make a folder's entries durable (no-op where folders cannot be opened)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _oserror(what: str, path, exc: OSError) -> RflError:
    return RflError(f"{what}: cannot write {path}: {exc.strerror or exc}")


def write_bytes(path: str | Path, data: bytes, what: str = "write") -> Path:
    """Write ``data`` to ``path`` through a temporary sibling renamed over it (readers see the old
    file or the new one).  A failure raises RflError naming ``what`` (e.g. ``--out``) and the path."""
    return write_with(path, lambda fh: fh.write(data), what)


def write_with(path: str | Path, writer, what: str = "write") -> Path:
    """Like :func:`write_bytes`, with ``writer(binary_file)`` producing the content (e.g. savefig)."""
    path = Path(path)
    if path.is_dir():
        raise RflError(f"{what}: {path} is a folder")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise _oserror(what, path, exc) from None
    try:
        with os.fdopen(fd, "wb") as fh:
            writer(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except OSError as exc:
        _unlink(tmp)
        raise _oserror(what, path, exc) from None
    except BaseException:
        _unlink(tmp)
        raise
    fsync_dir(path.parent)
    return path


def savefig(fig, path: str | Path, what: str = "--plot", **kw) -> Path:
    """``fig.savefig`` through :func:`write_with`; the format is the file name's suffix."""
    fmt = Path(path).suffix.lstrip(".").lower()
    return write_with(path, lambda fh: fig.savefig(fh, format=fmt, **kw), what)


def writable_file(path: str | Path, what: str, suffixes: tuple[str, ...] | None = None) -> Path:
    """Check, before any work, that ``path`` can be written as a file; RflError in one line if not."""
    path = Path(path)
    if suffixes is not None and path.suffix.lstrip(".").lower() not in suffixes:
        raise RflError(f"{what}: {path} must end in one of .{', .'.join(suffixes)}")
    if path.is_dir():
        raise RflError(f"{what}: {path} is a folder; give a file name")
    parent = path.parent
    if not parent.is_dir():
        raise RflError(f"{what}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise RflError(f"{what}: folder {parent} is not writable")
    if path.exists() and not os.access(path, os.W_OK):
        raise RflError(f"{what}: {path} is not writable")
    return path


def writable_folder(path: str | Path, what: str) -> Path:
    """Create ``path`` if needed and check it is a writable folder; RflError in one line if not."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise RflError(f"{what}: {path} exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RflError(f"{what}: cannot create {path}: {exc.strerror or exc}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise RflError(f"{what}: folder {path} is not writable")
    return path


def _unlink(p) -> None:
    try:
        os.unlink(p)
    except FileNotFoundError:
        pass


def leftovers(target: str | Path) -> list[Path]:
    """The temporary siblings of folder ``target`` that an interrupted :func:`replace_folder` left."""
    target = Path(target)
    if not target.parent.is_dir():
        return []
    return sorted(p for p in target.parent.iterdir()
                  if p.name.startswith(f".{target.name}{NEW_TAG}") or p.name.startswith(f".{target.name}{OLD_TAG}"))


def recover_folder(target: str | Path) -> list[Path]:
    """Repair what an interrupted :func:`replace_folder` left beside ``target`` (call it under the lock).

    If ``target`` is missing and a renamed-aside old folder exists (the fallback was killed between
    its two renames), the old folder is put back; every other leftover is removed.  Returns the
    leftovers found.
    """
    target = Path(target)
    found = leftovers(target)
    if not target.exists():
        olds = [p for p in found if OLD_TAG in p.name]
        if olds:
            os.rename(olds[-1], target)
    for p in found:
        if p.exists():
            shutil.rmtree(p, ignore_errors=True)
    return found


def new_folder(target: str | Path) -> Path:
    """A fresh hidden sibling of ``target`` to build its replacement in."""
    target = Path(target)
    return Path(tempfile.mkdtemp(prefix=f".{target.name}{NEW_TAG}", dir=target.parent))


def replace_folder(staged: str | Path, target: str | Path) -> None:
    """Put the complete folder ``staged`` at ``target``, atomically where the platform allows.

    Readers see the old folder or the new one at every instant (Linux ``RENAME_EXCHANGE``, or no
    old folder at all); with the fallback there is an instant with no folder at ``target``, which
    :func:`recover_folder` repairs (old folder back) if the run dies there.
    """
    staged, target = Path(staged), Path(target)
    fsync_dir(staged)
    if not target.exists():
        os.rename(staged, target)
    elif exchange(staged, target):
        shutil.rmtree(staged)  # now the old package
    else:
        aside = Path(tempfile.mkdtemp(prefix=f".{target.name}{OLD_TAG}", dir=target.parent))
        os.rmdir(aside)
        os.rename(target, aside)
        os.rename(staged, target)
        shutil.rmtree(aside)
    fsync_dir(target.parent)


@contextmanager
def folder_lock(target: str | Path, what: str = "--out"):
    """Hold an exclusive lock on ``.<target>.lock`` beside ``target``; a second holder is refused
    with one line (RflError).  Where ``fcntl`` is missing (Windows) nothing is locked."""
    target = Path(target)
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    lock = target.parent / f".{target.name}.lock"
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise _oserror(what, lock, exc) from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise RflError(f"{what}: another rfl-codegen is writing {target} (lock {lock}); "
                           "run one generate at a time into one folder") from None
        yield
    finally:
        os.close(fd)


__all__ = ["exchange", "folder_lock", "leftovers", "new_folder", "recover_folder", "replace_folder", "savefig",
           "writable_file", "writable_folder", "write_bytes", "write_with"]

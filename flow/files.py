"""Writing files: the one atomic writer of every output, the inputs a run never writes, group commits.

Every file meshmark writes goes through :func:`write_file` (or :func:`write_files` for several at once):

* the content goes to a hidden temporary file in the target's own folder
  (``.<name>.mm<host>-<pid>-<random>.tmp``), is flushed and ``fsync``-ed, then renamed into place with
  ``os.replace`` (or hard-linked, when the target must not exist, so a file that appeared meanwhile is never
  clobbered): a reader sees the old file or the new one, never half of one;
* an existing target is replaced only with ``force`` (``--force`` on the command line);
* new files get mode ``0o644`` minus the umask, whatever wrote them (meshes, records, ``.mmz``, reports);
* a path that is an input of the run is never written, with or without ``force``: inputs are compared by
  resolved path and by file identity (device and inode, so hard links and symbolic links count too);
* errors name the target file, never its temporary file, and leave nothing behind.

A run's inputs are a :class:`RunInputs` set kept by the run context (``context.register_input``); while a
stage runs, the engine makes them the *active* inputs (:func:`protecting`), which every write checks even
when the caller does not pass them.

:func:`write_group` makes several writes one commit: inside the block each write is checked and staged as
a temporary file; at the end all are renamed together, and on any failure none is left (files replaced
under ``force`` get their old content back). :func:`check_outputs` checks a set of outputs up front
(extension, folder, writability, inputs, existence) so a command refuses before doing any work.

A process killed with ``kill -9`` leaves its temporary files behind; :func:`remove_stale_temporaries`
removes the ones of meshmark processes of this host that are no longer running.

This module knows nothing about meshes.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import hashlib
import io
import os
import re
import secrets
import socket
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, BinaryIO

__all__ = [
    "FILE_MODE",
    "RunInputs",
    "protecting",
    "check_output",
    "check_outputs",
    "write_file",
    "write_files",
    "write_group",
    "atomic_open",
    "is_temporary",
    "remove_stale_temporaries",
    "process_alive",
    "HOST_TAG",
]

FILE_MODE = 0o644  # minus the umask: the mode of every file meshmark writes
HOST_TAG = hashlib.sha256(socket.gethostname().encode()).hexdigest()[:6]
_NAME_KEEP = 100  # characters of the target's name kept in its temporary file's name (255-byte limit)
_TEMPORARY = re.compile(r"^\.(?P<name>.*)\.mm(?P<host>[0-9a-f]{6})-(?P<pid>\d+)-[0-9a-f]{8}\.tmp$")

Content = bytes | bytearray | memoryview | str | Callable[[BinaryIO], Any]


class RunInputs:
    """The files a run reads; no write of the run may touch them, even with ``force``.

    Paths are kept resolved (symbolic links followed) together with their file identity
    ``(st_dev, st_ino)`` when they exist, so another name of the same file (a hard link, a relative
    path, a symbolic link) is recognised too. Picklable (it travels to workers with the run settings).
    """

    def __init__(self, paths: Iterable[str | os.PathLike] = ()):
        self._paths: set[str] = set()
        self._ids: set[tuple[int, int]] = set()
        for p in paths:
            self.add(p)

    def add(self, path: str | os.PathLike) -> Path:
        """Register *path* as an input; returns its resolved form."""
        resolved = os.path.realpath(os.path.expanduser(os.fspath(path)))
        self._paths.add(resolved)
        try:
            st = os.stat(resolved)
        except OSError:
            pass
        else:
            self._ids.add((st.st_dev, st.st_ino))
        return Path(resolved)

    def __contains__(self, path) -> bool:
        if path is None:
            return False
        resolved = os.path.realpath(os.path.expanduser(os.fspath(path)))
        if resolved in self._paths:
            return True
        if not self._ids:
            return False
        try:
            st = os.stat(resolved)
        except OSError:
            return False
        return (st.st_dev, st.st_ino) in self._ids

    def __iter__(self) -> Iterator[Path]:
        return (Path(p) for p in sorted(self._paths))

    def __len__(self) -> int:
        return len(self._paths)

    def __repr__(self) -> str:
        return f"RunInputs({sorted(self._paths)!r})"


_ACTIVE_INPUTS: contextvars.ContextVar[RunInputs | None] = contextvars.ContextVar("meshmark_inputs", default=None)
_ACTIVE_GROUP: contextvars.ContextVar[_Group | None] = contextvars.ContextVar("meshmark_write_group", default=None)


@contextlib.contextmanager
def protecting(inputs: RunInputs) -> Iterator[RunInputs]:
    """Make *inputs* the active inputs of this thread: every write inside the block refuses them."""
    token = _ACTIVE_INPUTS.set(inputs)
    try:
        yield inputs
    finally:
        _ACTIVE_INPUTS.reset(token)


def _is_input(path: Path, inputs) -> bool:
    active = _ACTIVE_INPUTS.get()
    if active is not None and path in active:
        return True
    if isinstance(inputs, RunInputs):
        return path in inputs
    others = [p for p in (inputs or ()) if p is not None and str(p) != ""]
    return bool(others) and path in RunInputs(others)


def check_output(path: str | os.PathLike, *, force: bool = False, inputs=(),
                 suffixes: Iterable[str] | None = None) -> Path:
    """Check that *path* may be written, before anything is written.

    Parameters
    ----------
    path : str or path-like
        The target file.
    force : bool
        An existing target may be replaced.
    inputs : RunInputs or iterable of path
        Files of the run that must never be written (the active inputs are checked too).
    suffixes : iterable of str, optional
        Accepted endings of the file name (``".ply"``, ``".obj.gz"``; any case).

    Returns
    -------
    Path
        *path*.

    Raises
    ------
    ValueError
        The name does not end in one of *suffixes*.
    FileExistsError
        *path* is an input of the run (even with *force*), exists and *force* is false, or is a folder.
    FileNotFoundError, PermissionError
        Its folder does not exist; the folder or an existing target is not writable.
    """
    path = Path(path)
    if suffixes is not None:
        suffixes = tuple(suffixes)
        if not any(path.name.lower().endswith(s.lower()) for s in suffixes):
            raise ValueError(f"cannot write {str(path)!r}: unknown extension {path.suffix or '(none)'!r}; expected "
                             f"a name ending in {', '.join(suffixes)}")
    if _is_input(path, inputs):
        raise FileExistsError(f"refusing to overwrite the input {str(path)!r}: it is an input of this run, never "
                              f"written even with --force; choose another output")
    if path.is_dir():
        raise FileExistsError(f"refusing to write {str(path)!r}: it is a directory; choose a file name")
    folder = path.parent
    if not folder.is_dir():
        raise FileNotFoundError(f"cannot write {str(path)!r}: its folder {str(folder)!r} does not "
                                f"exist; create it first or choose another output")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise PermissionError(f"cannot write {str(path)!r}: its folder {str(folder)!r} is not "
                              f"writable; choose another output")
    if os.path.lexists(path):
        if not force:
            raise _exists(path)
        if not os.access(path, os.W_OK):
            raise PermissionError(f"refusing to replace {str(path)!r}: it is read-only; make it "
                                  f"writable or choose another output")
    return path


def check_outputs(paths: Iterable[str | os.PathLike | None], *, force: bool = False, inputs=(),
                  suffixes: dict | None = None) -> list[Path]:
    """:func:`check_output` for several files that are written together; also refuses one file named twice.

    Parameters
    ----------
    paths : iterable of path or None
        The targets (``None`` entries are skipped).
    force, inputs
        As :func:`check_output`.
    suffixes : dict, optional
        ``{index: accepted endings}`` for the targets whose extension matters.

    Returns
    -------
    list of Path
    """
    out: list[Path] = []
    seen: dict[str, Path] = {}
    for i, p in enumerate(paths):
        if p is None:
            continue
        checked = check_output(p, force=force, inputs=inputs, suffixes=(suffixes or {}).get(i))
        key = os.path.realpath(checked)
        if key in seen:
            raise ValueError(f"{str(checked)!r} is named for two outputs ({str(seen[key])!r}); give each its own "
                             f"file")
        seen[key] = checked
        out.append(checked)
    return out


@dataclasses.dataclass
class _Staged:
    """A checked target and its written, synced temporary file."""

    target: Path
    temporary: str
    force: bool
    backup: str | None = None
    committed: bool = False


class _Group:
    """Staged writes committed together: all renamed into place, or none."""

    def __init__(self):
        self.staged: list[_Staged] = []

    def add(self, staged: _Staged) -> None:
        key = os.path.realpath(staged.target)
        if any(os.path.realpath(s.target) == key for s in self.staged):
            _remove(staged.temporary)
            raise ValueError(f"{str(staged.target)!r} is written twice in one group; give each output its own file")
        self.staged.append(staged)

    def abort(self) -> None:
        for s in self.staged:
            _remove(s.temporary)
        self.staged.clear()

    def commit(self) -> None:
        try:
            for s in self.staged:
                _commit_one(s)
        except BaseException:
            self._roll_back()
            raise
        for s in self.staged:
            if s.backup:
                _remove(s.backup)
        self.staged.clear()

    def _roll_back(self) -> None:
        for s in self.staged:
            if s.committed:
                with contextlib.suppress(OSError):
                    if s.backup:
                        os.replace(s.backup, s.target)
                        s.backup = None
                    else:
                        os.unlink(s.target)
            _remove(s.temporary)
            if s.backup:
                _remove(s.backup)
        self.staged.clear()


@contextlib.contextmanager
def write_group() -> Iterator[None]:
    """Commit every :func:`write_file` inside the block together: all files, or none of them.

    Each write is checked and written to its temporary file as it comes; at the end of the block all
    are renamed into place. An exception in the block, or a failing rename, removes what was staged
    and puts back files that had been replaced. A group inside a group joins it (one commit, at the
    end of the outermost block).
    """
    if _ACTIVE_GROUP.get() is not None:
        yield
        return
    group = _Group()
    token = _ACTIVE_GROUP.set(group)
    try:
        yield
    except BaseException:
        _ACTIVE_GROUP.reset(token)
        group.abort()
        raise
    _ACTIVE_GROUP.reset(token)
    group.commit()


def write_file(path: str | os.PathLike, content: Content, *, force: bool = False, inputs=(),
               encoding: str = "utf-8") -> Path:
    """Write one file atomically (see the module's description).

    Parameters
    ----------
    path : str or path-like
        The target; its folder must exist.
    content : bytes, str or callable
        The data (``str`` is encoded with *encoding*), or ``write(binary_file)`` producing it.
    force : bool
        Replace an existing target.
    inputs : RunInputs or iterable of path
        Files never written, even with *force* (the active inputs of the run are refused as well).
    encoding : str
        For ``str`` content.

    Returns
    -------
    Path
        *path* (inside :func:`write_group`: staged, renamed at the end of the block).

    Raises
    ------
    FileExistsError, FileNotFoundError, PermissionError
        As :func:`check_output`.
    OSError
        Writing failed (the message names *path*); nothing is left behind.
    """
    path = check_output(path, force=force, inputs=inputs)
    staged = _Staged(path, _write_temporary(path, content, encoding), force)
    group = _ACTIVE_GROUP.get()
    if group is not None:
        group.add(staged)
        return path
    single = _Group()
    single.add(staged)
    single.commit()
    return path


def write_files(contents: Iterable[tuple[str | os.PathLike, Content]], *, force: bool = False, inputs=(),
                suffixes: dict | None = None) -> list[Path]:
    """Write several files as one commit: every target is checked first, then all are written, or none.

    Parameters
    ----------
    contents : iterable of (path, content)
        Targets and their content (as :func:`write_file`).
    force, inputs
        As :func:`write_file`.
    suffixes : dict, optional
        ``{index: accepted endings}``, as :func:`check_outputs`.

    Returns
    -------
    list of Path
    """
    contents = list(contents)
    check_outputs([p for p, _ in contents], force=force, inputs=inputs, suffixes=suffixes)
    with write_group():
        return [write_file(p, c, force=force, inputs=inputs) for p, c in contents]


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", *, force: bool = False, inputs=(),
                encoding: str = "utf-8", newline: str | None = None) -> Iterator[io.StringIO | io.BytesIO]:
    """``with atomic_open(path) as fh:`` in place of ``open(path, "w")``, through :func:`write_file`.

    The content is collected in memory and the file appears, complete, when the block ends without an
    error (nothing is written otherwise). For small text outputs: tables, reports.

    Parameters
    ----------
    path : str or path-like
    mode : {"w", "wb"}
    force, inputs
        As :func:`write_file`.
    encoding : str
        Text mode.
    newline : str, optional
        Text mode, as :class:`io.StringIO` (``""`` for the csv module).
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open writes whole files: expected mode 'w' or 'wb', got {mode!r}")
    check_output(path, force=force, inputs=inputs)
    buffer = io.BytesIO() if mode == "wb" else io.StringIO(newline=newline)
    yield buffer
    write_file(path, buffer.getvalue(), force=force, inputs=inputs, encoding=encoding)


def _write_temporary(path: Path, content: Content, encoding: str) -> str:
    name = f".{path.name[:_NAME_KEEP]}.mm{HOST_TAG}-{os.getpid()}-{secrets.token_hex(4)}.tmp"
    tmp = str(path.parent / name)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(tmp, flags, FILE_MODE)
    except OSError as exc:
        raise _naming(exc, path) from None
    try:
        with os.fdopen(fd, "wb") as fh:
            if callable(content):
                content(fh)
            else:
                fh.write(content.encode(encoding) if isinstance(content, str) else content)
            fh.flush()
            os.fsync(fh.fileno())
    except OSError as exc:
        _remove(tmp)
        raise _naming(exc, path) from None
    except BaseException:
        _remove(tmp)
        raise
    return tmp


def _commit_one(s: _Staged) -> None:
    try:
        if s.force:
            if os.path.lexists(s.target):
                s.backup = _backup(s.target)
            os.replace(s.temporary, s.target)
        else:
            try:
                os.link(s.temporary, s.target)  # fails if the target appeared meanwhile: never clobbers
            except FileExistsError:
                raise _exists(s.target) from None
            except OSError:  # a file system without hard links
                if os.path.lexists(s.target):
                    raise _exists(s.target) from None
                os.replace(s.temporary, s.target)
            else:
                os.unlink(s.temporary)
    except OSError as exc:
        raise _naming(exc, s.target) from None
    s.committed = True


def _exists(path: Path) -> FileExistsError:
    return FileExistsError(f"refusing to overwrite existing file {str(path)!r}: it exists; pass --force "
                           f"(force=True in Python) to replace it, or choose another output")


def _backup(target: Path) -> str | None:
    """A hard link to the file about to be replaced, so a failed group can put it back."""
    name = f".{target.name[:_NAME_KEEP]}.mm{HOST_TAG}-{os.getpid()}-{secrets.token_hex(4)}.tmp"
    backup = str(target.parent / name)
    try:
        os.link(target, backup)
    except OSError:
        return None  # no hard links here: the replaced file cannot be restored, the rest still holds
    return backup


def _naming(exc: OSError, target: Path) -> OSError:
    """The same error, naming the target instead of a temporary file."""
    if exc.errno is None:
        return exc
    text = exc.strerror or str(exc)
    if exc.filename is not None and _TEMPORARY.match(Path(str(exc.filename)).name) is None and \
            Path(str(exc.filename)) != target:
        text = f"{text} ({exc.filename})"
    return type(exc)(exc.errno, f"cannot write {str(target)!r}: {text}")


def _remove(path: str | None) -> None:
    if path:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)


def is_temporary(name: str) -> bool:
    """Whether *name* is the name of a temporary file of this writer."""
    return _TEMPORARY.match(name) is not None


def process_alive(pid: int) -> bool:
    """Whether process *pid* of this host is running."""
    if pid <= 0:
        return False
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's process
    except OSError:
        return True  # cannot tell: keep its files
    return True


def remove_stale_temporaries(folder: str | os.PathLike, *, recursive: bool = False,
                             name: str | None = None) -> list[Path]:
    """Remove the temporary files that meshmark processes of this host left when they were killed.

    Only names of this writer's pattern count, and only when the process that made them is gone
    (files of running processes and of other hosts are kept).

    Parameters
    ----------
    folder : path
        Where to look.
    recursive : bool
        Also below it.
    name : str, optional
        Only the temporaries of this target file name.

    Returns
    -------
    list of Path
        The files removed.
    """
    folder = Path(folder)
    removed: list[Path] = []
    if not folder.is_dir():
        return removed
    candidates = folder.rglob(".*.tmp") if recursive else folder.glob(".*.tmp")
    for p in candidates:
        m = _TEMPORARY.match(p.name)
        if m is None or m["host"] != HOST_TAG or process_alive(int(m["pid"])):
            continue
        if name is not None and m["name"] != name[:_NAME_KEEP]:
            continue
        with contextlib.suppress(FileNotFoundError, IsADirectoryError, PermissionError):
            p.unlink()
            removed.append(p)
    return removed

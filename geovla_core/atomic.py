"""Outputs that become readable only when complete: the one mechanism every geovla writer uses.

* :class:`AtomicDir` builds a directory output (scene dataset, Geo-QA dataset, feature cache, results
  folder) in a hidden temporary sibling ``.NAME.partial-XXXX`` that holds an :data:`INCOMPLETE`
  marker; :meth:`AtomicDir.commit` removes the marker and renames the sibling into place. An error or
  Ctrl-C removes the sibling, so the target is either the old content, or the new, complete content.
* ``overwrite=True`` moves the old content away with one rename before the new one is renamed in, then
  deletes it: nothing of the old output survives (no stale images beside fewer records). Only a
  directory that holds one of the writer's own files (``owned``) is replaced; a directory with other
  files is refused, so ``--out .`` can never delete a user's folder.
* :func:`atomic_write_text` / :func:`atomic_file` do the same for one file (temporary sibling + rename).
* Readers call :func:`check_complete`, which refuses a directory still carrying the marker (a
  build killed with SIGKILL, or a reader pointed at the temporary sibling), naming what is missing.
* A writer killed with SIGKILL leaves its hidden sibling behind. Each sibling's name carries its writer
  (``.NAME.partial-<host>-<pid>-<start>-<random>``: host name, process id, the process's start time where
  the system tells it), so the next build of the same output removes the siblings of dead writers
  (:func:`remove_stale_partials`): on this host, a writer whose process is gone (or whose pid now belongs
  to a process started at another time) is dead; a live writer's sibling is never touched. Siblings of
  writers on another host, and unnamed ones of older geovla versions, are removed only once older than
  :data:`STALE_PARTIAL_AGE_S` (7 days).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import socket
import time
import uuid
from pathlib import Path
from typing import IO, Iterator, Sequence

from .errors import DatasetError, OutputError

__all__ = ["INCOMPLETE", "IMAGE_SUFFIXES", "STALE_PARTIAL_AGE_S", "AtomicDir", "atomic_dir", "atomic_file",
           "atomic_write_text", "check_complete", "check_output_file", "prepare_target", "remove_stale_partials"]

INCOMPLETE = ".geovla-incomplete"
#: a sibling whose writer cannot be checked (another host, an unnamed one) is stale after this long
STALE_PARTIAL_AGE_S = 7 * 24 * 3600.0


def _start_time(pid: int) -> str:
    """The process's start time in clock ticks since boot (Linux ``/proc``), ``"0"`` where unknown."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return fh.read().rsplit(b")", 1)[1].split()[19].decode()
    except (OSError, IndexError):
        return "0"


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9.]", "_", socket.gethostname()) or "host"


def _writer_tag() -> str:
    """``<host>-<pid>-<start time>-<random>``: who writes a temporary sibling (see :func:`remove_stale_partials`)."""
    pid = os.getpid()
    return f"{_host()}-{pid}-{_start_time(pid)}-{uuid.uuid4().hex[:8]}"


def _writer_alive(pid: int, start: str) -> bool:
    """Whether process ``pid`` of this host, started at ``start`` (``"0"``: not known), still runs."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: it exists
        pass
    now = _start_time(pid)
    return start == "0" or now == "0" or now == start  # another start time: the pid was reused


def remove_stale_partials(target: str | Path, kinds: Sequence[str] = ("partial", "old")) -> list[Path]:
    """Remove the hidden siblings of ``target`` (``.NAME.partial-*``, and ``.NAME.old-*`` once ``target``
    exists again) that writers killed before they finished left behind; returns what was removed.

    Removed: a sibling of a dead writer of this host; one of another host, or without a writer in its name
    (older geovla), when older than :data:`STALE_PARTIAL_AGE_S`. Kept: every sibling of a live writer."""
    target = Path(target)
    parent, name = target.parent, re.escape(target.name)
    tagged = re.compile(rf"\.{name}\.({'|'.join(kinds)})-([A-Za-z0-9._]+)-(\d+)-(\d+)-[0-9a-f]{{8}}")
    unnamed = re.compile(rf"\.{name}\.({'|'.join(kinds)})-[0-9a-f]{{8}}")
    try:
        entries = list(os.scandir(parent))
    except OSError:
        return []
    host, removed = _host(), []
    for entry in entries:
        m, legacy = tagged.fullmatch(entry.name), unnamed.fullmatch(entry.name)
        if not (m or legacy):
            continue
        kind = (m or legacy).group(1)
        if kind == "old" and not target.exists():
            continue  # the interrupted replacement's only copy of the earlier output: keep it
        if m and m.group(2) == host:
            stale = not _writer_alive(int(m.group(3)), m.group(4))
        else:
            try:
                stale = time.time() - entry.stat(follow_symlinks=False).st_mtime > STALE_PARTIAL_AGE_S
            except OSError:
                continue
        if not stale:
            continue
        path = Path(entry.path)
        if entry.is_dir(follow_symlinks=False):
            shutil.rmtree(path, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                path.unlink()
        if not os.path.lexists(path):
            removed.append(path)
    return removed


def prepare_target(target: str | Path, *, overwrite: bool, owned: Sequence[str], what: str) -> bool:
    """Check that ``target`` may be written; True when it holds an earlier output that will be replaced.

    Call it before expensive work so a refused target fails fast."""
    target = Path(target)
    if not target.exists():
        return False
    if not target.is_dir():
        raise OutputError(f"{target}: exists and is not a directory")
    entries = [p.name for p in target.iterdir()]
    if not entries:
        return False
    ours = [n for n in entries if n in owned]
    if not ours:
        raise OutputError(f"{target}: holds other files ({', '.join(sorted(entries)[:3])}"
                          f"{', ...' if len(entries) > 3 else ''}), not a {what}; choose a new or empty directory")
    if not overwrite:
        raise OutputError(f"{target}: already holds a {what} (pass --overwrite to replace it)")
    return True


class AtomicDir:
    """A directory output built in a temporary sibling and renamed into place by :meth:`commit`."""

    def __init__(self, target: str | Path, *, overwrite: bool = False, owned: Sequence[str] = (),
                 what: str = "output") -> None:
        self.target = Path(target)
        self.what = what
        self.replaces = prepare_target(self.target, overwrite=overwrite, owned=owned, what=what)
        try:
            self.target.parent.mkdir(parents=True, exist_ok=True)
            remove_stale_partials(self.target)
            self.path = self.target.parent / f".{self.target.name}.partial-{_writer_tag()}"
            self.path.mkdir()
            (self.path / INCOMPLETE).write_text(f"an unfinished {what}; it is removed when the build ends\n")
        except OSError as exc:
            raise OutputError(f"{self.target}: cannot create the {what} ({exc.strerror or exc})") from None
        self.done = False

    def commit(self) -> Path:
        """Mark complete and move into place (replacing an earlier output atomically); returns the target."""
        if self.done:
            return self.target
        (self.path / INCOMPLETE).unlink()
        old = None
        if self.target.exists():
            if self.target.is_dir() and not any(self.target.iterdir()):
                self.target.rmdir()
            else:
                old = self.target.parent / f".{self.target.name}.old-{_writer_tag()}"
                os.replace(self.target, old)
        try:
            os.replace(self.path, self.target)
        except BaseException:
            if old is not None:
                os.replace(old, self.target)
            raise
        self.done = True
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return self.target

    def abort(self) -> None:
        """Remove the temporary sibling (the target is left as it was)."""
        if not self.done:
            shutil.rmtree(self.path, ignore_errors=True)
            self.done = True

    def __enter__(self) -> "AtomicDir":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.abort()


@contextlib.contextmanager
def atomic_dir(target: str | Path, *, overwrite: bool = False, owned: Sequence[str] = (),
               what: str = "output") -> Iterator[Path]:
    """``with atomic_dir(out, ...) as tmp:`` write under ``tmp``; it becomes ``out`` when the block ends."""
    with AtomicDir(target, overwrite=overwrite, owned=owned, what=what) as d:
        yield d.path


@contextlib.contextmanager
def atomic_file(path: str | Path, mode: str = "w", **kwargs) -> Iterator[IO]:
    """Open a temporary sibling of ``path``; it replaces ``path`` only when the block ends without error."""
    path = Path(path)
    remove_stale_partials(path, ("partial",))
    tmp = path.with_name(f".{path.name}.partial-{_writer_tag()}")
    try:
        fh = open(tmp, mode, **kwargs)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc.strerror or exc})") from None
    try:
        with fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str, encoding: str = "utf-8") -> None:
    with atomic_file(path, "w", encoding=encoding) as fh:
        fh.write(text)


def check_complete(root: str | Path, what: str) -> None:
    """Refuse a directory that an unfinished (interrupted or still running) build left behind."""
    root = Path(root)
    if (root / INCOMPLETE).exists():
        raise DatasetError(f"{root}: incomplete {what} (its build was interrupted or is still running; "
                           f"rebuild it)")


IMAGE_SUFFIXES = (".png", ".svg", ".pdf", ".jpg", ".jpeg", ".tif", ".tiff", ".webp", ".eps", ".ps", ".svgz")


def check_output_file(path: str | Path, suffixes: Sequence[str] | None = None, what: str = "output file") -> Path:
    """Fail fast, in one sentence, for an output file that cannot be written: a directory, an unknown
    suffix (``suffixes``, e.g. :data:`IMAGE_SUFFIXES`), or a parent folder that cannot be created."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a directory; give a file name for the {what}")
    if suffixes is not None and path.suffix.lower() not in suffixes:
        raise OutputError(f"{path}: unknown {what} type {path.suffix or '(no suffix)'!r}; "
                          f"use one of {', '.join(s.lstrip('.') for s in suffixes)}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{path}: cannot create its folder {path.parent} ({exc.strerror or exc})") from None
    if not os.access(path.parent, os.W_OK):
        raise OutputError(f"{path}: folder {path.parent} is not writable")
    return path

"""The reports folder of `python -m validate`: written only where the harness owns it.

* **Ownership.** The harness writes into a reports folder that is missing, empty, or holds its
  marker file `MARKER` (a JSON manifest of the files it wrote there) and nothing but those
  files and `CARRY_OVER`. Anything else (a folder of the user's files, a checkout, a regular
  file, a place it cannot write) is refused with an `InputError` before any file is touched.
* **Atomic swap.** A report is written into a staging sibling ``.NAME.tripteron-rps-new-*``
  (marked at creation), completed (the files of `CARRY_OVER` copied over from the old report,
  the manifest written last) and then exchanged with the reports folder in one system call
  (Linux ``renameat2(RENAME_EXCHANGE)``); the old report, now under the staging name, is
  removed. Where the filesystem cannot exchange, two renames do it (folder ->
  ``.NAME.tripteron-rps-old-*``, staging -> folder), and a crash between them is repaired at
  the next start (`recover`): the old report is renamed back. A process killed at any instant
  thus leaves the old report or the new one, never a mix, and the next run removes its own
  leftovers (hidden siblings of that name pattern that are empty or hold the marker).
* **One writer.** A run holds an exclusive ``fcntl.flock`` on ``.NAME.tripteron-rps.lock`` in the
  parent folder from start to end; a second run on the same folder is refused at once.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import json
import os
import secrets
import shutil
from pathlib import Path

from tripteron_rps.errors import InputError

MARKER = ".tripteron-rps-report"
#: Files of the harness that a validate run does not regenerate (`make bench` writes bench.md):
#: copied from the old report into the new one.
CARRY_OVER = ("bench.md",)
TAG = "tripteron-rps"
_AT_FDCWD = -100
_RENAME_EXCHANGE = 2


def _exchange(a, b):
    """Swap two paths atomically (Linux renameat2); False where the system cannot."""
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (AttributeError, OSError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def read_manifest(folder):
    """The files listed by the marker of `folder` (relative POSIX paths), or None."""
    try:
        data = json.loads((Path(folder) / MARKER).read_text(encoding="utf-8"))
        files = data["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return {f for f in files if isinstance(f, str)}


def _files(folder):
    """Every entry below `folder` that is not a directory, as relative POSIX paths."""
    out = []
    for root, dirs, names in os.walk(folder):
        rel = Path(root).relative_to(folder)
        out += [(rel / n).as_posix() for n in names]
        out += [(rel / d).as_posix() for d in dirs if os.path.islink(os.path.join(root, d))]
    return sorted(out)


def _remove(folder):
    """Delete a folder of the harness, its marker last (a kill midway leaves it marked)."""
    for entry in Path(folder).iterdir():
        if entry.name == MARKER:
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()
    (Path(folder) / MARKER).unlink(missing_ok=True)
    os.rmdir(folder)


class ReportsFolder:
    """A reports folder the harness may write (see the module docstring).

    Args:
        path: the folder (`--reports`); symbolic links are resolved, so a link to a folder
            keeps pointing at the new report.
    """

    def __init__(self, path):
        self.given = Path(path)
        self.path = Path(os.path.realpath(path))
        self.parent = self.path.parent
        self.prefix = f".{self.path.name}.{TAG}-"
        self.staging = None
        self._lock = None

    def _error(self, message):
        return InputError(message, file=str(self.given))

    def check(self):
        """Refuse a folder the harness does not own (`InputError`); nothing is touched."""
        p = self.path
        if p == self.parent:
            raise self._error("the file-system root cannot be a reports folder")
        if not p.exists():
            return
        if not p.is_dir():
            raise self._error("exists and is not a folder; name a new or empty folder")
        if not os.access(p, os.W_OK | os.X_OK):
            raise self._error("cannot write in this folder")
        files = _files(p)
        if not files and not any(p.iterdir()):
            return
        manifest = read_manifest(p)
        if manifest is None:
            shown = ", ".join(sorted(os.listdir(p))[:3])
            raise self._error(f"not a reports folder of tripteron-rps (it holds {shown} and no "
                              f"{MARKER}); name a new or empty folder, nothing was touched")
        foreign = [f for f in files if f not in manifest | {MARKER, *CARRY_OVER}
                   or os.path.islink(p / f)]
        if foreign:
            raise self._error(f"holds files the harness did not write ({', '.join(foreign[:3])}"
                              "); move them out or name another folder, nothing was touched")

    @contextlib.contextmanager
    def locked(self):
        """Hold the folder's lock (refused at once when another run holds it)."""
        try:
            self.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise self._error(f"cannot create {self.parent}: {exc.strerror}") from None
        if not os.access(self.parent, os.W_OK | os.X_OK):
            raise self._error(f"cannot write in {self.parent}")
        lock = self.parent / f"{self.prefix[:-1]}.lock"
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise self._error(f"cannot create the lock {lock}: {exc.strerror}") from None
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise self._error(f"another run is writing this reports folder (lock {lock} "
                                  "is held); try again when it has ended") from None
            yield
        finally:
            os.close(fd)  # releases the lock

    @contextlib.contextmanager
    def session(self):
        """Lock, recover, check and stage: yields the staging folder to write the report into.

        The staging folder is removed on leaving unless `commit` swapped it in.
        """
        self.check()
        with self.locked():
            self.recover()
            self.check()  # again, under the lock
            self.staging = self.parent / f"{self.prefix}new-{secrets.token_hex(4)}"
            self.staging.mkdir()
            (self.staging / MARKER).write_text('{"files": []}\n', encoding="utf-8")
            try:
                yield self.staging
            finally:
                if self.staging is not None and self.staging.exists():
                    _remove(self.staging)
                self.staging = None

    def recover(self):
        """Repair an interrupted swap and remove this folder's leftovers (call under the lock)."""
        leftovers = sorted((e for e in self.parent.iterdir() if e.name.startswith(self.prefix)
                            and e.is_dir() and not e.is_symlink()), key=lambda e: e.name)
        olds = [e for e in leftovers if e.name.startswith(self.prefix + "old-")]
        if not self.path.exists() and olds:  # killed between the two renames of the fallback
            newest = max(olds, key=lambda e: e.stat().st_mtime)
            os.rename(newest, self.path)
            leftovers.remove(newest)
        for e in leftovers:
            if (e / MARKER).is_file() or not any(e.iterdir()):
                _remove(e)

    def commit(self):
        """Complete the staged report and swap it in (the old report is removed)."""
        staging, target = self.staging, self.path
        for name in CARRY_OVER:
            if (target / name).is_file() and not (staging / name).exists():
                shutil.copy2(target / name, staging / name)
        files = [f for f in _files(staging) if f != MARKER]
        tmp = staging / f"{MARKER}.tmp"
        tmp.write_text(json.dumps({"written_by": "tripteron-rps (python -m validate)",
                                   "files": files}, indent=1) + "\n", encoding="utf-8")
        os.replace(tmp, staging / MARKER)
        if not target.exists():
            os.rename(staging, target)
        elif _exchange(staging, target):
            _remove(staging)  # the old report, now under the staging name
        else:
            old = self.parent / f"{self.prefix}old-{secrets.token_hex(4)}"
            os.rename(target, old)
            os.rename(staging, target)
            _remove(old)
        self.staging = None

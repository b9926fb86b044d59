"""The user's files: outputs never half-written, inputs never overwritten.

Every file a command writes (results, videos, image sheets, mesh files) is
written under a temporary name beside its target (``.NAME.PID.partial``) and
renamed over the target only when it is finished: a crash never leaves a
half file under the final name and never destroys a previous good one. A run
stopped on purpose (a divergence, Ctrl-C, SIGTERM) finishes its files first:
they are valid and say so (``complete = false`` and the reason in a results
file); a process killed outright (SIGKILL) can leave only the ``.partial``
file behind.

:func:`check_paths` refuses, before anything is written, an output that is
one of the inputs, two outputs that are the same path, an output that is an
existing directory or special file (a FIFO, a device, a socket: writing the
temporary file and renaming it over one would replace it), and an input that
is not a regular file (a FIFO would block the read forever).

A file is synced to the disk before it is renamed. A command writing several
files (an OpenSim export, a mesh sequence, a report) writes them into a
temporary directory beside the target (:class:`AtomicDir`) and moves them in
when all are written: a failure leaves none of them. A write that fails for
the device (full, a quota, read-only: :func:`write_failure`) ends a command
with exit status :data:`EXIT_WRITE` and one line naming the file.
"""

from __future__ import annotations

import errno
import os
import pathlib
import shutil
import stat

#: the exit status of a command that could not write an output (the device
#: full, a quota exceeded, a read-only file system, a file too large)
EXIT_WRITE = 3
#: the errors that mean the device would not take the output
WRITE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EFBIG})


def write_failure(e: BaseException) -> bool:
    """Whether ``e`` is a write the device refused (:data:`WRITE_ERRNOS`;
    h5py's errors carry the errno too)."""
    return isinstance(e, OSError) and e.errno in WRITE_ERRNOS


def final_name(path) -> str:
    """The target a temporary name (:func:`temporary_name`) is written for,
    as far as it can be told (else ``path`` itself)."""
    p = pathlib.Path(str(path))
    name = p.name
    if name.startswith(".") and name.endswith(".partial"):
        stem = name[1:-len(".partial")]
        head, _, pid = stem.rpartition(".")
        if pid.isdigit() and head:
            return str(p.with_name(head))
    return str(p)


def _same(a: pathlib.Path, b: pathlib.Path) -> bool:
    if a.exists() and b.exists():
        return os.path.samefile(a, b)
    return a.resolve() == b.resolve()


def _special(p: pathlib.Path) -> str | None:
    """What ``p`` is if it exists and is neither a regular file nor a directory."""
    try:
        mode = p.stat().st_mode
    except OSError:
        return None
    for test, what in ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return what
    return None


def check_input(p, label: str) -> pathlib.Path:
    """``p`` if it is a regular file to read, else a ``ValueError`` naming ``label``."""
    p = pathlib.Path(p)
    what = _special(p)
    if what is not None:
        raise ValueError(f"{label} {p} is {what}, not a file: give a regular file")
    return p


def check_paths(inputs: dict, outputs: dict) -> None:
    """Refuse unsafe outputs. ``inputs``/``outputs``: label (``"--out"``) -> path or None."""
    ins = {k: pathlib.Path(v) for k, v in inputs.items() if v is not None}
    outs = {k: pathlib.Path(v) for k, v in outputs.items() if v is not None}
    for k, p in ins.items():
        check_input(p, k)
    for k, p in outs.items():
        if p.is_dir():
            raise ValueError(f"{k} {p} is an existing directory; give a file name")
        what = _special(p)
        if what is not None:
            raise ValueError(f"{k} {p} is {what}; writing would replace it: give a regular "
                             f"file name")
        for ki, pi in ins.items():
            if _same(p, pi):
                raise ValueError(f"{k} {p} is the {ki} being read; writing it would destroy "
                                 f"the input: choose another output name")
    keys = list(outs)
    for i, a in enumerate(keys):
        for b in keys[i + 1:]:
            if _same(outs[a], outs[b]):
                raise ValueError(f"{a} and {b} are the same file {outs[a]}; give each its own")


#: the longest file name most file systems take, bytes
NAME_MAX = 255


def temporary_name(name: str) -> str:
    """``.NAME.PID.partial``, the name a file is written under beside its
    target; for a name near the file system's limit, NAME shortened and a
    digest of it kept, so that any legal target name has a legal temporary."""
    out = f".{name}.{os.getpid()}.partial"
    if len(out.encode()) <= NAME_MAX:
        return out
    import hashlib
    digest = hashlib.sha256(name.encode()).hexdigest()[:12]
    tail = f"~{digest}.{os.getpid()}.partial"
    room = NAME_MAX - 1 - len(tail.encode())
    head = name.encode()[:room].decode("utf-8", "ignore")
    return f".{head}{tail}"


class _Atomic:
    """An output written under a temporary name: as a context manager it
    commits on success and discards on an exception."""

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.discard()


class AtomicFile(_Atomic):
    """A target path and the temporary path it is written under.

    ``tmp`` is where the writer writes; :meth:`commit` renames it over
    ``path`` (atomic on one file system), :meth:`discard` removes it.
    """

    def __init__(self, path):
        self.path = pathlib.Path(path)
        if self.path.is_dir():
            raise ValueError(f"{self.path} is an existing directory; give a file name")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = self.path.with_name(temporary_name(self.path.name))
        self.done = False

    def commit(self) -> pathlib.Path:
        if not self.done:
            _sync(self.tmp)
            os.replace(self.tmp, self.path)
            self.done = True
        return self.path

    def discard(self) -> None:
        if not self.done:
            self.tmp.unlink(missing_ok=True)
            self.done = True


def _sync(path: pathlib.Path) -> None:
    """Flush ``path``'s data to the device (a full disk fails here, before
    the rename, not later)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class AtomicDir(_Atomic):
    """A directory of outputs written whole: its files go into ``tmp`` (a
    temporary directory beside ``path``) and :meth:`commit` moves them into
    ``path`` (made if missing; a file of the same name there is replaced, the
    others stay); :meth:`discard` removes ``tmp`` and what is in it. As a
    context manager it commits on success and discards on an exception."""

    def __init__(self, path):
        self.path = pathlib.Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise ValueError(f"{self.path} is a file; give a directory")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = self.path.with_name(temporary_name(self.path.name))
        shutil.rmtree(self.tmp, ignore_errors=True)
        self.tmp.mkdir()
        self.done = False

    def commit(self) -> pathlib.Path:
        if not self.done:
            files = sorted(p for p in self.tmp.rglob("*") if p.is_file())
            for f in files:
                _sync(f)
            if not self.path.exists():
                os.replace(self.tmp, self.path)
            else:
                for f in files:
                    target = self.path / f.relative_to(self.tmp)
                    target.parent.mkdir(parents=True, exist_ok=True)
                    os.replace(f, target)
                shutil.rmtree(self.tmp, ignore_errors=True)
            self.done = True
        return self.path

    def discard(self) -> None:
        if not self.done:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.done = True

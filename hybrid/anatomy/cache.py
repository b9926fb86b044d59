"""Tissue models built once: a cache on disk, keyed by what they are built from.

Building an anatomy's tissue model from its slices (ray polygons, prisms,
rings, merging: :func:`hybrid.anatomy.build.build_tissues`) is most of a
scene's build (1.0 of 1.2 s for the MyoLeg-based knee). :func:`tissues`
keeps each model it builds in the cache directory and reads it back the
next time the same model is asked for.

* **Where**: ``$HYBRID_CACHE_DIR``, else ``$XDG_CACHE_HOME/hybrid``, else
  ``~/.cache/hybrid`` (the XDG base-directory rule; no extra dependency).
  ``HYBRID_CACHE=off`` turns it off. A directory that cannot be written
  leaves the build as it was, uncached (a warning once).
* **Key**: a SHA-256 of the package's version, this cache's format, the
  build settings and the bytes of the label volume and the tissue table: a
  changed file, setting or release is a different entry, never a stale one.
* **Never trusted**: an entry holds its key and the SHA-256 of its payload;
  one that does not match (truncated, damaged, written by another version)
  or does not unpickle to a tissue model is built again and replaced. An
  entry is written under a temporary name and renamed, so readers see a
  whole one or none.

Entries are pickles, read only from the user's own cache directory (as
numba's cache is).
"""

from __future__ import annotations

import hashlib
import os
import pathlib
import pickle
import tempfile

from ..progress import log

#: the entries' format (a change makes every older entry a different key)
FORMAT = "tissue-model-1"
_MAGIC = b"hybrid tissue model\n"
_warned = False


def cache_dir() -> pathlib.Path | None:
    """The cache directory (module docstring), or None where the cache is off."""
    if os.environ.get("HYBRID_CACHE", "").lower() in ("off", "0", "no", "false"):
        return None
    given = os.environ.get("HYBRID_CACHE_DIR")
    if given:
        return pathlib.Path(given)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (pathlib.Path(xdg) if xdg else pathlib.Path.home() / ".cache") / "hybrid"


def key(paths, settings) -> str:
    """The entry's key for a model built from ``paths`` (label volume, tissue
    table) at ``settings`` (:class:`~hybrid.anatomy.build.BuildSettings`)."""
    from .. import __version__
    h = hashlib.sha256()
    for part in (__version__, FORMAT, repr(settings)):
        h.update(part.encode() + b"\0")
    for p in paths:
        h.update(pathlib.Path(p).read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def _read(path: pathlib.Path, want: str):
    """The model in entry ``path``, or None where it is missing or not to be trusted."""
    try:
        blob = path.read_bytes()
    except OSError:
        return None
    head = len(_MAGIC) + 64 + 64
    if len(blob) < head or not blob.startswith(_MAGIC):
        return None
    stored_key = blob[len(_MAGIC):len(_MAGIC) + 64].decode("ascii", "replace")
    digest = blob[len(_MAGIC) + 64:head].decode("ascii", "replace")
    payload = blob[head:]
    if stored_key != want or hashlib.sha256(payload).hexdigest() != digest:
        return None
    from .tissue import TissueModel
    try:
        model = pickle.loads(payload)
    except Exception:  # a damaged payload whose digest still matched: rebuild
        return None
    return model if isinstance(model, TissueModel) else None


def _write(path: pathlib.Path, want: str, model) -> None:
    payload = pickle.dumps(model, protocol=pickle.HIGHEST_PROTOCOL)
    blob = _MAGIC + want.encode() + hashlib.sha256(payload).hexdigest().encode() + payload
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
        os.replace(tmp, path)
    except BaseException:
        pathlib.Path(tmp).unlink(missing_ok=True)
        raise


def tissues(source, settings):
    """``source``'s tissue model at ``settings`` (an
    :class:`~hybrid.anatomy.sources.AnatomySource`), from the cache where it
    holds it, else built (and kept there). A source made in code (no files)
    is built every time."""
    global _warned
    paths = source.paths()
    where = cache_dir()
    if not paths or where is None:
        return source.tissues(settings)
    want = key(paths, settings)
    entry = where / f"{want}.tissues"
    model = _read(entry, want)
    if model is not None:
        return model
    model = source.tissues(settings)
    try:
        _write(entry, want, model)
    except OSError as e:
        if not _warned:
            log.warning("tissue cache %s not written (%s); building every time", where, e)
            _warned = True
    return model

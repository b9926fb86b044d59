"""What is built from slices, built once: a cache on disk, keyed by what it is built from.

Building an anatomy's tissue model from its slices (ray polygons, prisms,
rings, merging: :func:`hybrid.anatomy.build.build_tissues`) is most of a
scene's build (1.0 of 1.2 s for the MyoLeg-based knee), and its smooth
render surfaces (:mod:`hybrid.anatomy.render_surfaces`) take ~4 s more.
:func:`tissues` and :func:`surfaces` keep what they build in the cache
directory and read it back the next time the same thing is asked for
(:func:`fetch`, the one mechanism).

* **Where**: ``$HYBRID_CACHE_DIR``, else ``$XDG_CACHE_HOME/hybrid``, else
  ``~/.cache/hybrid`` (the XDG base-directory rule; no extra dependency).
  ``HYBRID_CACHE=off`` turns it off. A directory that cannot be written
  leaves the build as it was, uncached (a warning once).
* **Key**: a SHA-256 of the package's version, the entry's kind and format, the
  build settings and the bytes of the label volume and the tissue table: a
  changed file, setting or release is a different entry, never a stale one.
* **Never trusted**: an entry holds its key and the SHA-256 of its payload;
  one that does not match (truncated, damaged, written by another version)
  or does not unpickle to what it should hold is built again and replaced. An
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

#: the entries' formats by kind (a change makes every older entry a different key)
FORMAT = "tissue-model-1"
SURFACE_FORMAT = "render-surfaces-2"
#: an entry's file suffix by format
SUFFIX = {FORMAT: "tissues", SURFACE_FORMAT: "surfaces"}
_MAGIC = b"hybrid cache entry\n"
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


def key(paths, settings, fmt: str = FORMAT) -> str:
    """The entry's key for what is built in format ``fmt`` from ``paths``
    (label volume, tissue table) at ``settings`` (a frozen dataclass:
    :class:`~hybrid.anatomy.build.BuildSettings`,
    :class:`~hybrid.anatomy.render_surfaces.SurfaceSettings`)."""
    from .. import __version__
    h = hashlib.sha256()
    for part in (__version__, fmt, repr(settings)):
        h.update(part.encode() + b"\0")
    for p in paths:
        h.update(pathlib.Path(p).read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def _read(path: pathlib.Path, want: str, valid):
    """What entry ``path`` holds, or None where it is missing, not to be
    trusted or not ``valid(obj)``."""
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
    try:
        obj = pickle.loads(payload)
    except Exception:  # a damaged payload whose digest still matched: rebuild
        return None
    return obj if valid(obj) else None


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


def fetch(paths, settings, fmt: str, make, valid):
    """What ``make()`` builds from ``paths`` at ``settings`` (format ``fmt``),
    from the cache where it holds a ``valid`` entry, else built and kept
    there. Without files (a source made in code) it is built every time."""
    global _warned
    where = cache_dir()
    if not paths or where is None:
        return make()
    want = key(paths, settings, fmt)
    entry = where / f"{want}.{SUFFIX[fmt]}"
    obj = _read(entry, want, valid)
    if obj is not None:
        return obj
    obj = make()
    try:
        _write(entry, want, obj)
    except OSError as e:
        if not _warned:
            log.warning("model cache %s not written (%s); building every time", where, e)
            _warned = True
    return obj


def tissues(source, settings):
    """``source``'s tissue model at ``settings`` (an
    :class:`~hybrid.anatomy.sources.AnatomySource`), from the cache where it
    holds it, else built (and kept there)."""
    from .tissue import TissueModel
    return fetch(source.paths(), settings, FORMAT, lambda: source.tissues(settings),
                 lambda m: isinstance(m, TissueModel))


def surfaces(source, settings):
    """``source``'s render surfaces at ``settings``
    (:class:`~hybrid.anatomy.render_surfaces.SurfaceSettings`), cached as
    :func:`tissues`."""
    from .render_surfaces import RenderSurface

    def valid(d):
        return isinstance(d, dict) and all(isinstance(v, RenderSurface) for v in d.values())
    return fetch(source.paths(), settings, SURFACE_FORMAT, lambda: source.surfaces(settings),
                 valid)

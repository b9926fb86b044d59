"""OpenSim's Storage format (``.sto``, ``.mot``) and CSV time tables.

A Storage file is text: a header of ``key=value`` lines (``version=1``,
``nRows``, ``nColumns``, ``inDegrees=yes|no``; the first line may be a name),
a line ``endheader``, a tab-separated row of column labels starting with
``time``, then one row per time. This is what OpenSim 4 writes and reads
(``opensim.TimeSeriesTable``, ``opensim.Storage``). ``.mot`` files are the
same with coordinates, in degrees when ``inDegrees=yes``.

A CSV time table: a header row of labels starting with ``time``, then rows.

:func:`read_table` returns ``(time (K,), {label: (K,) values}, header dict)``
and refuses, naming the line, anything it cannot read.
"""

from __future__ import annotations

import pathlib

import numpy as np

from ..outputs import AtomicFile

#: bounds on a table read from a file
MAX_COLUMNS = 2000
MAX_ROWS = 1_000_000


def write_storage(path, time, columns: dict, name: str = "hybrid", in_degrees: bool = False,
                  comments=()) -> pathlib.Path:
    """Write ``columns`` (label -> ``(K,)``) over ``time`` as a Storage file."""
    time = np.asarray(time, float)
    labels = list(columns)
    data = np.column_stack([time] + [np.asarray(columns[k], float) for k in labels]) \
        if labels else time[:, None]
    if not np.isfinite(data).all():
        raise ValueError(f"{path}: refusing to write non-finite values")
    bad = [k for k in labels if not k or any(c in k for c in "\t\n\r")]
    if bad:
        raise ValueError(f"{path}: column labels must be non-empty without tabs: {bad}")
    bad = [c for c in comments if "=" in c or "\n" in c or c.strip().lower() == "endheader"]
    if bad:  # OpenSim reads a header line with '=' as a metadata key
        raise ValueError(f"{path}: header comments must be one line without '=': {bad}")
    head = [name, "version=1", f"nRows={len(time)}", f"nColumns={len(labels) + 1}",
            f"inDegrees={'yes' if in_degrees else 'no'}", *comments, "endheader",
            "\t".join(["time"] + labels)]
    with AtomicFile(path) as f:
        with open(f.tmp, "w", encoding="utf-8", newline="\n") as out:
            out.write("\n".join(head) + "\n")
            np.savetxt(out, data, fmt="%.9g", delimiter="\t")
    return f.path


def _numbers(line: str, sep, where: str) -> list[float]:
    try:
        return [float(x) for x in (line.split(sep) if sep else line.split())]
    except ValueError:
        raise ValueError(f"{where}: a row of numbers expected, got {line[:60]!r}") from None


def read_table(path):
    """``(time, columns, header)`` from a ``.sto``, ``.mot`` or ``.csv`` file."""
    from ..outputs import check_input
    path = check_input(path, "table")
    if not path.is_file():
        raise ValueError(f"table {path} does not exist or is not a file")
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()  # a byte-order mark allowed
    except UnicodeDecodeError:
        raise ValueError(f"table {path} is not a text file") from None
    header = {}
    if path.suffix.lower() == ".csv":
        start, sep = 0, ","
    elif path.suffix.lower() in (".sto", ".mot"):
        try:
            end = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader")
        except StopIteration:
            raise ValueError(f"{path}: no 'endheader' line (not an OpenSim Storage file)") \
                from None
        for ln in lines[:end]:
            if "=" in ln:
                k, v = ln.split("=", 1)
                header[k.strip()] = v.strip()
        start, sep = end + 1, None
    else:
        raise ValueError(f"{path}: tables are .sto, .mot or .csv, got {path.suffix!r}")
    rows = [ln for ln in lines[start:] if ln.strip()]
    if not rows:
        raise ValueError(f"{path}: no column labels")
    labels = [x.strip() for x in (rows[0].split(sep) if sep else rows[0].split("\t"))]
    if sep is None and len(labels) == 1:
        labels = rows[0].split()
    if not labels or labels[0].lower() != "time":
        raise ValueError(f"{path}: the first column must be 'time', got {labels[0]!r}")
    if len(labels) > MAX_COLUMNS or len(rows) - 1 > MAX_ROWS:
        raise ValueError(f"{path}: at most {MAX_COLUMNS} columns and {MAX_ROWS:,} rows")
    if len(set(labels)) != len(labels):
        raise ValueError(f"{path}: repeated column labels")
    data = []
    for i, ln in enumerate(rows[1:]):
        vals = _numbers(ln, sep, f"{path}, data row {i + 1}")
        if len(vals) != len(labels):
            raise ValueError(f"{path}, data row {i + 1}: {len(vals)} values for "
                             f"{len(labels)} columns")
        data.append(vals)
    if not data:
        raise ValueError(f"{path}: no data rows")
    a = np.array(data)
    if not np.isfinite(a).all():
        r, c = np.argwhere(~np.isfinite(a))[0]
        raise ValueError(f"{path}, data row {r + 1}: {labels[c]} is not finite")
    return a[:, 0], {k: a[:, j] for j, k in enumerate(labels) if j > 0}, header


def in_degrees(header: dict) -> bool:
    return header.get("inDegrees", "no").lower() == "yes"


__all__ = ["MAX_COLUMNS", "MAX_ROWS", "in_degrees", "read_table", "write_storage"]

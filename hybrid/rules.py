"""Validation rules: one declarative table per input, one message format.

Every value a user gives (a scene file's keys, a command-line option, a
tissue table's entries, a label volume's geometry) is checked by a rule from
this module when it is read, before anything is built or written. A rule
checks type, shape, finiteness and range, returns the value normalised (an
int as int, a pair as a tuple), and otherwise raises :class:`InvalidValue`
whose message names the key, what was expected and what was given::

    scene.toml: [simulation] dt must be a number in (0, 0.1] s, got nan

Tables attach rules to dataclass fields (:func:`field`), so each setting's
default, rule and comment stand on one line; :func:`check_fields` applies a
whole table. Ranges also bound the work a value can ask for (polygon orders,
rays, slices, steps, image sizes): the limit is in the message.
"""

from __future__ import annotations

import abc
import dataclasses
import math

#: longest shown excerpt of a bad value
_REPR_MAX = 60


class InvalidValue(ValueError):
    """A value refused by a rule; ``key`` is where it was given."""

    def __init__(self, key: str, message: str):
        self.key = key
        super().__init__(message)


def show(value) -> str:
    """A short ``repr`` for messages (long lists and strings cut)."""
    r = repr(value)
    return r if len(r) <= _REPR_MAX else r[:_REPR_MAX - 5] + " ...]"


def _fmt(x: float) -> str:
    return f"{x:g}"


class Rule(abc.ABC):
    """Base: ``rule(value)`` -> normalised value, or ValueError with ``describe()``."""

    @abc.abstractmethod
    def describe(self) -> str:
        """What the value must be, as the message says it (``"a number in [0, 1]"``)."""

    @abc.abstractmethod
    def __call__(self, value):
        """The value normalised, or ValueError/TypeError."""

    def __or__(self, other: "Rule") -> "Either":
        return Either(self, other)

    def check(self, value, key: str):
        """``self(value)``, with a failure turned into :class:`InvalidValue` naming ``key``."""
        try:
            return self(value)
        except InvalidValue:
            raise
        except (ValueError, TypeError, OverflowError) as e:
            detail = f" ({e})" if str(e) else ""
            raise InvalidValue(key, f"{key} must be {self.describe()}, got {show(value)}"
                                    f"{detail}") from None


@dataclasses.dataclass(frozen=True)
class Number(Rule):
    """A real number (not a bool) in a range; ``integer`` also requires a whole number.

    ``lo``/``hi`` are inclusive unless ``lo_open``/``hi_open``; ``inf_ok``
    admits +infinity (TOML ``inf``, or the string ``"inf"`` as strict JSON
    writes it); NaN is never admitted.
    """

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False
    unit: str = ""
    inf_ok: bool = False

    def describe(self) -> str:
        what = "an integer" if self.integer else "a number"
        if self.lo is not None and self.hi is not None:
            rng = (f" in {'(' if self.lo_open else '['}{_fmt(self.lo)}, {_fmt(self.hi)}"
                   f"{')' if self.hi_open else ']'}")
        elif self.lo is not None:
            rng = f" {'>' if self.lo_open else '>='} {_fmt(self.lo)}"
        elif self.hi is not None:
            rng = f" {'<' if self.hi_open else '<='} {_fmt(self.hi)}"
        else:
            rng = ""
        inf = " or inf" if self.inf_ok else ""
        return f"{what}{rng}{inf}" + (f" {self.unit}" if self.unit else "")

    def __call__(self, value):
        if self.inf_ok and value in ("inf", "+inf"):
            value = math.inf
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError("")
        x = float(value)
        if math.isnan(x):
            raise ValueError("")
        if math.isinf(x):
            if x > 0 and self.inf_ok:
                return math.inf
            raise ValueError("")
        if self.integer and not x.is_integer():
            raise ValueError("")
        lo, hi = self.lo, self.hi
        if lo is not None and (x < lo or (self.lo_open and x == lo)):
            raise ValueError("")
        if hi is not None and (x > hi or (self.hi_open and x == hi)):
            raise ValueError("")
        return int(x) if self.integer else x


@dataclasses.dataclass(frozen=True)
class Flag(Rule):
    """``true`` or ``false`` (a TOML/JSON boolean; 0 and 1 are not booleans)."""

    def describe(self) -> str:
        return "true or false"

    def __call__(self, value):
        if not isinstance(value, bool):
            raise TypeError("")
        return value


@dataclasses.dataclass(frozen=True)
class Choice(Rule):
    """One of the listed strings."""

    options: tuple

    def __init__(self, *options):
        object.__setattr__(self, "options", tuple(options))

    def describe(self) -> str:
        return "one of " + ", ".join(repr(o) for o in self.options)

    def __call__(self, value):
        if not isinstance(value, str) or value not in self.options:
            raise ValueError("")
        return value


@dataclasses.dataclass(frozen=True)
class Text(Rule):
    """A string of ``min_len`` to ``max_len`` characters."""

    max_len: int = 200
    min_len: int = 0

    def describe(self) -> str:
        return f"a string of {self.min_len} to {self.max_len} characters"

    def __call__(self, value):
        if not isinstance(value, str) or not self.min_len <= len(value) <= self.max_len:
            raise ValueError("")
        return value


@dataclasses.dataclass(frozen=True)
class Word(Text):
    """A name that is also a file name everywhere: letters, digits, ``_``,
    ``-`` and ``.``, starting with a letter or digit (tissues name exported
    mesh files)."""

    def describe(self) -> str:
        return (f"a name of {self.min_len} to {self.max_len} letters, digits, '_', '-' or '.' "
                f"(starting with a letter or digit)")

    def __call__(self, value):
        import re
        value = super().__call__(value)
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.\-]*", value):
            raise ValueError("")
        return value


@dataclasses.dataclass(frozen=True)
class Names(Rule):
    """One of the ``special`` words, or a list of distinct names (at most ``max_len``)."""

    special: tuple = ()
    max_len: int = 1000

    def describe(self) -> str:
        words = " or ".join(repr(s) for s in self.special)
        return (f"{words} or " if words else "") + "a list of distinct names"

    def __call__(self, value):
        if isinstance(value, str):
            if value in self.special:
                return value
            raise ValueError("")
        if not isinstance(value, (list, tuple)) or len(value) > self.max_len:
            raise TypeError("")
        if not all(isinstance(v, str) and v for v in value) or len(set(value)) != len(value):
            raise ValueError("")
        return tuple(value)


@dataclasses.dataclass(frozen=True)
class Either(Rule):
    """The first of several rules that accepts the value."""

    rules: tuple

    def __init__(self, *rules):
        object.__setattr__(self, "rules", tuple(rules))

    def describe(self) -> str:
        return " or ".join(r.describe() for r in self.rules)

    def __call__(self, value):
        for r in self.rules:
            try:
                return r(value)
            except (ValueError, TypeError):
                continue
        raise ValueError("")


@dataclasses.dataclass(frozen=True)
class Maybe(Rule):
    """Nothing given (``None``: the default applies), or a value for ``rule``."""

    rule: Rule

    def describe(self) -> str:
        return f"left out or {self.rule.describe()}"

    def __call__(self, value):
        return None if value is None else self.rule(value)


@dataclasses.dataclass(frozen=True)
class Vector(Rule):
    """A list of ``n`` items, each checked by ``item``; a tuple. ``increasing``:
    strictly increasing items."""

    item: Rule
    n: int
    increasing: bool = False

    def describe(self) -> str:
        inc = " in increasing order" if self.increasing else ""
        return f"a list of {self.n} numbers{inc}, each {self.item.describe()}"

    def __call__(self, value):
        if not isinstance(value, (list, tuple)) or len(value) != self.n:
            raise TypeError("")
        out = tuple(self.item(v) for v in value)
        if self.increasing and any(b <= a for a, b in zip(out, out[1:])):
            raise ValueError("")
        return out


@dataclasses.dataclass(frozen=True)
class Points(Rule):
    """A curve: a list of ``[x, y]`` pairs (at least ``min_len``, at most
    ``max_len``), x strictly increasing; a tuple of tuples."""

    x: Rule
    y: Rule
    min_len: int = 1
    max_len: int = 10_000

    def describe(self) -> str:
        return (f"a list of {self.min_len} to {self.max_len} [x, y] pairs with x increasing "
                f"(x {self.x.describe()}; y {self.y.describe()})")

    def __call__(self, value):
        if not isinstance(value, (list, tuple)) or not self.min_len <= len(value) <= self.max_len:
            raise TypeError("")
        out = []
        for p in value:
            if not isinstance(p, (list, tuple)) or len(p) != 2:
                raise TypeError("")
            out.append((self.x(p[0]), self.y(p[1])))
        if any(b[0] <= a[0] for a, b in zip(out, out[1:])):
            raise ValueError("")
        return tuple(out)


def field(default, rule: Rule):
    """A dataclass field with its validation rule."""
    if isinstance(default, (list, dict)):
        raise TypeError("mutable defaults are not allowed")
    return dataclasses.field(default=default, metadata={"rule": rule})


def rules_of(cls) -> dict[str, Rule]:
    """Field name -> rule of a dataclass declared with :func:`field`."""
    return {f.name: f.metadata["rule"] for f in dataclasses.fields(cls) if "rule" in f.metadata}


def check_fields(cls, data: dict, where: str):
    """``cls(**checked data)``: every key known and every value passing its rule.

    ``where`` prefixes the key in messages (``"scene.toml: [body]"``).
    """
    if not isinstance(data, dict):
        raise InvalidValue(where, f"{where} must be a table of keys, got {show(data)}")
    rules = rules_of(cls)
    unknown = sorted(set(data) - set(rules), key=str)
    if unknown:
        raise InvalidValue(f"{where} {unknown[0]}", f"{where}: unknown keys {unknown}; "
                                                    f"known: {', '.join(rules)}")
    return cls(**{k: rules[k].check(v, f"{where} {k}") for k, v in data.items()})


def field_docs(cls) -> dict[str, str]:
    """Field name -> the comment written beside it in ``cls``'s source (the
    ``#`` lines just above the field and an inline ``#`` after it), so a
    generated reference says what the code says."""
    import inspect
    import re
    docs, above = {}, []
    for line in inspect.getsource(cls).splitlines()[1:]:
        s = line.strip()
        if s.startswith("#"):
            above.append(s.lstrip("#").strip())
            continue
        m = re.match(r"(\w+)\s*:\s*[^=]+=", s)
        if m:
            inline = s.split("  # ", 1)[1].strip() if "  # " in s else ""
            docs[m.group(1)] = " ".join(above + ([inline] if inline else []))
        above = []
    return docs


def reference_rows(cls) -> list[tuple[str, str, str, str]]:
    """``(key, default, rule, comment)`` per field of a dataclass declared
    with :func:`field`: one table of a generated reference."""
    docs = field_docs(cls)
    rows = []
    for f in dataclasses.fields(cls):
        if "rule" not in f.metadata:
            continue
        default = f.default
        shown = ("inf" if default == math.inf else
                 f'"{default}"' if isinstance(default, str) else
                 str(list(default)).replace("(", "[").replace(")", "]")
                 if isinstance(default, tuple) else str(default).lower()
                 if isinstance(default, bool) else str(default))
        rows.append((f.name, shown, f.metadata["rule"].describe(), docs.get(f.name, "")))
    return rows

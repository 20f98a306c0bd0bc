"""YAML read safely into located nodes: every value knows its file:line:column.

PyYAML's ``compose`` (the safe, constructor-free stage) gives the node graph with marks; this
module turns it into small ``YMap`` / ``YSeq`` / ``YScalar`` objects whose accessors raise a
``SpecError`` at the node's location, naming the bad value and the valid choices. Mapping keys
are taken as written (YAML 1.1 would read a key ``on`` as ``True``), duplicate keys are errors,
and alias expansion and nesting depth are bounded so that no file can exhaust memory or stack.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from pathlib import Path

import yaml

from itascc.errors import Location, SpecError

MAX_NODES = 200_000
# No quantity of a task (SI units: m, rad, s, N, gains, weights) comes near this; its square
# and its products with another stay finite in double precision.
MAX_NUMBER = 1e12
MAX_DEPTH = 64
_TRUE = {"true", "True", "TRUE", "yes", "Yes", "YES", "on", "On", "ON"}
_FALSE = {"false", "False", "FALSE", "no", "No", "NO", "off", "Off", "OFF"}
_NULL = {"", "~", "null", "Null", "NULL"}
# the tags of plain data (what the safe resolver gives untagged nodes)
_TAGS = {f"tag:yaml.org,2002:{t}" for t in ("str", "int", "float", "bool", "null", "map", "seq",
                                             "timestamp", "merge", "value")}


class YNode:
    """A located YAML node. ``path`` is the key path from the document root, for messages."""

    kind = "node"

    def __init__(self, loc: Location, path: str) -> None:
        self.loc = loc
        self.path = path

    @property
    def where(self) -> str:
        return self.path or "the document"

    def error(self, message: str, *, value: object = None, choices: Iterable[str] | None = None,
              cls: type[SpecError] = SpecError) -> SpecError:
        return cls(message, location=self.loc, value=value, choices=choices)

    def _expect(self, kind: str) -> SpecError:
        return self.error(f"{self.where}: expected a {kind}, got a {self.kind}"
                          + (f" ({self.text!r})" if isinstance(self, YScalar) else ""))

    # typed views; each raises where the node has the wrong kind
    def as_map(self) -> YMap:
        raise self._expect("mapping")

    def as_seq(self) -> YSeq:
        raise self._expect("list")

    def as_scalar(self) -> YScalar:
        raise self._expect("scalar")

    def as_str(self) -> str:
        return self.as_scalar().as_str()

    def as_float(self) -> float:
        return self.as_scalar().as_float()

    def as_bool(self) -> bool:
        return self.as_scalar().as_bool()

    def as_floats(self, n: int | None = None) -> list[float]:
        seq = self.as_seq()
        if n is not None and len(seq) != n:
            raise seq.error(f"{self.path}: expected a list of {n} numbers, got {len(seq)}",
                            value=len(seq))
        return [item.as_float() for item in seq]


class YScalar(YNode):
    kind = "scalar"

    def __init__(self, loc: Location, path: str, text: str, plain: bool, tag: str,
                 text_loc: Location) -> None:
        super().__init__(loc, path)
        self.text = text
        self.plain = plain  # unquoted: YAML's implicit typing applies
        self.tag = tag
        self.text_loc = text_loc  # where the first character of the text stands

    def as_scalar(self) -> YScalar:
        return self

    def as_str(self) -> str:
        if self.plain and self.text in _NULL:
            raise self.error(f"{self.path}: expected a name or text, got nothing")
        return self.text

    def is_number(self) -> bool:
        try:
            self._number()
        except ValueError:
            return False
        return True

    def _number(self) -> float:
        if not self.plain:
            raise ValueError(self.text)
        t = self.text.replace("_", "")
        if t.lower() in {"nan", "inf", "+inf", "-inf", "infinity", "-infinity", "+infinity"}:
            raise ValueError(self.text)
        return float(t)

    def as_float(self) -> float:
        text = self.text.strip()
        if text in {".nan", ".NaN", ".NAN", ".inf", ".Inf", "+.inf", "-.inf", "-.Inf", "+.Inf"}:
            raise self.error(f"{self.path}: numbers must be finite, got {text}", value=text)
        try:
            x = self._number()
        except ValueError:
            raise self.error(f"{self.path}: expected a number, got {self.text!r}",
                             value=self.text) from None
        return self.in_range(x)

    def in_range(self, x: float) -> float:
        """``x`` if finite and at most MAX_NUMBER in magnitude, else an error here."""
        if not math.isfinite(x) or abs(x) > MAX_NUMBER:
            raise self.error(f"{self.path}: number out of range: {self.text} (at most "
                             f"{MAX_NUMBER:g} in magnitude)", value=self.text)
        return x

    def as_int_in(self, lo: int, hi: int) -> int:
        """A whole number in [lo, hi]."""
        x = self.as_int()
        if not lo <= x <= hi:
            raise self.error(f"{self.path}: expected a whole number from {lo} to {hi}, got "
                             f"{self.text}", value=x)
        return x

    def as_int(self) -> int:
        x = self.as_float()
        if x != int(x):
            raise self.error(f"{self.path}: expected a whole number, got {self.text}",
                             value=self.text)
        return int(x)

    def as_bool(self) -> bool:
        if self.plain and self.text in _TRUE:
            return True
        if self.plain and self.text in _FALSE:
            return False
        raise self.error(f"{self.path}: expected true or false, got {self.text!r}",
                         value=self.text, choices=("true", "false"))

    def loc_at(self, offset: int) -> Location:
        """The location of character ``offset`` of the text (exact for one-line scalars)."""
        if "\n" in self.text[:offset]:
            return self.text_loc
        return Location(self.text_loc.file, self.text_loc.line, self.text_loc.column + offset)


class YSeq(YNode):
    kind = "list"

    def __init__(self, loc: Location, path: str, items: list[YNode]) -> None:
        super().__init__(loc, path)
        self.items = items

    def as_seq(self) -> YSeq:
        return self

    def __iter__(self) -> Iterator[YNode]:
        return iter(self.items)

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> YNode:
        return self.items[i]


class YMap(YNode):
    kind = "mapping"

    def __init__(self, loc: Location, path: str, entries: dict[str, tuple[YScalar, YNode]]) -> None:
        super().__init__(loc, path)
        self.entries = entries  # key text -> (key node, value node), in file order

    def as_map(self) -> YMap:
        return self

    def __contains__(self, key: str) -> bool:
        return key in self.entries

    def keys(self) -> list[str]:
        return list(self.entries)

    def items(self) -> Iterator[tuple[str, YNode]]:
        for k, (_, v) in self.entries.items():
            yield k, v

    def key_node(self, key: str) -> YScalar:
        return self.entries[key][0]

    def get(self, key: str) -> YNode | None:
        e = self.entries.get(key)
        return e[1] if e else None

    def req(self, key: str) -> YNode:
        e = self.entries.get(key)
        if e is None:
            raise self.error(f"{self.where}: missing required key '{key}'", value=key,
                             choices=self.keys() or None)
        return e[1]

    def check_keys(self, allowed: Iterable[str], required: Iterable[str] = ()) -> None:
        allowed = tuple(allowed)
        for k, (knode, _) in self.entries.items():
            if k not in allowed:
                raise knode.error(f"{self.where}: unknown key '{k}'", value=k, choices=allowed)
        for k in required:
            self.req(k)


def _loc(file: str, mark: yaml.Mark) -> Location:
    return Location(file, mark.line + 1, mark.column + 1)


class _Converter:
    def __init__(self, file: str) -> None:
        self.file = file
        self.count = 0

    def convert(self, node: yaml.Node, path: str, depth: int) -> YNode:
        self.count += 1
        loc = _loc(self.file, node.start_mark)
        if self.count > MAX_NODES:
            raise SpecError(f"the document expands to more than {MAX_NODES} nodes "
                            "(aliases nested too deeply?)", location=loc)
        if depth > MAX_DEPTH:
            raise SpecError(f"{path}: nesting deeper than {MAX_DEPTH} levels", location=loc)
        if node.tag not in _TAGS:  # !!python/object, !!binary, !custom: not plain data
            raise SpecError(f"{path or 'the document'}: YAML tag '{node.tag}' is not supported "
                            "(a task file is plain mappings, lists and scalars)", location=loc,
                            value=node.tag)
        if isinstance(node, yaml.ScalarNode):
            plain = node.style is None
            text_loc = loc
            if node.style in ("'", '"'):
                text_loc = Location(loc.file, loc.line, loc.column + 1)
            return YScalar(loc, path, node.value, plain, node.tag, text_loc)
        if isinstance(node, yaml.SequenceNode):
            return YSeq(loc, path, [self.convert(v, f"{path}[{i}]", depth + 1)
                                    for i, v in enumerate(node.value)])
        if isinstance(node, yaml.MappingNode):
            entries: dict[str, tuple[YScalar, YNode]] = {}
            for knode, vnode in node.value:
                if not isinstance(knode, yaml.ScalarNode):
                    kind = "list" if isinstance(knode, yaml.SequenceNode) else "mapping"
                    raise SpecError(f"{path}: mapping keys must be names, not a {kind}",
                                    location=_loc(self.file, knode.start_mark))
                if knode.tag == "tag:yaml.org,2002:merge":
                    raise SpecError(f"{path}: YAML merge keys (<<) are not supported",
                                    location=_loc(self.file, knode.start_mark))
                key = knode.value
                kn = self.convert(knode, f"{path}.{key}" if path else key, depth + 1)
                assert isinstance(kn, YScalar)
                if key in entries:
                    first = entries[key][0].loc
                    raise SpecError(f"{path or 'document'}: duplicate key '{key}' "
                                    f"(first given at line {first.line})", location=kn.loc,
                                    value=key)
                entries[key] = (kn, self.convert(vnode, kn.path, depth + 1))
            return YMap(loc, path, entries)
        raise SpecError(f"{path}: unsupported YAML node", location=loc)  # pragma: no cover


def load_yaml(path: Path | str, text: str | None = None) -> YNode:
    """Read one YAML document into located nodes. Raises ``SpecError`` for any problem."""
    file = str(path)
    if text is None:
        try:
            raw = Path(path).read_bytes()
        except OSError as e:
            raise SpecError(f"cannot read {file}: {e.strerror}", value=file) from e
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as e:
            raise SpecError(f"{file} is not UTF-8 text (byte {e.start})",
                            location=Location(file, 1, 1)) from e
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        loc = _loc(file, mark) if mark else Location(file, 1, 1)
        problem = e.problem or e.context or "invalid YAML"
        raise SpecError(f"invalid YAML: {problem}", location=loc) from None
    except yaml.YAMLError as e:
        raise SpecError(f"invalid YAML: {e}", location=Location(file, 1, 1)) from None
    except RecursionError:
        raise SpecError(f"invalid YAML: nesting deeper than {MAX_DEPTH} levels",
                        location=Location(file, 1, 1)) from None
    if node is None:
        raise SpecError("the file is empty: expected a task mapping", location=Location(file, 1, 1))
    return _Converter(file).convert(node, "", 0)

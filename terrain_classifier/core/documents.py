"""YAML and JSON as the package reads them (configs, robot files, columns maps, labels.yaml,
property tables, a model file's metadata): safe, bounded before anything is built, and refused in
one line naming the file.

What a file can cost is bounded before it is checked: its size, its nesting depth and its number of
values *with every alias expanded* (a "billion laughs" file of nested anchors is a few hundred bytes
that expand to 10^9 values; counted here on the composed graph, where an alias is one shared node,
so the count costs what the file does). A key given twice in one mapping is refused with its line,
where PyYAML keeps the last one silently (an edited copy of a key that the other one then
overrides). Messages quote the file's text cut short, never the expanded value.
"""

from __future__ import annotations

import json
import reprlib
from pathlib import Path
from typing import Any

import yaml

from ..files import link_loop

MAX_BYTES = 2 * 1024 * 1024  # the largest config or table the package has a use for is ~100 kB
MAX_JSON_BYTES = 16 * 1024 * 1024  # a model file's metadata (the shipped model's: 15 kB)
MAX_DEPTH = 64  # configs nest 4 deep
MAX_VALUES = 200_000  # scalars, mappings and sequences, aliases expanded

_short = reprlib.Repr()
_short.maxstring, _short.maxother, _short.maxlist, _short.maxdict, _short.maxlevel = 60, 60, 4, 4, 2


def short(value: Any) -> str:
    """``repr`` of a value read from a file, cut short (a message never grows with the input)."""
    return _short.repr(value)


class DocumentError(ValueError):
    """A file that is not a document the package reads: one line, naming the file."""


_Base: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml's parser where it is built


class _UniqueKeyLoader(_Base):  # type: ignore[misc, valid-type]
    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":  # '<<: *base': keys merged in may be overridden
                continue
            key = self.construct_object(key_node, deep=deep)
            try:
                duplicate = key in seen
            except TypeError:  # an unhashable key: SafeLoader says so itself
                break
            if duplicate:
                raise yaml.constructor.ConstructorError(
                    None,
                    None,
                    f"key {short(key)} given twice (line {key_node.start_mark.line + 1})",
                    key_node.start_mark,
                )
            seen.add(key)
        return super().construct_mapping(node, deep)


def _check_depth(text: str) -> None:
    """The nesting depth, from the parser's events (the composer and constructor recurse; the parser
    does not)."""
    depth = 0
    for event in yaml.parse(text, Loader=_UniqueKeyLoader):
        if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            depth += 1
            if depth > MAX_DEPTH:
                line = event.start_mark.line + 1 if event.start_mark else "?"
                raise DocumentError(f"nested more than {MAX_DEPTH} deep (line {line})")
        elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            depth -= 1


def _check_expanded(root: yaml.Node) -> None:
    """The number of values the document holds once its aliases are expanded, counted on the composed
    graph (an alias is the anchored node itself), each node once: the cost of the file, not of the
    expansion. An alias inside its own anchor (a recursive document) is refused too."""
    sizes: dict[int, int] = {}
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    open_: set[int] = set()
    while stack:
        node, done = stack.pop()
        if id(node) in sizes:
            continue
        children = (
            [n for pair in node.value for n in pair]
            if isinstance(node, yaml.MappingNode)
            else list(node.value)
            if isinstance(node, yaml.SequenceNode)
            else []
        )
        if done:
            open_.discard(id(node))
            sizes[id(node)] = 1 + sum(sizes[id(c)] for c in children)
            if sizes[id(node)] > MAX_VALUES:
                raise DocumentError(
                    f"more than {MAX_VALUES:,} values once its aliases are expanded "
                    f"(line {node.start_mark.line + 1}; a YAML alias bomb?)"
                )
            continue
        if id(node) in open_:
            raise DocumentError(f"an alias inside its own anchor (line {node.start_mark.line + 1})")
        open_.add(id(node))
        stack.append((node, True))
        stack.extend((c, False) for c in children if id(c) not in sizes)


def load_yaml(text: str) -> Any:
    """The document in ``text``, safely (SafeLoader's types only), within the bounds above:
    yaml.YAMLError for a text that is not YAML, DocumentError for one past a bound."""
    if len(text) > MAX_BYTES:
        raise DocumentError(f"{len(text):,} characters (at most {MAX_BYTES:,})")
    _check_depth(text)
    loader = _UniqueKeyLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_expanded(node)
        return loader.construct_document(node)
    finally:
        loader.dispose()


def read_text(path: str | Path, limit: int = MAX_BYTES, where: str | None = None) -> str:
    """A file's text, its size checked before it is read (DocumentError: too large, not UTF-8, a loop
    of symbolic links; OSError for the rest)."""
    p = Path(path)
    where = where or str(p)
    if link_loop(p):
        raise DocumentError(f"{where}: a loop of symbolic links")
    size = p.stat().st_size
    if size > limit:
        raise DocumentError(f"{where}: {size:,} bytes (at most {limit:,} for this kind of file)")
    data = p.read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise DocumentError(f"{where}: not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start})") from None


def _yaml_problem(e: yaml.YAMLError) -> str:
    """PyYAML's complaint in one line, with where in the file it is."""
    problem = getattr(e, "problem", None) or (str(e).splitlines() or [type(e).__name__])[0]
    mark = getattr(e, "problem_mark", None)
    if mark is not None and "line" not in problem:
        problem += f" at line {mark.line + 1}, column {mark.column + 1}"
    return short(problem)[1:-1] if len(problem) > 200 else problem


def read_yaml(path: str | Path, where: str | None = None) -> Any:
    """The YAML document in ``path``: DocumentError (one line, naming the file as ``where``, by default
    its path) for a file too large, not UTF-8, not YAML, or past a bound; OSError where it cannot be
    read."""
    where = where or str(path)
    text = read_text(path, where=where)
    try:
        return load_yaml(text)
    except DocumentError as e:
        raise DocumentError(f"{where}: {e}") from None
    except yaml.YAMLError as e:
        raise DocumentError(f"{where}: not valid YAML ({_yaml_problem(e)})") from None
    except RecursionError:  # not reached within MAX_DEPTH; kept so no traceback can leave here
        raise DocumentError(f"{where}: nested too deep") from None


def _json_depth(value: Any) -> int:
    deepest, stack = 0, [(value, 1)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, (dict, list)):
            deepest = max(deepest, d)
            if deepest > MAX_DEPTH:
                return deepest
            stack.extend((c, d + 1) for c in (v.values() if isinstance(v, dict) else v))
    return deepest


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise DocumentError(f"key {short(k)} given twice")
        out[k] = v
    return out


def load_json(text: str) -> Any:
    """A JSON document within the same bounds (size, depth), a key given twice refused: DocumentError."""
    if len(text) > MAX_JSON_BYTES:
        raise DocumentError(f"{len(text):,} characters (at most {MAX_JSON_BYTES:,})")
    try:
        value = json.loads(text, object_pairs_hook=_no_duplicates)
    except RecursionError:
        raise DocumentError(f"nested more than {MAX_DEPTH} deep") from None
    except DocumentError:  # a key given twice (_no_duplicates)
        raise
    except ValueError as e:
        raise DocumentError(f"not valid JSON ({e})") from None
    if _json_depth(value) > MAX_DEPTH:
        raise DocumentError(f"nested more than {MAX_DEPTH} deep")
    return value

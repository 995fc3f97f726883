"""Safe YAML reading and writing shared by the file formats.

Every file is untrusted: YAML is read with PyYAML's safe loader only, and within
bounds, all checked before the data are built:

* at most :data:`MAX_YAML_BYTES` per file;
* aliases (``*name``) may add at most :data:`MAX_ALIAS_NODES` nodes to the document
  when expanded (a "billion laughs" file of a few hundred bytes would expand to
  hundreds of millions of nodes; no handeye file needs aliases, a few are allowed for
  hand-written files), and never refer to themselves;
* nesting at most :data:`MAX_YAML_DEPTH` levels deep, aliases expanded;
* no mapping gives a key twice (PyYAML keeps the last value silently, so a hand edit that
  added a key again would lose the first one unseen); keys brought by a merge (``<<: *b``)
  may be given again, as YAML means them to be.

A format may ask for smaller size and alias bounds (a ROS 2 bag's metadata.yaml, which
rosbags parses again with a slower parser, :mod:`handeye_cli.io.bags`).

Any problem is one error naming the file (and the line where YAML says it).
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from handeye_cli.core.errors import DataError
from handeye_cli.io.atomic import atomic_write_text, input_file_problem

#: The character class PyYAML's pure-Python reader compiles when ``yaml.reader`` is imported
#: (``Reader.NON_PRINTABLE``, as PyYAML 6.0 writes it): the code points it refuses in a document.
PYYAML_NON_PRINTABLE = "[^\x09\x0A\x0D\x20-\x7E\x85\xA0-\uD7FF\uE000-\uFFFD\U00010000-\U0010ffff]"
#: The same code points (of all 0x110000) written as the class of the refused ones.
NON_PRINTABLE_AS_LISTED = "[\x00-\x08\x0B\x0C\x0E-\x1F\x7F-\x84\x86-\x9F\uD800-\uDFFF\uFFFE\uFFFF]"


def _spare_pyyaml_reader_regex() -> None:
    """Let ``import yaml`` find its reader's regular expression compiled already, in 1.5 ms instead of 11.

    Python's regular-expression compiler builds the class :data:`PYYAML_NON_PRINTABLE` one code
    point at a time over its ranges, up to U+10FFFF: ~11 ms of every handeye command's start on
    a 2-core machine, for a pattern only the pure-Python reader uses (the C loader, which handeye
    takes when PyYAML has it, never runs it; PyYAML pull requests #124 and #301). The same set of
    code points written as :data:`NON_PRINTABLE_AS_LISTED` compiles in ~1.5 ms, and is put in
    the cache of :mod:`re` under PyYAML's pattern, where ``re.compile`` looks first. Where that
    cache has another form (a Python other than 3.10-3.13), nothing is done and PyYAML compiles
    its own. tests/io/test_yamlio.py checks that the two classes match the same code points.
    """
    cache = getattr(re, "_cache", None)
    if isinstance(cache, dict) and "yaml" not in sys.modules:
        cache.setdefault((str, PYYAML_NON_PRINTABLE, 0), re.compile(NON_PRINTABLE_AS_LISTED))


_spare_pyyaml_reader_regex()
import yaml  # noqa: E402  (after the regex above is in re's cache)

#: Largest YAML file read, bytes (a result of 100 000 images is about 40 MB).
MAX_YAML_BYTES = 64 * 1024 * 1024
#: Most nodes aliases may add to a document when expanded (beyond the nodes written out).
MAX_ALIAS_NODES = 100_000
#: Deepest nesting of a document, aliases expanded (handeye's files nest 4 levels).
MAX_YAML_DEPTH = 100

_Loader: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _check_unique_keys(node: yaml.MappingNode, where: str, error: type[DataError]) -> None:
    """Refuse a mapping that gives a key twice: YAML's loaders keep the last silently, so an
    edited file's first value (``squares_x: 10`` ... ``squares_x: 7``) would be lost unseen."""
    seen: dict[tuple[str, str], int] = {}  # (tag, text) of each key -> its line
    for key, _ in node.value:
        if not isinstance(key, yaml.ScalarNode):
            continue
        line = key.start_mark.line + 1
        ident = (key.tag, key.value)
        if ident in seen:
            lines = f"line {line}" if seen[ident] == line else f"lines {seen[ident]} and {line}"
            raise error(f"{where}:{line}: the key {key.value!r} is given twice ({lines}): keep one of them")
        seen[ident] = line


def _check_node_graph(root: yaml.Node, where: str, error: type[DataError], max_alias_nodes: int) -> None:
    """Refuse a composed document whose aliases add more than ``max_alias_nodes``, nest too deep, recurse,
    or give a mapping's key twice.

    One pass over the distinct nodes (an alias is the same node object met again), so
    the cost is the size of the file, not of its expansion.
    """
    expanded: dict[int, int] = {}  # node id -> nodes of its expansion (itself included)
    depth: dict[int, int] = {}  # node id -> nesting depth of its expansion
    on_path: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, children_done = stack.pop()
        key = id(node)
        if children_done:
            kids = _children(node)
            expanded[key] = 1 + sum(expanded[id(k)] for k in kids)
            depth[key] = 1 + max((depth[id(k)] for k in kids), default=0)
            on_path.discard(key)
            continue
        if key in expanded:
            continue
        if key in on_path:
            raise error(f"{where}: a YAML alias refers to a node that contains it (a recursive document)")
        if isinstance(node, yaml.MappingNode):
            _check_unique_keys(node, where, error)
        on_path.add(key)
        stack.append((node, True))
        for kid in _children(node):
            if id(kid) in on_path:
                raise error(f"{where}: a YAML alias refers to a node that contains it (a recursive document)")
            if id(kid) not in expanded:
                stack.append((kid, False))
    distinct = len(expanded)
    total, deepest = expanded[id(root)], depth[id(root)]
    if total - distinct > max_alias_nodes:
        raise error(f"{where}: YAML aliases (*name) expand this {distinct}-node document to {total:.3g} nodes, "
                    f"more than the {max_alias_nodes} extra nodes allowed (an alias bomb?): write the values out")
    if deepest > MAX_YAML_DEPTH:
        raise error(f"{where}: YAML nested {deepest} levels deep, more than the {MAX_YAML_DEPTH} allowed")


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [part for pair in node.value for part in pair]
    return []


def parse_yaml(text: str, where: str, error: type[DataError], *, max_alias_nodes: int | None = None) -> Any:
    """Parse untrusted YAML text within the bounds of this module; ``where`` names it in errors.

    ``max_alias_nodes``: the most nodes aliases may add (None: :data:`MAX_ALIAS_NODES`; a
    format that never has aliases, or whose next reader is slow on them, gives less).

    Raises
    ------
    error
        Invalid YAML (with the line), aliases that expand too far, too deep, or values
        the safe loader cannot build (a date such as 2024-02-30, a 5000-digit integer).
    """
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_node_graph(node, where, error, MAX_ALIAS_NODES if max_alias_nodes is None else max_alias_nodes)
        return loader.construct_document(node)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        at = f":{mark.line + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise error(f"{where}{at}: not valid YAML ({problem})") from err
    except (ValueError, TypeError, OverflowError) as err:  # e.g. "day is out of range for month"
        raise error(f"{where}: a value cannot be read ({str(err).splitlines()[0]})") from err
    except RecursionError as err:
        raise error(f"{where}: YAML nested too deeply") from err
    finally:
        loader.dispose()


def read_text_bounded(path: Path, what: str, error: type[DataError], limit: int) -> str:
    """The UTF-8 text of a regular file of at most ``limit`` bytes; ``error`` otherwise."""
    problem = input_file_problem(path)
    if problem == "does not exist":
        raise error(f"{what} file {path} does not exist")
    if problem is not None:
        raise error(f"{what} file {path} {problem}")
    try:
        with open(path, "rb") as fh:
            data = fh.read(limit + 1)
    except OSError as err:
        raise error(f"{path}: cannot read the {what} file ({err.strerror or err})") from err
    if len(data) > limit:
        size = f"{limit // 2**20} MB" if limit >= 2**20 else f"{limit} bytes"
        raise error(f"{path}: the {what} file is larger than {size}, the most handeye reads")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = data[: err.start].count(b"\n") + 1
        raise error(f"{path}:{line}: the {what} file is not UTF-8 text (byte {err.start})") from err


def is_opencv_filestorage(text: str) -> bool:
    """Whether YAML text is OpenCV's FileStorage dialect: it opens with ``%YAML:1.0``, a
    directive PyYAML refuses (io/camera_file.py reads such files through OpenCV)."""
    return text.lstrip().startswith("%YAML:")


def load_yaml_mapping(path: str | os.PathLike[str], what: str, error: type[DataError], *, max_bytes: int | None = None,
                      max_alias_nodes: int | None = None) -> dict[str, Any]:
    """Read a YAML file that must hold a mapping; raise ``error`` with the path otherwise.

    Within the bounds of this module (size, aliases, nesting), or the smaller ``max_bytes``
    and ``max_alias_nodes`` given (None: :data:`MAX_YAML_BYTES`, :data:`MAX_ALIAS_NODES`);
    the file must be a regular file (a FIFO or a device would block or never end).
    """
    p = Path(path)
    text = read_text_bounded(p, what, error, MAX_YAML_BYTES if max_bytes is None else max_bytes)
    if is_opencv_filestorage(text):  # PyYAML would say only "not valid YAML"
        raise error(f"{p}: an OpenCV FileStorage file (it starts with %YAML:), such as a camera file, "
                    f"not a {what} file: check which file was given where")
    data = parse_yaml(text, str(p), error, max_alias_nodes=max_alias_nodes)
    if not isinstance(data, dict):
        raise error(f"{p}: expected a YAML mapping of keys for a {what} file, got {type(data).__name__}")
    return data


def display_name(value: str) -> str:
    """A file name (or any text) that can be printed and written to YAML: bytes that are not
    UTF-8 (which Python holds as lone surrogates) become ``\\xNN`` escapes."""
    if value.isascii():
        return value
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        return value.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
    return value


def _plain(value: Any) -> Any:
    """Convert numpy scalars/arrays (recursively) to plain Python for YAML output."""
    if isinstance(value, dict):
        return {display_name(str(k)): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float):
        return float(value)
    if isinstance(value, str):
        return display_name(value)
    return value


class _Dumper(getattr(yaml, "CSafeDumper", yaml.SafeDumper)):  # type: ignore[misc]
    """Safe dumper, libyaml's C one where PyYAML has it (several times faster)."""


def _represent_list(dumper: yaml.SafeDumper, data: list[Any]) -> yaml.Node:
    # Short lists of numbers in flow style ([x, y, z]); others in block style.
    flow = len(data) <= 16 and all(isinstance(v, (int, float)) for v in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_Dumper.add_representer(list, _represent_list)


def dump_yaml(data: dict[str, Any]) -> str:
    """YAML text of a mapping, keys in insertion order, number lists in flow style."""
    return yaml.dump(_plain(data), Dumper=_Dumper, sort_keys=False, default_flow_style=False, width=100)


def write_yaml(path: str | os.PathLike[str], data: dict[str, Any], header: str = "") -> None:
    """Write a mapping as YAML atomically (temporary name, then rename)."""
    atomic_write_text(path, header + dump_yaml(data))

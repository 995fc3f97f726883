"""Seeded mutations of the files a user hands handeye: YAML trees and CSV text.

Each mutation is what a hand edit gone wrong, a unit mistake, a truncated copy or a
hostile file produces: a value replaced by another type or an absurd number, a key
deleted, a list entry doubled, a row cut short, bytes that are not UTF-8. Everything
is drawn from a ``random.Random`` so a failing case is reproduced by its seed.

Example
-------
::

    rng = random.Random(7)
    data, what = mutate_tree(yaml.safe_load(text), rng)
    text, what = mutate_csv(path.read_text(), rng)
"""

from __future__ import annotations

import copy
import math
import random
from typing import Any

#: Values a mutation puts in place of a leaf: wrong types, absurd and non-finite numbers,
#: names that point outside a folder.
HOSTILE_VALUES: tuple[Any, ...] = (
    1e308, -1e308, math.nan, math.inf, -math.inf, 0, -1, 1e-300, 2**63, 10**400 // 10**390, -0.0,
    True, False, None, "abc", "", "1e308", "../board.yaml", "sub/002.png", "/etc/passwd", "x" * 5000,
    [], {}, [1, 2, 3], [math.nan] * 6, {"a": 1}, [[[[1]]]], 7, 3.5,
)
#: Text a CSV mutation puts in a cell.
HOSTILE_CELLS: tuple[str, ...] = (
    "1e308", "-1e308", "nan", "inf", "-inf", "", "abc", "0x10", "1,5", '"', "../board.yaml", "sub/002.png",
    "/etc/passwd", "1e-300", "9" * 400, "true", " ", "\t",
)


def _paths(data: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every path (a tuple of keys and indices) to a node of a decoded YAML tree, the root excluded."""
    out: list[tuple[Any, ...]] = []
    if isinstance(data, dict):
        for key, value in data.items():
            out.append((*prefix, key))
            out.extend(_paths(value, (*prefix, key)))
    elif isinstance(data, list):
        for index, value in enumerate(data):
            out.append((*prefix, index))
            out.extend(_paths(value, (*prefix, index)))
    return out


def _parent(data: Any, path: tuple[Any, ...]) -> Any:
    node = data
    for key in path[:-1]:
        node = node[key]
    return node


def _scaled(value: Any, rng: random.Random) -> Any:
    """A number scaled or shifted as a unit mistake would (x1000, /1000, negated, + 1e3)."""
    factor = rng.choice((1000.0, 0.001, -1.0, 1e6))
    return value * factor if rng.random() < 0.8 else value + 1e3


def mutate_tree(data: Any, rng: random.Random, edits: int | None = None) -> tuple[Any, list[str]]:
    """A mutated deep copy of a decoded YAML tree, and what was done (for the failure message).

    One to three edits (or ``edits``), each at a random node: replaced by a value of
    :data:`HOSTILE_VALUES`, scaled (numbers), deleted (mapping keys, list entries),
    doubled (list entries) or wrapped in a list.
    """
    out = copy.deepcopy(data)
    done: list[str] = []
    for _ in range(edits or rng.randint(1, 3)):
        paths = _paths(out)
        if not paths:
            return rng.choice(HOSTILE_VALUES), ["the whole document replaced"]
        path = rng.choice(paths)
        parent = _parent(out, path)
        key = path[-1]
        value = parent[key]
        op = rng.choice(("replace", "replace", "replace", "scale", "delete", "double", "wrap"))
        if op == "scale" and isinstance(value, (int, float)) and not isinstance(value, bool):
            parent[key] = _scaled(value, rng)
        elif op == "delete":
            del parent[key]
        elif op == "double" and isinstance(parent, list):
            parent.insert(key, copy.deepcopy(value))
        elif op == "wrap":
            parent[key] = [value]
        else:
            op = "replace"
            parent[key] = copy.deepcopy(rng.choice(HOSTILE_VALUES))
        done.append(f"{op} {'.'.join(map(str, path))}")
    return out, done


def mutate_csv(text: str, rng: random.Random) -> tuple[str | bytes, list[str]]:
    """A mutated CSV (text, or bytes when the mutation puts non-UTF-8 bytes in), and what was done."""
    lines = text.splitlines()
    op = rng.choice(("cell", "cell", "cell", "drop-cell", "add-cell", "double-row", "drop-row", "truncate",
                     "bytes", "header", "empty"))
    if op == "empty" or not lines:
        return "", ["emptied"]
    if op == "truncate":
        cut = rng.randrange(len(text))
        return text[:cut], [f"cut at character {cut}"]
    row = rng.randrange(len(lines))
    cells = lines[row].split(",")
    col = rng.randrange(len(cells))
    if op == "cell":
        cells[col] = rng.choice(HOSTILE_CELLS)
    elif op == "drop-cell":
        del cells[col]
    elif op == "add-cell":
        cells.insert(col, rng.choice(HOSTILE_CELLS))
    elif op == "double-row":
        lines.insert(row, lines[row])
    elif op == "drop-row":
        del lines[row]
        return "\n".join(lines) + "\n", [f"{op} {row}"]
    elif op == "header":
        header = lines[0].split(",")
        a, b = rng.randrange(len(header)), rng.randrange(len(header))
        header[a], header[b] = header[b], header[a]
        lines[0] = ",".join(header)
        return "\n".join(lines) + "\n", [f"header columns {a} and {b} swapped"]
    elif op == "bytes":
        joined = "\n".join(lines) + "\n"
        cut = rng.randrange(len(joined))
        return joined[:cut].encode() + b"\xff\xfe" + joined[cut:].encode(), [f"non-UTF-8 bytes at {cut}"]
    lines[row] = ",".join(cells)
    return "\n".join(lines) + "\n", [f"{op} row {row} column {col}"]

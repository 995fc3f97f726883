"""Safe YAML reading and writing shared by the file formats.

Every file is untrusted: YAML is read with ``yaml.safe_load`` only.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from handeye_cli.core.errors import DataError
from handeye_cli.io.atomic import atomic_write_text


def load_yaml_mapping(path: str | os.PathLike[str], what: str, error: type[DataError]) -> dict[str, Any]:
    """Read a YAML file that must hold a mapping; raise ``error`` with the path otherwise."""
    p = Path(path)
    if not p.is_file():
        raise error(f"{what} file {p} does not exist")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise error(f"{p}: cannot read the {what} file ({err})") from err
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f":{mark.line + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise error(f"{p}{where}: not valid YAML ({problem})") from err
    if not isinstance(data, dict):
        raise error(f"{p}: expected a YAML mapping of keys for a {what} file, got {type(data).__name__}")
    return data


def _plain(value: Any) -> Any:
    """Convert numpy scalars/arrays (recursively) to plain Python for YAML output."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float):
        return float(value)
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

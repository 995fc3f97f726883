"""Every YAML file handeye reads goes through io/yamlio.py: bounded size, aliases, nesting."""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys

import numpy as np
import pytest
import yaml

from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import DataError, ResultFileError
from handeye_cli.io import yamlio
from handeye_cli.io.yamlio import MAX_ALIAS_NODES, dump_yaml, load_yaml_mapping, parse_yaml, write_yaml


def billion_laughs(levels: int = 9, width: int = 9, key: str = "a") -> str:
    """The classic alias bomb: ``width ** levels`` strings from a few hundred bytes."""
    text = f"{key}: &l0 [" + ", ".join(['"lol"'] * width) + "]\n"
    for k in range(1, levels):
        text += f"k{k}: &l{k} [" + ", ".join([f"*l{k - 1}"] * width) + "]\n"
    return text


def test_alias_bomb_is_refused_at_once_naming_the_file(tmp_path, monkeypatch):
    def expanded(*args: object) -> None:
        raise AssertionError("the document was built: the alias bomb was expanded")

    # refused from the node graph, before the document is built (4.9e8 objects)
    monkeypatch.setattr(yamlio._Loader, "construct_document", expanded)
    path = tmp_path / "handeye.yaml"
    path.write_text(billion_laughs())
    with pytest.raises(ResultFileError) as err:
        load_yaml_mapping(path, "result", ResultFileError)
    message = str(err.value)
    # one pass over the 28 distinct nodes; the expansion's 9**9 strings are counted, not made
    assert "expand this 28-node document to 4.9e+08 nodes" in message
    assert message.startswith(f"{path}: YAML aliases")
    assert f"more than the {MAX_ALIAS_NODES} extra nodes allowed" in message and "\n" not in message


@pytest.mark.parametrize("text", ["a: &x [*x]", "a: &x {b: [1, *x]}", "a: &x [[[*x]]]"])
def test_recursive_aliases_are_refused(text):
    with pytest.raises(DataError, match="refers to a node that contains it"):
        parse_yaml(text, "f.yaml", DataError)


def test_a_few_aliases_and_merge_keys_still_read():
    text = "base: &b {square_length: 0.03}\nboard:\n  <<: *b\n  type: chessboard\nsame: *b\n"
    data = parse_yaml(text, "f.yaml", DataError)
    assert data["board"] == {"square_length": 0.03, "type": "chessboard"} and data["same"] == data["base"]
    # up to MAX_ALIAS_NODES extra nodes are fine: a hand-written file may repeat a block
    assert parse_yaml(billion_laughs(levels=3, width=9), "f.yaml", DataError)["k2"][0][0] == ["lol"] * 9


@pytest.mark.parametrize("text, message", [
    ("squares_x: 10\nsquares_y: 7\nsquares_x: 7\n", "f.yaml:3: the key 'squares_x' is given twice (lines 1 and 3)"),
    ("board:\n  type: charuco\n  marker_length: 0.022\n  marker_length: 0.02\n",
     "f.yaml:4: the key 'marker_length' is given twice (lines 3 and 4)"),
    ("a: {b: 1, b: 2}\n", "f.yaml:1: the key 'b' is given twice (line 1)"),
    ("- {x: 1}\n- {y: 1, y: 1}\n", "f.yaml:2: the key 'y' is given twice (line 2)"),
])
def test_a_key_given_twice_is_refused_naming_both_lines(text, message):
    # PyYAML keeps the last value silently: an edited file's first value would be lost unseen
    assert yaml.safe_load(text) is not None
    with pytest.raises(DataError) as refused:
        parse_yaml(text, "f.yaml", DataError)
    assert str(refused.value) == message + ": keep one of them"


def test_keys_that_differ_in_type_or_come_by_a_merge_are_not_twice():
    assert parse_yaml('1: int\n"1": text\n', "f.yaml", DataError) == {1: "int", "1": "text"}
    text = "base: &b {a: 1, b: 2}\nx:\n  <<: *b\n  a: 3\ny: *b\n"
    assert parse_yaml(text, "f.yaml", DataError)["x"] == {"a": 3, "b": 2}


def test_deep_nesting_is_refused_without_recursion_error():
    with pytest.raises(DataError, match="nest"):
        parse_yaml("a: " + "[" * 5000 + "]" * 5000, "f.yaml", DataError)
    with pytest.raises(DataError, match=f"more than the {yamlio.MAX_YAML_DEPTH} allowed"):
        parse_yaml("a: " + "[" * 200 + "]" * 200, "f.yaml", DataError)


@pytest.mark.parametrize(
    "text, message",
    [
        ("a: 2024-02-30", "day is out of range"),  # a date the safe loader cannot build: ValueError
        ("a: " + "1" * 5000, "a value cannot be read"),  # beyond Python's int-string limit
        ("a: !!binary zz$$", "not valid YAML"),
        ("? [1, 2]\n: 3", "not valid YAML"),
        ("a: !!python/object:os.system x", "not valid YAML"),
        ("a: [1, 2\nb: 3", "f.yaml:2: not valid YAML"),
    ],
)
def test_values_the_loader_cannot_build_are_one_error(text, message):
    with pytest.raises(DataError, match=message) as err:
        parse_yaml(text, "f.yaml", DataError)
    assert "\n" not in str(err.value)


def test_size_limit_is_checked_before_parsing(tmp_path, monkeypatch):
    monkeypatch.setattr(yamlio, "MAX_YAML_BYTES", 1024)
    path = tmp_path / "board.yaml"
    path.write_text("a: 1\n" * 1000)
    with pytest.raises(DataError, match="the board file is larger than"):
        load_yaml_mapping(path, "board", DataError)


def test_fifo_and_folder_are_refused_without_blocking(tmp_path):
    fifo = tmp_path / "session.yaml"
    os.mkfifo(fifo)
    with pytest.raises(DataError, match=r"is a FIFO \(named pipe\), not a regular file"):
        load_yaml_mapping(fifo, "session", DataError)
    (tmp_path / "dir.yaml").mkdir()
    with pytest.raises(DataError, match="is a folder, not a regular file"):
        load_yaml_mapping(tmp_path / "dir.yaml", "session", DataError)
    with pytest.raises(DataError, match="does not exist"):
        load_yaml_mapping(tmp_path / "none.yaml", "session", DataError)


def test_not_utf8_names_the_line(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_bytes(b"a: 1\nb: caf\xe9\n")
    with pytest.raises(DataError, match=r"s.yaml:2: the session file is not UTF-8"):
        load_yaml_mapping(path, "session", DataError)


def test_an_opencv_filestorage_file_is_named_as_such(tmp_path):
    """A camera file given where a result file goes: the error says what the file is."""
    from handeye_cli.io.camera_file import write_camera
    from handeye_cli.io.result_file import load_result

    camera = tmp_path / "camera.yaml"
    write_camera(camera, CameraIntrinsics(np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]]), np.zeros(5)))
    assert camera.read_text().startswith("%YAML:1.0")
    with pytest.raises(ResultFileError, match=r"camera.yaml: an OpenCV FileStorage file .*, not a result file"):
        load_result(camera)


def test_names_that_are_not_utf8_are_written_escaped(tmp_path):
    # a file name Python decoded with surrogateescape (bytes b"img\xff.png")
    name = os.fsdecode(b"img\xff.png")
    text = dump_yaml({"used": [name], name: 1})
    assert "img\\xff.png" in text
    write_yaml(tmp_path / "r.yaml", {"used": [name]})
    assert yaml.safe_load((tmp_path / "r.yaml").read_text()) == {"used": ["img\\xff.png"]}


def test_the_spared_reader_regex_refuses_the_same_code_points_as_pyyamls():
    every_code_point = "".join(map(chr, range(0x110000)))
    pyyaml = re.compile(yamlio.PYYAML_NON_PRINTABLE)
    listed = re.compile(yamlio.NON_PRINTABLE_AS_LISTED)
    refused = [m.start() for m in pyyaml.finditer(every_code_point)]
    assert [m.start() for m in listed.finditer(every_code_point)] == refused
    assert len(refused) == 2111 and 0x07 in refused and 0xD800 in refused and 0x85 not in refused


def test_yaml_imported_through_yamlio_takes_the_spared_regex_and_pyyaml_still_writes_its_own():
    # fresh processes: the regex is put in re's cache before PyYAML is first imported
    def pattern_after(statement: str) -> str:
        code = f"{statement}; import yaml; print(ascii(yaml.reader.Reader.NON_PRINTABLE.pattern))"
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        return str(ast.literal_eval(out.stdout.strip()))

    assert pattern_after("import os") == yamlio.PYYAML_NON_PRINTABLE  # the installed PyYAML's own pattern
    assert pattern_after("import handeye_cli.io.yamlio") == yamlio.NON_PRINTABLE_AS_LISTED


def test_the_pure_python_reader_still_refuses_a_control_character():
    with pytest.raises(yaml.reader.ReaderError, match="special characters are not allowed"):
        yaml.load("a: b\x07c\n", Loader=yaml.SafeLoader)
    assert yaml.load("a: b\u00e9\U0001F600\n", Loader=yaml.SafeLoader) == {"a": "b\u00e9\U0001F600"}

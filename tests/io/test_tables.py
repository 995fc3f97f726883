"""The delimited text table reader (:mod:`handeye_cli.io.tables`): rows, line numbers, fields."""

from __future__ import annotations

import pytest

from handeye_cli.core.errors import PoseFileError
from handeye_cli.io.tables import field_value, header_index, open_table, read_text_rows, shortened


@pytest.mark.parametrize("delim, sniffed", [(",", ","), (";", ";"), ("\t", "\t"), ("  ", None)])
def test_the_delimiter_is_sniffed_from_the_header(tmp_path, delim, sniffed):
    header = delim.join(["rz", "ry", "rx", "z", "y", "x", "extra"])
    row = delim.join(["0.3", "0.2", "0.1", "0.5", "0.4", "0.25", "junk"])
    (tmp_path / "p.csv").write_text(f"# a comment\n\n{header}\n\n{row}\n# another\n")
    rows, found = read_text_rows(tmp_path / "p.csv", "robot pose file")
    assert found == sniffed
    # blank and # lines are skipped; line numbers are the file's
    assert rows == [(3, ["rz", "ry", "rx", "z", "y", "x", "extra"]),
                    (5, ["0.3", "0.2", "0.1", "0.5", "0.4", "0.25", "junk"])]


def test_quoted_fields_a_byte_order_mark_and_stripped_fields(tmp_path):
    (tmp_path / "p.csv").write_bytes('\ufeffimage, x\n"a,b.png", 0.4 \n'.encode())
    rows, delim = read_text_rows(tmp_path / "p.csv", "robot pose file")
    assert delim == "," and rows == [(1, ["image", "x"]), (2, ["a,b.png", "0.4"])]


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n"])
def test_a_table_without_a_header_is_empty(tmp_path, text):
    (tmp_path / "p.csv").write_text(text)
    with pytest.raises(PoseFileError, match=r"p.csv: the robot pose file is empty; expected a header row"):
        read_text_rows(tmp_path / "p.csv", "robot pose file")


def test_a_missing_or_unreadable_table_names_what_it_is(tmp_path):
    with pytest.raises(PoseFileError, match=r"^recording .*none.csv does not exist"):
        open_table(tmp_path / "none.csv", "recording")
    (tmp_path / "folder.csv").mkdir()
    with pytest.raises(PoseFileError, match=r"^robot pose file .*folder.csv is a folder"):
        read_text_rows(tmp_path / "folder.csv", "robot pose file")


@pytest.mark.parametrize(
    "text, column, message",
    [
        ("x,y,z\n0.1,0.2,abc\n", "z", r"p.csv:2: column 'z': 'abc' is not a number \(field 3\)"),
        ("x,y,z\n0.1,0.2,0.3\n0.1,nan,0.3\n", "y",
         r"p.csv:3: column 'y' is nan \(field 2\); every value must be finite"),
        ("x;y;z\n0.4;1e400;0\n", "y", r"p.csv:2: column 'y' is 1e400 \(field 2\); every value must be finite"),
        ("x,y,z\n0.1,0.2\n", "z", r"p.csv:2: column 'z' is empty \(field 3; the row has 2 of 3 fields\)"),
        ("x,y,z\n0.1,,0.3\n", "y", r"p.csv:2: column 'y' is empty \(field 2; the row has 3 of 3 fields\)"),
        ("x,y,z\n0.1,0.2," + "9" * 500 + "x\n", "z", r"column 'z': '9{40}\.\.\.\(501 characters\)' is not a number"),
        # a spreadsheet's export in a locale with decimal commas: fields split on ';', the comma named
        ("x;y;z\n0,1;-0,392004437;0,3\n", "y", r"p.csv:2: column 'y': '-0,392004437' is not a number \(field 2\): "
         r"a decimal comma; write the file's decimals with a point \(-0\.392004437\)"),
        ("x;y;z\n0.1;1,2,3;0.3\n", "y", r"column 'y': '1,2,3' is not a number \(field 2\)$"),
    ],
)
def test_field_values_name_file_line_and_column(tmp_path, text, column, message):
    path = tmp_path / "p.csv"
    path.write_text(text)
    rows, _ = read_text_rows(path, "robot pose file")
    (header_line, header), *data = rows
    index = header_index(path, header_line, header)
    with pytest.raises(PoseFileError, match=message):
        for line, fields in data:
            field_value(path, line, fields, index[column], column, len(header))


def test_field_value_reads_numbers():
    assert field_value("p.csv", 2, ["0.25", "-1e-3", " 7 "], 1, "y", 3) == -1e-3
    assert field_value("p.csv", 2, ["0.25", "-1e-3", " 7 "], 2, "z", 3) == 7.0


def test_header_names_are_lower_cased_and_given_once():
    assert header_index("p.csv", 1, ["Image", ' "X" ', "y"]) == {"image": 0, "x": 1, "y": 2}
    assert header_index("p.csv", 1, ["Image", "X"], lower=False) == {"Image": 0, "X": 1}
    with pytest.raises(PoseFileError, match=r"p.csv:4: column 'x' appears twice in the header \(fields 1 and 3\)"):
        header_index("p.csv", 4, ["x", "y", "X"])


def test_shortened_keeps_messages_short():
    assert shortened("abc") == "abc"
    assert shortened("a" * 41) == "a" * 40 + "...(41 characters)"
    assert shortened("abcdef", 3) == "abc...(6 characters)"

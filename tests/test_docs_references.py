"""Every Sphinx-style reference in the package's docstrings and comments, docs/*.md and
README.md names something that exists.

A reference is ``:role:`target``` with role ``mod``, ``func``, ``class``, ``meth``,
``data``, ``attr`` or ``exc``, resolved the way Sphinx's Python domain resolves it:

* ``~`` (show the last part only) and an explicit title (``title <target>``) are
  stripped, and so are a trailing ``()`` and a leading ``.``;
* a dotted target is the longest importable module prefix, then attributes of it
  (``handeye_cli.io.session.resolve_session``, ``handeye_cli.io.session_writer.SessionWriter.undo``);
* a target without a module part is looked up in the classes the reference sits in
  (innermost first), then in the module it is written in, then among the builtins
  (``ValueError``); in the Markdown files it must be dotted.

An attribute exists when ``getattr`` finds it, or when the class declares it: an
annotation (dataclass fields), or an assignment ``self.name = ...`` in its source.
"""

from __future__ import annotations

import ast
import builtins
import importlib
import inspect
import re
import textwrap
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "handeye_cli"
MARKDOWN = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]

#: ``:role:`target```; a reference may break across lines in a docstring
REFERENCE = re.compile(r":(mod|func|class|meth|data|attr|exc):`([^`]+)`")


@dataclass(frozen=True)
class Reference:
    """One reference: where it is written, its role and target, and the scope it resolves in."""

    where: str  # file:line
    role: str
    target: str
    module: str | None  # the module it is written in (None in Markdown)
    classes: tuple[str, ...] = ()  # qualified names of the enclosing classes, innermost first


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts).removesuffix(".__init__")


def _class_spans(tree: ast.Module) -> list[tuple[int, int, str]]:
    """(first line, last line, qualified name) of every class in a module, nested ones included."""
    spans = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.ClassDef):
                name = f"{prefix}{child.name}"
                spans.append((child.lineno, child.end_lineno or child.lineno, name))
                visit(child, f"{name}.")
            elif isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                visit(child, f"{prefix}{child.name}.<locals>.")

    visit(tree, "")
    return spans


def references_in(text: str, where: str, module: str | None, spans: list[tuple[int, int, str]]) -> list[Reference]:
    found = []
    for match in REFERENCE.finditer(text):
        line = text.count("\n", 0, match.start()) + 1
        inside = sorted((s for s in spans if s[0] <= line <= s[1]), key=lambda s: s[0], reverse=True)
        found.append(Reference(f"{where}:{line}", match.group(1), " ".join(match.group(2).split()), module,
                               tuple(name for _, _, name in inside if "<locals>" not in name)))
    return found


def all_references() -> list[Reference]:
    refs = []
    for path in sorted(PACKAGE.rglob("*.py")):
        text = path.read_text()
        refs += references_in(text, str(path.relative_to(ROOT)), module_name(path), _class_spans(ast.parse(text)))
    for path in MARKDOWN:
        refs += references_in(path.read_text(), str(path.relative_to(ROOT)), None, [])
    return refs


def _import(name: str) -> ModuleType | None:
    try:
        return importlib.import_module(name)
    except ImportError:
        return None


def _declares(cls: type, name: str) -> bool:
    """True when ``cls`` (or a base) annotates ``name`` or assigns ``self.name`` in its source."""
    for klass in inspect.getmro(cls):
        if name in getattr(klass, "__annotations__", {}):
            return True
        try:
            source = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        for node in ast.walk(ast.parse(source)):
            targets = node.targets if isinstance(node, ast.Assign) else (
                [node.target] if isinstance(node, (ast.AnnAssign, ast.AugAssign)) else [])
            if any(isinstance(t, ast.Attribute) and t.attr == name and isinstance(t.value, ast.Name)
                   and t.value.id == "self" for t in targets):
                return True
    return False


def _attribute(owner: object, name: str) -> tuple[bool, object]:
    """(found, value): ``getattr``, else a declared attribute of a class (value None)."""
    try:
        return True, getattr(owner, name)
    except AttributeError:
        pass
    if isinstance(owner, type) and _declares(owner, name):
        return True, None
    return False, None


def _walk(owner: object, parts: list[str]) -> bool:
    """True when the attribute chain ``parts`` exists on ``owner``."""
    for k, part in enumerate(parts):
        found, value = _attribute(owner, part)
        if not found:
            return False
        if value is None and k < len(parts) - 1:
            return False  # a declared attribute has no value to look further into
        owner = value
    return True


def _resolve_dotted(target: str) -> bool:
    parts = target.split(".")
    for cut in range(len(parts), 0, -1):
        module = _import(".".join(parts[:cut]))
        if module is not None:
            return _walk(module, parts[cut:])
    return False


def resolves(ref: Reference) -> bool:
    """True when the reference names something that exists (see the module docstring)."""
    target = ref.target
    if "<" in target and target.endswith(">"):
        target = target[target.rindex("<") + 1:-1]
    target = target.removeprefix("~").removeprefix(".").removesuffix("()")
    if not re.fullmatch(r"[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*", target):
        return False
    if ref.role == "mod":
        return _import(target) is not None
    if ref.module is not None:
        module = importlib.import_module(ref.module)
        parts = target.split(".")
        scopes = [cls.split(".") for cls in ref.classes] + [[]]  # the enclosing classes, innermost first
        if any(_walk(module, scope + parts) for scope in scopes) or _walk(builtins, parts):
            return True
    return "." in target and _resolve_dotted(target)


REFERENCES = all_references()


def test_the_scan_finds_the_references():
    # the pattern and the file lists see what is written: hundreds of references in the package
    assert len(REFERENCES) > 300
    assert {r.role for r in REFERENCES} >= {"mod", "func", "class", "meth", "data", "attr"}


def test_every_reference_resolves():
    broken = [f"{r.where}: :{r.role}:`{r.target}`" for r in REFERENCES if not resolves(r)]
    assert not broken, "references to nothing:\n" + "\n".join(broken)


@pytest.mark.parametrize("role, target, module, classes", [
    ("func", "handeye_cli.io.session.resolve_session", None, ()),
    ("func", "~handeye_cli.io.session.resolve_session", None, ()),
    ("meth", "handeye_cli.io.session_writer.SessionWriter.undo", None, ()),
    ("func", "resolve_session", "handeye_cli.io.session", ()),
    ("func", ".resolve_session()", "handeye_cli.io.session", ()),
    ("meth", "undo", "handeye_cli.io.session_writer", ("SessionWriter",)),
    ("attr", "run", "handeye_cli.io.session_writer", ("SessionWriter",)),  # assigned in __init__
    ("attr", "handeye_cli.io.session_writer.Sample.image", None, ()),  # a dataclass field without default
    ("exc", "ValueError", "handeye_cli.io.session", ()),
    ("mod", "handeye_cli.io.tables", None, ()),
    ("class", "the writer <handeye_cli.io.session_writer.SessionWriter>", None, ()),
])
def test_what_resolves(role, target, module, classes):
    assert resolves(Reference("here:1", role, target, module, classes))


@pytest.mark.parametrize("role, target, module, classes", [
    ("mod", "handeye_cli.timesync", None, ()),  # core.timesync is the module
    ("func", "handeye_cli.io.session.no_such_function", None, ()),
    ("func", "no_such_function", "handeye_cli.io.session", ()),
    ("meth", "SessionWriter.no_such_method", "handeye_cli.io.session_writer", ()),
    ("attr", "no_such_attribute", "handeye_cli.io.session_writer", ("SessionWriter",)),
    ("func", "resolve_session", None, ()),  # in Markdown a name needs its module
    ("class", "not a name", "handeye_cli.io.session", ()),
])
def test_what_does_not_resolve(role, target, module, classes):
    assert not resolves(Reference("here:1", role, target, module, classes))


def test_a_planted_broken_reference_is_found():
    """A typo in a module's docstring or in a Markdown page is listed, with where it is written."""
    source = ('"""See :func:`handeye_cli.io.session.resolve_session`\nand\n'
              ':func:`handeye_cli.io.sesion.resolve_session`."""\n\n\nclass Writer:\n'
              '    """:meth:`undo` and :meth:`close`."""\n\n    def close(self):\n        pass\n')
    refs = references_in(source, "planted.py", "handeye_cli.io.session", _class_spans(ast.parse(source)))
    assert [(r.where, resolves(r)) for r in refs] == [("planted.py:1", True), ("planted.py:3", False),
                                                     ("planted.py:7", False), ("planted.py:7", False)]
    markdown = "Read by `x` (:func:`handeye_cli.io.session.read_session_setup`, :class:`handeye_cli.io.Nothing`)."
    assert [resolves(r) for r in references_in(markdown, "page.md", None, [])] == [True, False]

"""``@record`` behaves as ``@dataclass(frozen=True)`` (and ``eq=False``, ``frozen=False``) does.

Each test builds the same class twice, once with the standard decorator and once with
``record``, and checks they answer alike; then what the records of the package rely on.
"""

from __future__ import annotations

import copy
import dataclasses
import pickle
import re
from pathlib import Path

import numpy as np
import pytest

from handeye_cli.core.records import record

PACKAGE = Path(__file__).resolve().parents[2] / "handeye_cli"


def twins(frozen: bool = True, eq: bool = True) -> tuple[type, type]:
    """The same class body under @dataclass and under @record."""

    def body() -> type:
        class Pose:
            """A pose (the docstring dataclass would otherwise make from the signature)."""

            name: str
            x_m: float = 0.0
            tags: tuple[str, ...] = ()
            hidden: int = dataclasses.field(default=7, repr=False, compare=False)
            points: list[float] = dataclasses.field(default_factory=list)

        return Pose

    std = dataclasses.dataclass(frozen=frozen, eq=eq)(body())
    ours = record(frozen=frozen, eq=eq)(body())
    return std, ours


def outcome(fn):  # the value, or the type of the error raised
    try:
        return fn()
    except Exception as err:  # noqa: BLE001 - the error is the answer compared
        return type(err)


def test_a_frozen_record_answers_as_a_frozen_dataclass():
    std, ours = twins()
    a, b = std("p", 1.5, ("t",), points=[1.0]), ours("p", 1.5, ("t",), points=[1.0])
    assert repr(b) == repr(a) and repr(b).endswith(".Pose(name='p', x_m=1.5, tags=('t',), points=[1.0])")
    assert [f.name for f in dataclasses.fields(b)] == [f.name for f in dataclasses.fields(a)]
    assert dataclasses.is_dataclass(b) and dataclasses.asdict(b) == dataclasses.asdict(a)
    assert dataclasses.astuple(b) == dataclasses.astuple(a)
    assert b.__match_args__ == a.__match_args__
    for cls in (std, ours):
        p, q = cls("p", 1.0), cls("p", 1.0, hidden=9)  # hidden is not compared
        assert p == q and not (p != q) and p != cls("r", 1.0)
        assert (p == "p") is False and p.__eq__("p") is NotImplemented
    # a list field is unhashable under both
    assert outcome(lambda: hash(ours("p"))) is outcome(lambda: hash(std("p"))) is TypeError

    @dataclasses.dataclass(frozen=True)
    class S:
        name: str
        x_m: float = 0.0
        hidden: int = dataclasses.field(default=7, compare=False)

    @record
    class R:
        name: str
        x_m: float = 0.0
        hidden: int = dataclasses.field(default=7, compare=False)

    # hashed as the standard class hashes: the tuple of the compared fields
    assert hash(R("p", 1.0, 3)) == hash(S("p", 1.0, 4)) == hash(("p", 1.0))
    assert len({R("p"), R("p", hidden=1), R("q")}) == 2


def test_a_frozen_record_cannot_be_changed():
    std, ours = twins()
    for cls in (std, ours):
        p = cls("p", 1.0)
        with pytest.raises(dataclasses.FrozenInstanceError, match="cannot assign to field 'x_m'"):
            p.x_m = 2.0
        with pytest.raises(dataclasses.FrozenInstanceError, match="cannot assign to field 'other'"):
            p.other = 1  # not a field either
        with pytest.raises(dataclasses.FrozenInstanceError, match="cannot delete field 'x_m'"):
            del p.x_m
        assert p.x_m == 1.0
        q = dataclasses.replace(p, x_m=3.0)
        assert (q.name, q.x_m, p.x_m) == ("p", 3.0, 1.0)


def test_array_fields_compare_as_under_dataclass():
    """Two records holding equal arrays raise on ==, as a dataclass's tuple comparison does;
    the same array object compares equal (identity first)."""

    @dataclasses.dataclass(frozen=True)
    class S:
        a: np.ndarray

    @record
    class R:
        a: np.ndarray

    for cls in (S, R):
        x = np.arange(3.0)
        assert cls(x) == cls(x)
        assert outcome(lambda cls=cls: cls(np.arange(3.0)) == cls(np.arange(3.0))) is ValueError
        assert outcome(lambda cls=cls: hash(cls(np.arange(3.0)))) is TypeError


def test_identity_and_mutable_records():
    std, ours = twins(eq=False)
    for cls in (std, ours):
        p = cls("p")
        assert p == p and p != cls("p") and hash(p) == object.__hash__(p)
        with pytest.raises(dataclasses.FrozenInstanceError):
            p.name = "q"
    std, ours = twins(frozen=False)
    for cls in (std, ours):
        p = cls("p")
        p.x_m = 4.0
        p.extra = 1
        del p.extra
        assert p == cls("p", 4.0) and cls.__hash__ is None
        assert outcome(lambda p=p: hash(p)) is TypeError
    assert repr(ours("p")) == repr(std("p"))


def test_methods_of_the_class_body_are_kept_and_post_init_may_set_fields():
    @record
    class Angle:
        deg: float
        rad: float = dataclasses.field(init=False)

        def __post_init__(self) -> None:
            object.__setattr__(self, "rad", np.deg2rad(self.deg))

        def __repr__(self) -> str:
            return f"{self.deg} deg"

        def __hash__(self) -> int:
            return 5

    a = Angle(180.0)
    assert a.rad == pytest.approx(np.pi) and repr(a) == "180.0 deg" and hash(a) == 5
    assert a == Angle(180.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.rad = 0.0

    @record
    class OwnEq:
        v: int

        def __eq__(self, other: object) -> bool:
            return True

    # a body with __eq__ and no __hash__: hashed from the fields, as frozen dataclasses are
    assert OwnEq(1) == OwnEq(2) and hash(OwnEq(3)) == hash((3,))
    with pytest.raises(TypeError, match="cannot define __setattr__"):

        @record
        class Bad:
            v: int

            def __setattr__(self, name: str, value: object) -> None:
                pass


def test_subclasses_copies_and_pickles():
    @record
    class Base:
        a: int

    @record
    class Child(Base):
        b: int = 2

    c = Child(1)
    assert repr(c).endswith(".Child(a=1, b=2)") and c == Child(1, 2) and c != Base(1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.b = 3
    for d in (copy.copy(c), copy.deepcopy(c)):
        assert d == c and d is not c
    p = pickle.loads(pickle.dumps(_Pickled(1.0, (2,))))
    assert p == _Pickled(1.0, (2,))
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.value = 2.0

    class Plain(Base):  # not decorated: its base's fields
        pass

    assert repr(Plain(4)).endswith(".Plain(a=4)") and Plain(4) == Plain(4)


@record
class _Pickled:
    value: float
    ids: tuple[int, ...]


def test_the_package_defines_its_value_classes_with_record():
    """``@dataclass`` compiles six methods per class at import (core/records.py); the package's
    classes use ``@record``, so a folder solve does not pay that again."""
    decorator = re.compile(r"\s*@(dataclasses\.)?dataclass\b")
    uses = [f"{p.relative_to(PACKAGE)}:{n}" for p in sorted(PACKAGE.rglob("*.py"))
            for n, line in enumerate(p.read_text().splitlines(), 1) if decorator.match(line)]
    assert uses == []

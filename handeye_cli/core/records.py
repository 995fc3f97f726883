"""``@record``: a dataclass whose methods are shared, not compiled per class at import.

Every value class of handeye (boards, cameras, observations, options, results) is a
dataclass: :func:`dataclasses.fields`, :func:`dataclasses.replace` and
:func:`dataclasses.asdict` work on it. ``@record`` is ``@dataclass(frozen=True)``;
``@record(eq=False)`` compares by identity, ``@record(frozen=False)`` is a plain ``@dataclass``.
The classes behave as the standard decorator's (tests/core/test_records.py compares them):

- **frozen**: assigning or deleting an attribute raises
  :class:`dataclasses.FrozenInstanceError`; ``__init__`` sets each field once and
  ``__post_init__`` may set one with ``object.__setattr__``, as with ``frozen=True``;
- ``==`` compares the classes and then the tuples of the compared fields (two array
  fields raise, as they do under ``@dataclass``), ``hash()`` hashes that tuple (a mutable
  record is unhashable), ``repr()`` names the class and the fields shown;
- a method written in the class body (``__repr__``, ``__eq__``, ``__hash__``) is kept.

Why: Python (3.10-3.12) compiles each dataclass's ``__init__``, ``__repr__``, ``__eq__``,
``__hash__``, ``__setattr__`` and ``__delattr__`` from generated source when the class is
defined. A folder solve defines 47 of them: 112 kB of source, 40 ms of a ~90 ms import
(benchmarks/RESULTS.md, issue 28). Here only a short ``__init__`` is generated per class,
and the other methods are the functions below, written once.
"""

from __future__ import annotations

import dataclasses
import reprlib
from collections.abc import Callable
from dataclasses import FrozenInstanceError
from typing import TYPE_CHECKING, Any, TypeVar, overload

T = TypeVar("T")

#: The class attribute holding a record's field names: (all, shown by repr, compared, hashed).
_NAMES = "__record_names__"


_Names = tuple[frozenset[str], tuple[str, ...], tuple[str, ...], tuple[str, ...]]


def _field_names(cls: type) -> _Names:
    fs = dataclasses.fields(cls)
    return (frozenset(f.name for f in fs), tuple(f.name for f in fs if f.repr), tuple(f.name for f in fs if f.compare),
            tuple(f.name for f in fs if (f.compare if f.hash is None else f.hash)))


def _names(cls: type) -> _Names:
    names: _Names | None = cls.__dict__.get(_NAMES)
    if names is None:  # a subclass not decorated itself: its fields are its base's
        names = _field_names(cls)
        type.__setattr__(cls, _NAMES, names)
    return names


def _frozen_setattr(self: Any, name: str, value: Any) -> None:
    # __init__ sets each field once; nothing is assigned after it
    if name in _names(type(self))[0] and name not in self.__dict__:
        object.__setattr__(self, name, value)
        return
    raise FrozenInstanceError(f"cannot assign to field {name!r}")


def _frozen_delattr(self: Any, name: str) -> None:
    raise FrozenInstanceError(f"cannot delete field {name!r}")


def _eq(self: Any, other: object) -> Any:
    if other.__class__ is self.__class__:
        compared = _names(type(self))[2]
        return tuple(getattr(self, n) for n in compared) == tuple(getattr(other, n) for n in compared)
    return NotImplemented


def _hash(self: Any) -> int:
    return hash(tuple(getattr(self, n) for n in _names(type(self))[3]))


@reprlib.recursive_repr()
def _repr(self: Any) -> str:
    shown = ", ".join(f"{n}={getattr(self, n)!r}" for n in _names(type(self))[1])
    return f"{self.__class__.__qualname__}({shown})"


def _make_record(cls: type[T], frozen: bool, eq: bool) -> type[T]:
    own = cls.__dict__
    keep = {name for name in ("__repr__", "__eq__") if name in own}
    # a class body with __eq__ and no __hash__ has __hash__ = None, which is not a hash of its own
    if "__hash__" in own and not (own["__hash__"] is None and "__eq__" in own):
        keep.add("__hash__")
    if frozen and ("__setattr__" in own or "__delattr__" in own):
        raise TypeError(f"a frozen record cannot define __setattr__ or __delattr__: {cls.__qualname__}")
    cls = dataclasses.dataclass(cls, repr=False, eq=False)
    type.__setattr__(cls, _NAMES, _field_names(cls))
    methods: dict[str, Any] = {"__repr__": _repr}
    if eq:
        # as @dataclass: with eq a frozen class hashes its fields, a mutable one is unhashable
        methods.update({"__eq__": _eq, "__hash__": _hash if frozen else None})
    if frozen:
        methods.update({"__setattr__": _frozen_setattr, "__delattr__": _frozen_delattr})
    for name, method in methods.items():
        if name not in keep:
            type.__setattr__(cls, name, method)
    return cls


if TYPE_CHECKING:  # type checkers read @record as the dataclass it is (PEP 681)
    from typing_extensions import dataclass_transform

    @overload
    def record(cls: type[T], /) -> type[T]: ...

    @overload
    def record(*, frozen: bool = True, eq: bool = True) -> Callable[[type[T]], type[T]]: ...

    @dataclass_transform(frozen_default=True, eq_default=True, field_specifiers=(dataclasses.field,))
    def record(cls: type[T] | None = None, /, *, frozen: bool = True,
               eq: bool = True) -> type[T] | Callable[[type[T]], type[T]]: ...
else:
    def record(cls=None, /, *, frozen=True, eq=True):
        """``@record``: ``@dataclass(frozen=True)``; ``@record(eq=False)``, ``@record(frozen=False)``."""
        if cls is None:
            return lambda c: _make_record(c, frozen, eq)
        return _make_record(cls, frozen, eq)

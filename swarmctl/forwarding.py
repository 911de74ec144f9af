"""Attributes that read (and, if asked, write) an attribute of one of the object's parts.

``target = forwarded[FormationTarget | None]("state.target")`` in a class body is the read-only property
``return self.state.target``: it reads the part each time, so a part replaced later is the one read.
"""

from __future__ import annotations

from typing import Generic, TypeVar, cast, overload

__all__ = ["forwarded"]

T = TypeVar("T")


class forwarded(Generic[T]):
    """A property ``return self.<part>.<name>`` for ``path`` ``"part.name"``; with ``writable``, assigning it sets
    the part's attribute; otherwise assigning raises AttributeError, as a property without a setter does.
    ``copy``: the value read is ``.copy()`` of the part's (an array the caller may change freely)."""

    def __init__(self, path: str, doc: str | None = None, *, writable: bool = False, copy: bool = False) -> None:
        part, _, name = path.partition(".")
        if not part or not name or "." in name:
            raise ValueError(f"forwarded needs a path 'part.name', got {path!r}")
        self.part = part
        self.name = name
        self.writable = writable
        self.copy = copy
        self.attribute = name
        self.__doc__ = doc

    def __set_name__(self, owner: type, name: str) -> None:
        self.attribute = name

    @overload
    def __get__(self, obj: None, owner: type | None = None) -> forwarded[T]: ...

    @overload
    def __get__(self, obj: object, owner: type | None = None) -> T: ...

    def __get__(self, obj: object | None, owner: type | None = None) -> forwarded[T] | T:
        if obj is None:
            return self
        value = getattr(getattr(obj, self.part), self.name)
        return cast(T, value.copy() if self.copy else value)

    def __set__(self, obj: object, value: T) -> None:
        if not self.writable:
            raise AttributeError(f"property {self.attribute!r} of {type(obj).__name__!r} object has no setter")
        setattr(getattr(obj, self.part), self.name, value)

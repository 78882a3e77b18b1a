"""A registry: one table of named records, each added in one place (servo methods, sweep distributions).

Config validation, the laws, the plots and the sweep read a registry instead of if-chains
(docs/architecture.md: registries, not if-chains); a new method or distribution is one :meth:`Registry.register`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Generic, Protocol, TypeVar

__all__ = ["Registry"]


class _Named(Protocol):
    name: str


T = TypeVar("T", bound=_Named)


class Registry(Generic[T]):
    """Records of type ``record_type`` by their ``name``, in registration order.

    Parameters
    ----------
    kind : str
        What a record is (``"method"``, ``"distribution"``), for the messages.
    record_type : type
        The records' class (anything else is refused).
    unknown : callable
        ``unknown(name) -> Exception`` raised by :meth:`get` for a name not registered (it lists the
        registered names its own way).
    """

    def __init__(self, kind: str, record_type: type[T], unknown: Callable[[str], Exception]) -> None:
        self.kind, self.record_type, self._unknown = kind, record_type, unknown
        self._entries: dict[str, T] = {}
        #: Every record by name (read-only).
        self.view: Mapping[str, T] = MappingProxyType(self._entries)

    def register(self, entry: T, *, replace: bool = False) -> T:
        """Add ``entry`` and return it; ValueError if its name is taken and ``replace`` is false."""
        if not isinstance(entry, self.record_type):
            raise TypeError(f"register_{self.kind} takes a {self.record_type.__name__}, got {type(entry).__name__}")
        if entry.name in self._entries and not replace:
            raise ValueError(f"{self.kind} {entry.name!r} is already registered (pass replace=True to replace it)")
        self._entries[entry.name] = entry
        return entry

    def unregister(self, name: str) -> T:
        """Remove the record ``name`` and return it (e.g. after a test)."""
        entry = self.get(name)
        del self._entries[name]
        return entry

    def get(self, name: str) -> T:
        """The record ``name``; ``unknown(name)`` if there is none."""
        try:
            return self._entries[name]
        except (KeyError, TypeError):
            raise self._unknown(name) from None

    def names(self) -> tuple[str, ...]:
        """The registered names, in registration order."""
        return tuple(self._entries)

"""Which modules a controller file may use: ``forbidden_imports`` with ``allowed_imports`` as
exceptions, the longest matching rule winning (``controllers`` forbidden, ``controllers.base``
allowed: the base class and helpers yes, the built-in laws no)."""

from __future__ import annotations

from collections.abc import Iterable


def _match(module: str, rules: Iterable[str]) -> int:
    return max((len(r) for r in rules if module == r or module.startswith(r + ".")), default=-1)


def import_forbidden(module: str, forbidden: Iterable[str], allowed: Iterable[str] = ()) -> bool:
    forbidden, allowed = tuple(forbidden), tuple(allowed)
    return _match(module, forbidden) > _match(module, allowed)

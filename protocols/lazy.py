"""Public names of a package that load their module on first use (PEP 562), so that `import ident` or the
command line's `--help` costs no pandas, cvxpy, matplotlib or scipy.stats until something needs them."""

from __future__ import annotations

import importlib
from typing import Any, Callable

__all__ = ["lazy_exports"]


def lazy_exports(package: str, table: dict[str, str], namespace: dict[str, Any]) -> tuple[Callable, Callable]:
    """`__getattr__` and `__dir__` for `package` whose public names are `table`'s keys, each found in the
    module (relative to the package) its value names; a name once loaded is kept in `namespace`."""

    def __getattr__(name: str) -> Any:
        try:
            module = table[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = getattr(importlib.import_module(module, package), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(table))

    return __getattr__, __dir__

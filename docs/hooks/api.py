"""mkdocs hook: a page's line `::: package.__all__` becomes one mkdocstrings block per public name of the
package, each at the module that defines it (the packages export lazily, PEP 562, so griffe cannot follow
their names statically). The pages therefore list exactly each package's `__all__`."""

from __future__ import annotations

import importlib
import inspect
import re

_MARKER = re.compile(r"^::: (\w+)\.__all__\s*$", re.M)


def _where(package: str, name: str) -> str:
    """The dotted path of `package.name` where it is defined (functions and classes) or assigned."""
    pkg = importlib.import_module(package)
    obj = getattr(pkg, name)
    module = getattr(obj, "__module__", None) if inspect.isclass(obj) or inspect.isroutine(obj) else None
    if module is None or not module.startswith(package.split(".")[0]):
        module = importlib.import_module(pkg._EXPORTS[name], package).__name__
    return f"{module}.{name}"


def _expand(match: re.Match) -> str:
    package = match.group(1)
    names = importlib.import_module(package).__all__
    blocks = [f"::: {_where(package, name)}\n    options:\n      show_root_heading: true\n"
              for name in names]
    return "\n".join(blocks)


def on_page_markdown(markdown: str, page, config, files) -> str:
    return _MARKER.sub(_expand, markdown)

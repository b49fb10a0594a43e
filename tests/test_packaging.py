"""Every package of the source tree is installed: `pip install .` (not editable) once left protocols.formats out,
and springlike could not start, while the tests, importing the source tree, passed."""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_directory_is_listed_in_pyproject():
    text = (ROOT / "pyproject.toml").read_text()  # tomllib is 3.11+, and the project supports 3.10
    listed = set(ast.literal_eval(re.search(r"^packages = (\[.*?\])", text, re.M).group(1)))
    found = {".".join(p.parent.relative_to(ROOT).parts) for top in ("protocols", "synthetic", "ident", "reports")
             for p in (ROOT / top).rglob("__init__.py")}
    assert found == listed, (found - listed, listed - found)

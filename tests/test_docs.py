"""Issue 29, item 1: the documentation site builds strictly, the README stays short, and its tour runs as
written in an empty folder with the installed `springlike` (the tour once read a `subject.json` it never
said to write)."""

import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _env() -> dict[str, str]:
    return {**os.environ, "OPENBLAS_NUM_THREADS": "1", "NO_MKDOCS_2_WARNING": "1", "MPLBACKEND": "Agg"}


def _tour() -> str:
    """The shell block of the README's 'A short tour' section."""
    section = re.search(r"^## A short tour\n(.*?)(?=^## )", README, flags=re.S | re.M)
    assert section, "README has no '## A short tour' section"
    block = re.search(r"^```bash\n(.*?)^```", section.group(1), flags=re.S | re.M)
    assert block, "the tour has no ```bash block"
    return block.group(1)


def test_the_docs_build_strictly(tmp_path):
    missing = [m for m in ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python")
               if importlib.util.find_spec(m.split(".")[0]) is None]
    if missing:
        pytest.skip(f"the docs packages are not installed ({', '.join(missing)}): pip install '.[docs]'")
    out = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                         cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-4000:]
    # the API reference holds every public name of the four packages
    for package in ("protocols", "synthetic", "ident", "reports"):
        html = (tmp_path / "site" / "api" / package / "index.html").read_text()
        names = importlib.import_module(package).__all__
        absent = [n for n in names if not re.search(rf'id="{package}\.[\w.]*\b{re.escape(n)}"', html)]
        assert not absent, (package, absent)


def test_the_readme_is_short_and_links_into_the_docs():
    assert len(README.splitlines()) <= 250, len(README.splitlines())
    links = re.findall(r"\]\((docs/[^)#]+)(?:#[^)]*)?\)", README)
    assert links, "the README links no docs page"
    for link in links:
        assert (ROOT / link).is_file(), link
    # the two commands (CI runs the second: `.ci/run` installs ".[test]" and runs python -m pytest)
    assert 'python -m pip install . && springlike demo' in README
    assert 'python -m pip install ".[test]" && python -m pytest' in README


def test_the_readme_tour_runs_as_written(tmp_path):
    bindir = Path(sys.executable).parent
    exe = bindir / "springlike"
    if not exe.exists():
        found = shutil.which("springlike")
        if found is None:
            pytest.skip("springlike is not installed (no `springlike` on PATH): pip install .")
        bindir = Path(found).parent
    env = {**_env(), "PATH": f"{bindir}{os.pathsep}{os.environ.get('PATH', '')}"}
    work = tmp_path / "tour"
    work.mkdir()
    out = subprocess.run(["bash", "-e", "-o", "pipefail", "-c", _tour()], cwd=work, env=env,
                         capture_output=True, text=True, timeout=180)
    assert out.returncode == 0, (out.stdout[-2000:], out.stderr[-4000:])
    assert "Endpoint stiffness K" in out.stdout
    fit = json.loads((work / "fit.json").read_text())
    assert sum(fit["K"], []) == pytest.approx([400, -30, 50, 250], rel=0.05, abs=2.0)
    assert (work / "shared" / "rec.nwb").is_file()
    assert (work / "demo" / "ellipse.png").is_file()


#: Each `fit` option's default as the docs state it: (page, pattern whose group is the documented value).
DOCUMENTED_DEFAULTS = {
    "--variant": ("methods.md", r"Variants `(\w+)`\s+\(default\)"),
    "--cov": ("methods.md", r"\(`--cov`\) is by default \*\*(\w+)\*\*"),
    "--cutoff": ("methods.md", r"\(`--cutoff`, ([\d.]+) Hz\)"),
    "--band": ("methods.md", r"`--band LO,HI` \(Hz, default ([\d.]+,[\d.]+)\)"),
    "--max-lag": ("methods.md", r"\(`--max-lag`, default ([\d.]+) s\)"),
    "--spectrum": ("methods.md", r"\(`--spectrum (\w+)`, the default"),
    "--alpha": ("methods.md", r"`alpha` \(([\d.]+)\)"),
    "--min-ratio": ("methods.md", r"`min_ratio` \(([\d.]+)\)"),
    "--baseline-window": ("methods.md", r"\(baseline: the last ([\d.]+) s"),
}

#: What a choice's help says of its default, in the docs' words (the --cov of issue 29).
HELP_SAYS = {"--cov": "exact reference distribution (default)"}


def _same(documented: str, default) -> bool:
    if isinstance(default, (tuple, list)):
        return [float(v) for v in documented.split(",")] == [float(v) for v in default]
    if isinstance(default, float):
        return float(documented) == default
    return documented == str(default)


@pytest.mark.parametrize("option", sorted(DOCUMENTED_DEFAULTS))
def test_the_docs_and_the_help_say_the_same_default(option):
    """Issue 29: `fit --help` said --cov defaulted to the Bell-McCaffrey df while the README said the exact
    reference. The parser's default, its help text and the docs' sentence name one value."""
    from reports.cli import build_parser

    page, pattern = DOCUMENTED_DEFAULTS[option]
    text = " ".join((ROOT / "docs" / page).read_text().split())
    m = re.search(pattern, text)
    assert m, (page, pattern)
    sub = next(a for a in build_parser()._actions if a.__class__.__name__ == "_SubParsersAction")
    action = next(a for a in sub.choices["fit"]._actions if option in a.option_strings)
    assert _same(m.group(1), action.default), (option, m.group(1), action.default)
    shown = re.search(r"\(default:? ([^);]+)", " ".join((action.help or "").split()))
    if shown and action.choices is None:  # a help text that states its default states this one
        assert _same(shown.group(1).strip().split()[0].rstrip(","), action.default), (option, action.help)
    if option in HELP_SAYS:  # a choice's help describes its default in words
        assert HELP_SAYS[option] in " ".join(action.help.split()), (option, action.help)

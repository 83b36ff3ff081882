"""The documentation: the site builds offline with no warning, its API reference lists exactly
the public surface, every relative link of the README and of docs/ resolves, and the
examples index, the citation and the licence agree with the code.

The site is built once per module (`mkdocs build --strict` into a temporary folder, about
5 s) in a child process whose sockets cannot connect anywhere: a build that reached for the
network would fail here.
"""

from __future__ import annotations

import html
import importlib
import inspect
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import yaml
from markdown.extensions.toc import slugify as mkdocs_slugify

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
PACKAGES = ("qm_pin", "ocp")

# Run mkdocs with every outgoing connection refused (offline by construction).
_OFFLINE_MKDOCS = """
import socket, sys
def _refuse(self, *args, **kwargs):
    raise OSError("network access during the documentation build")
socket.socket.connect = _refuse
socket.socket.connect_ex = _refuse
socket.create_connection = lambda *a, **k: _refuse(None)
from mkdocs.__main__ import cli
sys.argv = ["mkdocs"] + sys.argv[1:]
cli()
"""


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    out = tmp_path_factory.mktemp("site")
    res = subprocess.run(
        [sys.executable, "-c", _OFFLINE_MKDOCS, "build", "--strict", "--clean",
         "--config-file", str(ROOT / "mkdocs.yml"), "--site-dir", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=300)
    return res, out


def test_site_builds_offline_and_strictly(site):
    res, out = site
    log = res.stdout + res.stderr
    assert res.returncode == 0, log[-4000:]
    warnings = [line for line in log.splitlines() if re.match(r"\s*(WARNING|ERROR)\b", line)]
    assert not warnings, "\n".join(warnings)
    for page in ("index.html", "getting-started/index.html", "urdf/index.html",
                 "benchmarks/index.html", "api/qm_pin/index.html", "api/ocp/index.html"):
        assert (out / page).stat().st_size > 2000, page
    # the included pages carry their sources' text
    bench = (out / "benchmarks" / "index.html").read_text(encoding="utf-8")
    assert "bench_sim.py" in bench and "--8&lt;--" not in bench and "--8<--" not in bench
    examples = (out / "examples" / "index.html").read_text(encoding="utf-8")
    assert "optimize_canonical.py" in examples


def _expected_surface(mod) -> set[str]:
    """The public names of a package: its __all__, else what does not start with '_' and is
    not a submodule."""
    if hasattr(mod, "__all__"):
        return set(mod.__all__)
    return {n for n, v in vars(mod).items() if not n.startswith("_") and not inspect.ismodule(v)}


@pytest.mark.parametrize("package", PACKAGES)
def test_api_reference_lists_exactly_the_public_surface(site, package):
    _, out = site
    mod = importlib.import_module(package)
    page = (out / "api" / package / "index.html").read_text(encoding="utf-8")
    ids = {html.unescape(m) for m in re.findall(r'id="([^"]+)"', page)}
    shown = {i.split(".", 1)[1] for i in ids if i.startswith(package + ".") and i.count(".") == 1}
    if not hasattr(mod, "__all__"):  # without __all__, dunder attributes are not surface
        shown = {n for n in shown if not n.startswith("__")}
    assert shown == _expected_surface(mod)


@pytest.mark.parametrize("package", PACKAGES)
def test_every_public_class_and_function_has_a_docstring(package):
    mod = importlib.import_module(package)
    assert inspect.getdoc(mod), package
    missing = [n for n in sorted(_expected_surface(mod))
               if (inspect.isclass(obj := getattr(mod, n)) or inspect.isroutine(obj)
                   or inspect.ismodule(obj)) and not inspect.getdoc(obj)]
    assert not missing, f"{package}: no docstring for {missing}"


# --- relative links -------------------------------------------------------------------------

_FENCE = re.compile(r"^(```|~~~)")
_LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
_SNIPPET = re.compile(r'^--8<--\s+"([^"]+)"\s*$')


def _prose_lines(text: str, inline_code: bool = False):
    """Lines outside fenced code blocks, with inline code removed unless ``inline_code``."""
    fenced = False
    for line in text.splitlines():
        if _FENCE.match(line.strip()):
            fenced = not fenced
            continue
        if not fenced:
            yield line if inline_code else re.sub(r"`[^`]*`", "", line)


def _expanded(path: Path) -> str:
    """The page's Markdown with its snippet includes (pymdownx.snippets) expanded."""
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        m = _SNIPPET.match(line.strip())
        out.append((ROOT / m.group(1)).read_text(encoding="utf-8") if m else line)
    return "\n".join(out)


def github_slug(title: str) -> str:
    """GitHub's heading anchor: lower case, punctuation dropped, each space a hyphen."""
    text = re.sub(r"`([^`]*)`", r"\1", title).strip().lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def site_slug(title: str) -> str:
    """The anchor MkDocs (Python-Markdown's toc) gives a heading."""
    return mkdocs_slugify(re.sub(r"`([^`]*)`", r"\1", title).strip(), "-")


def _anchors(path: Path, slug) -> set[str]:
    seen: dict[str, int] = {}
    anchors = set()
    for line in _prose_lines(_expanded(path), inline_code=True):
        m = re.match(r"^(#{1,6})\s+(.*?)\s*#*\s*$", line)
        if not m:
            continue
        base = slug(m.group(2))
        n = seen.get(base, 0)
        seen[base] = n + 1
        anchors.add(base if n == 0 else f"{base}-{n}" if slug is github_slug else f"{base}_{n}")
    return anchors


def _link_sources() -> list[tuple[Path, object]]:
    """(file, slug function of the renderer its links are followed in)."""
    return ([(ROOT / "README.md", github_slug)]
            + [(p, site_slug) for p in sorted(DOCS.rglob("*.md"))]
            + [(ROOT / "examples" / "README.md", github_slug),
               (ROOT / "benchmarks" / "README.md", github_slug),
               (ROOT / "CHANGELOG.md", github_slug)])


def _broken_links(path: Path, slug) -> list[str]:
    broken = []
    for line in _prose_lines(path.read_text(encoding="utf-8")):
        for target in _LINK.findall(line):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
                continue
            file_part, _, anchor = target.partition("#")
            dest = (path.parent / file_part).resolve() if file_part else path
            if not dest.exists():
                broken.append(f"{target}: no file {dest}")
            elif anchor:
                if dest.suffix != ".md":
                    broken.append(f"{target}: an anchor into a file that is not Markdown")
                elif anchor not in _anchors(dest, slug):
                    broken.append(f"{target}: no heading with anchor #{anchor} in {dest.name}")
    return broken


@pytest.mark.parametrize("path,slug", _link_sources(),
                         ids=lambda v: str(v.relative_to(ROOT)) if isinstance(v, Path) else None)
def test_relative_links_resolve(path, slug):
    assert not _broken_links(path, slug), _broken_links(path, slug)


def test_the_link_checker_finds_a_broken_file_and_anchor(tmp_path):
    page = tmp_path / "page.md"
    (tmp_path / "other.md").write_text("# Other page\n\n## The `x` option (default)\n")
    page.write_text("[a](other.md#the-x-option-default) [b](missing.md) "
                    "[c](other.md#nope)\n```\n[d](ignored-in-code.md)\n```\n"
                    "`[e](ignored-inline.md)` [f](https://example.org/x.md)\n")
    broken = _broken_links(page, github_slug)
    assert len(broken) == 2
    assert "missing.md" in broken[0] and "#nope" in broken[1]


def test_slugs_follow_their_renderers():
    title = "Borinot (`bench_ocp.py --borinot`)"
    assert github_slug(title) == "borinot-bench_ocppy---borinot"
    assert site_slug(title) == "borinot-bench_ocppy-borinot"


# --- examples index, citation, licence ------------------------------------------------------

def test_examples_index_names_every_example_with_a_command():
    index = (ROOT / "examples" / "README.md").read_text(encoding="utf-8")
    rows = {m.group(1): m.group(2) for m in
            re.finditer(r"^\| `([^`]+)` \| (.+?) \|", index, flags=re.MULTILINE)}
    files = sorted(p.name for p in (ROOT / "examples").iterdir()
                   if p.is_file() and p.suffix in (".py", ".toml", ".ipynb"))
    assert files and set(files) == set(rows), (files, sorted(rows))
    for name, command in rows.items():
        assert f"examples/{name}" in command, (name, command)


def test_no_example_names_a_developers_environment():
    for p in (ROOT / "examples").iterdir():
        if p.is_file() and p.suffix in (".py", ".toml", ".md"):
            text = p.read_text(encoding="utf-8")
            assert not re.search("(/tmp/|/home/|/root/|/wo" r"rk/|\.venv/bin)", text), p.name


def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def test_citation_names_this_version_and_licence():
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))
    project = _pyproject()["project"]
    assert cff["cff-version"] == "1.2.0"
    assert str(cff["version"]) == project["version"]
    assert cff["license"] == project["license"]["text"]
    paper = cff["preferred-citation"]
    assert paper["title"] == "Modeling and Control of a New Quadrotor Manipulation System"
    assert [a["family-names"] for a in paper["authors"]] == ["Khalifa", "Fanni", "Ramadan",
                                                             "Abo-Ismail"]


def test_licence_and_changelog_match_the_package():
    project = _pyproject()["project"]
    licence = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert project["license"]["text"] == "BSD-3-Clause"
    assert licence.startswith("BSD 3-Clause License") and "the qm-pin developers" in licence
    changelog = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    assert re.search(rf"^## \[{re.escape(project['version'])}\]", changelog, re.MULTILINE)

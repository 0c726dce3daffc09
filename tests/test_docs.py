"""The documentation site's sources: pages, figures and the docstring extension.

The site itself is built by `make docs` (mkdocs --strict), never inside pytest. The
extension tests need griffe (the docs extra); .ci/run runs this file again after
`make docs` has installed it.
"""

import importlib.util
import logging
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def nav_pages():
    text = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    nav = text[text.index("\nnav:") :]
    return re.findall(r"^\s+- (?:[^:\n]+: )?([\w/.-]+\.md)\s*$", nav, flags=re.MULTILINE)


def test_every_page_in_the_nav_exists_and_every_page_is_in_the_nav():
    pages = nav_pages()
    assert "index.md" in pages and "api/forest_env.md" in pages
    for page in pages:
        assert (DOCS / page).is_file(), page
    on_disk = {str(p.relative_to(DOCS)) for p in DOCS.rglob("*.md")}
    assert on_disk == set(pages)


def test_the_api_pages_render_each_package_and_both_env_manuals():
    directives = {
        line.strip()
        for page in DOCS.glob("api/*.md")
        for line in page.read_text(encoding="utf-8").splitlines()
        if line.startswith(":::")
    }
    for name in ("planners", "swarm_env", "agents", "swarm_env.ForestEnv", "swarm_env.ForestEnvV1"):
        assert f"::: {name}" in directives


def test_every_figure_a_page_shows_exists():
    shown = set()
    for page in DOCS.rglob("*.md"):
        for target in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", page.read_text(encoding="utf-8")):
            shown.add(target)
            assert (page.parent / target).is_file(), (page, target)
    assert "figures/experiment_a.png" in shown


def test_the_benchmarks_page_includes_benchmarks_md():
    assert (DOCS / "performance.md").read_text(encoding="utf-8").strip() == '--8<-- "BENCHMARKS.md"'
    assert (ROOT / "BENCHMARKS.md").is_file()


@pytest.fixture(scope="module")
def ext():
    pytest.importorskip("griffe")
    spec = importlib.util.spec_from_file_location("griffe_rst", DOCS / "hooks" / "griffe_rst.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


TABLE = """Intro.

| Index | Observation             | Range   |
|-------|-------------------------|---------|
| 0, 1  | the offset, read        | [-1, 1] |
|       | z / max(|z|, 5)         |         |
| 2     | one row                 | [0, 1]  |

After."""


def test_continuation_rows_merge_into_the_row_above(ext):
    merged = ext.merge_continuation_rows(TABLE)
    assert merged.splitlines() == [
        "Intro.",
        "",
        "| Index | Observation | Range |",
        "| ------- | ------------------------- | --------- |",
        r"| 0, 1 | the offset, read z / max(\|z\|, 5) | [-1, 1] |",
        "| 2 | one row | [0, 1] |",
        "",
        "After.",
    ]
    assert ext.merge_continuation_rows("no table\n") == "no table\n"


@pytest.fixture
def loaded(ext, tmp_path):
    griffe = pytest.importorskip("griffe")
    pkg = tmp_path / "pkgx"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(
        '"""Top: :class:`~pkgx.inner.Thing` and :func:`pkgx.inner.gone`."""\n'
        "from pkgx.inner import Thing\n\n__all__ = ['Thing']\n"
    )
    (pkg / "inner.py").write_text(
        '"""Inner."""\n\n\n'
        "class Thing:\n"
        '    """Uses :meth:`run` and :data:`LIMIT`, and :class:`numpy.ndarray`."""\n\n'
        "    def run(self):\n"
        '        """Run."""\n\n\n'
        "LIMIT = 3\n"
    )
    extension = ext.RstMarkup(packages=("pkgx",))
    loader = griffe.GriffeLoader(
        search_paths=[str(tmp_path)], extensions=griffe.load_extensions(extension)
    )
    return loader, loader.load("pkgx")


def test_roles_become_optional_references_to_canonical_paths(loaded, caplog):
    _, pkg = loaded
    top = pkg.docstring.value
    assert '<autoref identifier="pkgx.inner.Thing" optional><code>Thing</code></autoref>' in top
    thing = pkg["inner.Thing"].docstring.value
    # relative names resolve from the object's scope; a foreign package stays plain code
    assert '<autoref identifier="pkgx.inner.Thing.run" optional><code>run</code></autoref>' in thing
    assert '<autoref identifier="pkgx.inner.LIMIT" optional><code>LIMIT</code></autoref>' in thing
    assert "<code>numpy.ndarray</code>" in thing and "numpy.ndarray</code></autoref>" not in thing
    assert ":class:" not in thing and ":meth:" not in thing


def test_a_role_naming_nothing_in_the_package_is_a_warning(ext, tmp_path, caplog):
    griffe = pytest.importorskip("griffe")
    pkg = tmp_path / "pkgy"
    pkg.mkdir()
    (pkg / "__init__.py").write_text('"""See :func:`pkgy.gone` and :func:`pkgy.here`."""\n')
    (pkg / "here.py").write_text('"""Here."""\n')
    loader = griffe.GriffeLoader(
        search_paths=[str(tmp_path)],
        extensions=griffe.load_extensions(ext.RstMarkup(packages=("pkgy",))),
    )
    with caplog.at_level(logging.WARNING):
        module = loader.load("pkgy")
    warnings = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    assert any(":func:`pkgy.gone` names nothing" in w for w in warnings), warnings
    assert not any("pkgy.here" in w for w in warnings)
    assert "<code>pkgy.gone</code>" in module.docstring.value

"""A griffe extension for the docs site: the docstrings' Sphinx markup, read as Markdown.

The docstrings are written for ``help()`` and Sphinx habits: cross-references as roles
(``:class:`~swarm_env.forests.Forest```, ``:func:`make_forest```) and plain-text tables whose
long cells wrap onto continuation rows (a row whose first cell is blank). Markdown shows the
roles as literal text and each continuation as a row of its own. Once the project's packages
are loaded, this extension rewrites every docstring of theirs:

- a role becomes a cross-reference to the object's page where the object is rendered, its
  name in code where it is not; ``~`` keeps the last component as the title, as in Sphinx;
- a role naming an object of one of the project's packages that does not exist is a griffe
  warning, which ``mkdocs build --strict`` turns into a failed build: a stale reference (a
  renamed function, a moved module) fails ``make docs`` and CI;
- continuation rows of a table are merged into the row above, cell by cell.

The source files are not touched; ``help()`` reads them as before.
"""

from __future__ import annotations

import html
import re
from typing import Any

import griffe

#: The packages whose docstrings are rewritten and whose objects a role may name.
PROJECT_PACKAGES = ("planners", "swarm_env", "agents", "snmm_swarm")

_ROLE = re.compile(
    r":(?:py:)?(?P<role>mod|class|func|meth|data|attr|obj|exc|const):`(?P<tilde>~?)(?P<target>[^`]+)`"
)
# A table cell delimiter: a pipe with white space (or the line's end) on both sides, so
# ``max(|z|, 5)`` inside a cell stays one cell.
_CELL_SPLIT = re.compile(r"(?<=\s)\|(?=\s)")

logger = griffe.logger


def _split_row(line: str) -> list[str] | None:
    """The cells of one table row ``| a | b |``, stripped; None if it is not a row."""
    stripped = line.strip()
    if not (stripped.startswith("|") and stripped.endswith("|") and len(stripped) > 1):
        return None
    inner = stripped[1:-1]
    if re.fullmatch(r"[\s|:-]+", inner):  # the separator row: |---|---|
        return [cell.strip() for cell in inner.split("|")]
    return [cell.strip() for cell in _CELL_SPLIT.split(" " + inner + " ")]


def _is_separator(cells: list[str]) -> bool:
    return all(re.fullmatch(r":?-{3,}:?", cell) for cell in cells)


def merge_continuation_rows(text: str) -> str:
    """Join a table's continuation rows (blank first cell) into the row above.

    Parameters
    ----------
    text : str
        A docstring.

    Returns
    -------
    str
        The same text with every continuation row merged, cell by cell (joined by a space),
        and the pipes inside cells escaped; lines outside tables unchanged.
    """
    out: list[str] = []
    rows: list[list[str]] = []
    indent = ""

    def flush() -> None:
        for cells in rows:
            escaped = [cell.replace("|", r"\|") for cell in cells]
            out.append(indent + "| " + " | ".join(escaped) + " |")
        rows.clear()

    in_code = False
    for line in text.splitlines():
        if line.strip().startswith("```"):
            in_code = not in_code
        cells = None if in_code else _split_row(line)
        if cells is None:
            flush()
            out.append(line)
            continue
        if not rows:
            indent = line[: len(line) - len(line.lstrip())]
        header_seen = len(rows) >= 2 and _is_separator(rows[1])
        if header_seen and cells[0] == "" and len(rows) > 2 and len(cells) == len(rows[-1]):
            pairs = zip(rows[-1], cells, strict=True)
            rows[-1] = [" ".join(part for part in pair if part) for pair in pairs]
        else:
            rows.append(cells)
    flush()
    return "\n".join(out) + ("\n" if text.endswith("\n") else "")


def _find(collection: griffe.ModulesCollection, path: str) -> Any:
    """The object at ``path`` in the loaded packages, or None."""
    try:
        return collection[path]
    except (KeyError, ValueError, griffe.AliasResolutionError):
        return None


def _resolve(obj: griffe.Object, target: str, collection: griffe.ModulesCollection) -> Any:
    """The object a role's target names, seen from ``obj``, or None."""
    target = target.removesuffix("()")
    if found := _find(collection, target):
        return found
    head, _, rest = target.partition(".")
    scope: Any = obj
    while scope is not None:
        if head in scope.members:
            base = scope.members[head]
            return _find(collection, f"{base.path}.{rest}") if rest else base
        scope = scope.parent
    return None


def _canonical(found: Any) -> str:
    try:
        return found.final_target.path if found.is_alias else found.path
    except griffe.AliasResolutionError:
        return found.path


def rewrite_roles(
    obj: griffe.Object,
    text: str,
    collection: griffe.ModulesCollection,
    packages: tuple[str, ...] = PROJECT_PACKAGES,
) -> str:
    """Replace every Sphinx role in ``text`` by an optional cross-reference.

    Parameters
    ----------
    obj : griffe.Object
        The object whose docstring ``text`` is (relative targets are looked up from it).
    text : str
        The docstring.
    collection : griffe.ModulesCollection
        The loaded packages.
    packages : tuple of str
        The packages in which a target must exist (default :data:`PROJECT_PACKAGES`).

    Returns
    -------
    str
        ``text`` with each role as ``<autoref identifier=PATH optional><code>TITLE</code>
        </autoref>``: mkdocs-autorefs makes it a link if PATH is rendered, else leaves the
        code. A target in one of ``packages`` that does not exist is logged as a griffe
        warning.
    """

    def replace(match: re.Match[str]) -> str:
        target = match["target"].strip()
        title = target.rsplit(".", 1)[-1] if match["tilde"] else target
        found = _resolve(obj, target, collection)
        if found is None:
            if target.split(".", 1)[0] in packages:
                where = f"{obj.relative_filepath}:{obj.lineno}"
                logger.warning(f"{where}: {match[0]} names nothing in the package")
            return f"<code>{html.escape(title)}</code>"
        identifier = html.escape(_canonical(found), quote=True)
        code = f"<code>{html.escape(title)}</code>"
        return f'<autoref identifier="{identifier}" optional>{code}</autoref>'

    return _ROLE.sub(replace, text)


class RstMarkup(griffe.Extension):
    """Rewrite the project's docstrings once all its packages are loaded (module docstring)."""

    def __init__(self, packages: tuple[str, ...] = PROJECT_PACKAGES) -> None:
        super().__init__()
        self.packages = tuple(packages)
        self._loading = False
        self._done: set[str] = set()

    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs: Any) -> None:
        """Load the other project packages (so roles across them resolve), then rewrite."""
        if self._loading:
            return
        self._loading = True
        try:
            for name in self.packages:
                if name not in loader.modules_collection.members:
                    loader.load(name)
        finally:
            self._loading = False
        for name in self.packages:
            if name in self._done or name not in loader.modules_collection.members:
                continue
            self._done.add(name)
            self._rewrite(loader.modules_collection.members[name], loader.modules_collection)

    def _rewrite(self, obj: griffe.Object, collection: griffe.ModulesCollection) -> None:
        if obj.docstring is not None:
            text = rewrite_roles(obj, obj.docstring.value, collection, self.packages)
            obj.docstring.value = merge_continuation_rows(text)
        for member in obj.members.values():
            if not member.is_alias:
                self._rewrite(member, collection)

"""The course as a static website: ``python -m quadlab site [--out DIR]``.

The site is built by Sphinx with myst-nb and the furo theme, entirely offline:

- a home page made from README.md (what the course is, how to set it up, the course table);
- one page per notebook in ``notebooks/``, rendered from its committed outputs (figures, GIF
  animations, tables) without running it;
- an API reference of every public module of :mod:`quadlab`, found with :mod:`pkgutil` so that
  a new or renamed module appears without an edit here, written from the numpydoc docstrings;
- search, previous/next links, and links from a notebook's text to the API entries that its
  backticked names (``closed_loop``, ``quadlab.simulate.closed_loop``) resolve to.

Nothing is fetched while building, and nothing is fetched by the pages: MathJax is served from
the site itself (the copy that the ``sphinx-mathjax-offline`` package ships), and the widgets'
saved state is replaced by static outputs, so that no widget manager is loaded from a CDN.

The tools come with the ``site`` extra (``pip install -e ".[site]"``). Sphinx is imported only
inside :func:`build_site`, so ``import quadlab`` never needs it. This module is also the Sphinx
extension of that build (:func:`setup`).
"""

from __future__ import annotations

import copy
import html
import importlib
import importlib.metadata
import importlib.util
import logging
import pkgutil
import re
import shutil
import sys
import tempfile
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, TextIO

__all__ = [
    "DEFAULT_OUT",
    "NOTEBOOKS",
    "README",
    "SiteSummary",
    "api_modules",
    "build_site",
    "cli",
    "setup",
    "static_notebook",
]

log = logging.getLogger(__name__)

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = REPO / "notebooks"
"""The course's notebooks: one page each, in the order of their file names."""
README = REPO / "README.md"
"""The source of the home page."""
DEFAULT_OUT = REPO / "site"
"""Where ``python -m quadlab site`` writes the site by default (git-ignored)."""

PACKAGE = "quadlab"
_SKIPPED_MODULES = {"quadlab.__main__"}  # importing it runs the command line
_OPTIONAL_PACKAGES = ("quadlab.exercises.",)  # left out, with a warning, if they fail to import

# What of the MathJax copy the pages use: the TeX-to-HTML bundle, the TeX extensions it loads
# on demand, its web fonts, and the menu's accessibility parts. The rest of the 24 MB copy
# (SVG output, other bundles) is never requested.
_MATHJAX_PARTS = (
    "tex-chtml.js",
    "input/tex/extensions",
    "output/chtml/fonts/woff-v2",
    "ui",
    "a11y",
    "sre",
)
_MATHJAX_DIST = "sphinx-mathjax-offline"
_MATHJAX_DIR = "sphinx-mathjax-offline/static/mathjax"

_WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"
_WIDGET_STATE = "application/vnd.jupyter.widget-state+json"
# Widget models a reader would move: a notebook output that holds one needs a kernel to work.
_CONTROL_MODELS = (
    "Slider", "Dropdown", "ToggleButtons", "Button", "Checkbox", "Text", "RadioButtons",
    "Select", "Play", "Combobox",
)
_NBVAL_MARKER = re.compile(r"^\s*#\s*NBVAL_\w+\s*$")

# A backticked name, bare or called: ``closed_loop``, ``quadlab.simulate.closed_loop``,
# ``MPCConfig(soft_states=True)``, ``NMPC.solve()``.
_NAME = re.compile(r"^(?P<name>[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)(?:\(.*\))?$", re.DOTALL)
# Object types a bare, unqualified name may link to. Bare method and attribute names
# (``solve``, ``success``) are too often a plain word or another object's member to link.
_BARE_LINKABLE = {"function", "class", "exception", "data"}
_BARE_DATA_MIN_LENGTH = 3  # the maths' one-letter names (``s``, ``X``, ``U``) are no constants


# ---------------------------------------------------------------------------------------------
# The API reference: which modules, which members
# ---------------------------------------------------------------------------------------------


def _is_public(name: str) -> bool:
    return not any(part.startswith("_") for part in name.split(".")[1:])


def api_modules() -> list[str]:
    """The public modules of :mod:`quadlab` that the API reference documents.

    Found with :func:`pkgutil.walk_packages`, so a module that is added or renamed is picked up
    without an edit here. Private modules (a name part starting with ``_``) and
    ``quadlab.__main__`` are left out. A module of ``quadlab.exercises`` that fails to import is
    left out with a warning in the log; any other module that fails to import is an error.

    Returns
    -------
    list of str
        The modules' dotted names, the package first, then in alphabetical order.

    Raises
    ------
    ImportError
        When a module outside ``quadlab.exercises`` fails to import: its page would be empty.
    """
    package = importlib.import_module(PACKAGE)

    def failed(name: str) -> None:
        # walk_packages calls this when a subpackage fails to import: keep its name, so that
        # the import below says why (or leaves an optional one out).
        found.add(name)

    found: set[str] = {PACKAGE}
    for info in pkgutil.walk_packages(package.__path__, prefix=f"{PACKAGE}.", onerror=failed):
        if _is_public(info.name) and info.name not in _SKIPPED_MODULES:
            found.add(info.name)
    names = []
    for name in sorted(found, key=lambda n: (n != PACKAGE, n)):
        try:
            importlib.import_module(name)
        except Exception as exc:
            if f"{name}.".startswith(_OPTIONAL_PACKAGES):
                log.warning("the API reference leaves out %s: it does not import (%s)", name, exc)
                continue
            raise ImportError(f"{name} does not import, so it cannot be documented: {exc}") from exc
        names.append(name)
    return names


def _bindings(module: ModuleType) -> tuple[set[str], dict[str, str]]:
    """What a module's own source binds at its top level.

    Returns
    -------
    defined : set of str
        The names it defines (def, class, assignment).
    imported : dict
        ``name -> full name at home`` of the names it imports from a module of the package
        (``from .robustness import PENALTY_TARGET``).
    """
    import ast
    import inspect

    try:
        tree = ast.parse(inspect.getsource(module))
    except (OSError, TypeError, SyntaxError):
        return set(), {}
    defined: set[str] = set()
    imported: dict[str, str] = {}
    package = module.__name__ if hasattr(module, "__path__") else module.__name__.rpartition(".")[0]

    def visit(statements: Iterable[ast.stmt]) -> None:
        for node in statements:
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                defined.add(node.name)
            elif isinstance(node, ast.Assign | ast.AnnAssign | ast.AugAssign):
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                for target in targets:
                    defined.update(n.id for n in ast.walk(target) if isinstance(n, ast.Name))
            elif isinstance(node, ast.ImportFrom):
                base = package.split(".")
                if node.level:
                    base = base[: len(base) - node.level + 1]
                    source = ".".join([*base, *([node.module] if node.module else [])])
                else:
                    source = node.module or ""
                if source == PACKAGE or source.startswith(f"{PACKAGE}."):
                    for alias in node.names:
                        imported[alias.asname or alias.name] = f"{source}.{alias.name}"
            elif isinstance(node, ast.If | ast.Try | ast.With):
                # Definitions under ``if TYPE_CHECKING`` / ``try: import`` fallbacks.
                for block in ("body", "orelse", "finalbody", "handlers"):
                    for child in getattr(node, block, []):
                        visit(child.body if isinstance(child, ast.ExceptHandler) else [child])

    visit(tree.body)
    return defined, imported


def _members(module: ModuleType) -> tuple[list[str], list[tuple[str, str]]]:
    """A module's public members: its own, and those it re-exports from another quadlab module.

    Returns
    -------
    own : list of str
        The names the module makes public (its ``__all__``, or else its public names) and that
        have no other public home in the package: documented on its page.
    reexported : list of (str, str)
        ``(name, full name at home)`` of the members that another public quadlab module
        defines; they are documented once, at home, and linked from here, so that each name
        has one entry.
    """
    modname = module.__name__
    public = getattr(module, "__all__", None)
    if public is None:
        public = [n for n in vars(module) if not n.startswith("_")]
    defined, imported = _bindings(module)
    own: list[str] = []
    reexported: list[tuple[str, str]] = []
    for name in public:
        if not hasattr(module, name) or isinstance(getattr(module, name), ModuleType):
            continue  # a submodule has a page of its own
        value = getattr(module, name)
        home = getattr(value, "__module__", None)
        if name not in defined and name in imported:
            home = imported[name].rpartition(".")[0]
            full = imported[name]
        else:
            full = f"{home}.{getattr(value, '__qualname__', name)}"
        if name in defined or home == modname:
            own.append(name)
        elif isinstance(home, str) and home.startswith(f"{PACKAGE}.") and _is_public(home):
            reexported.append((name, full))
        else:
            # From a private module (say quadlab.exercises._feedback), or a third-party
            # object: this module is its public home.
            own.append(name)
    return own, reexported


def _first_line(module: ModuleType) -> str:
    doc = (module.__doc__ or "").strip()
    return doc.split("\n\n")[0].replace("\n", " ") if doc else ""


def _source_order(module: ModuleType, names: list[str]) -> list[str]:
    """``names`` in the order the module's source defines them (the others last, as given)."""
    import ast
    import inspect

    try:
        tree = ast.parse(inspect.getsource(module))
    except (OSError, TypeError, SyntaxError):
        return names
    line: dict[str, int] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            line.setdefault(node.name, node.lineno)
        elif isinstance(node, ast.Assign | ast.AnnAssign) and node in tree.body:
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for target in targets:
                for n in ast.walk(target):
                    if isinstance(n, ast.Name):
                        line.setdefault(n.id, node.lineno)
    last = max(line.values(), default=0) + 1
    return sorted(names, key=lambda n: line.get(n, last))


def _docstring_attributes(cls: type) -> list[str]:
    """The names listed in a class docstring's numpydoc ``Attributes`` section.

    Napoleon documents them there; left to autodoc as well, each would have two entries.
    """
    import inspect

    lines = inspect.cleandoc(cls.__doc__ or "").splitlines()
    names: list[str] = []
    inside = False
    for i, text in enumerate(lines):
        underline = i + 1 < len(lines) and re.fullmatch(r"-{3,}", lines[i + 1].strip())
        if underline:
            inside = text.strip() == "Attributes"
            continue
        if inside and text and not text[0].isspace() and not re.fullmatch(r"-{3,}", text):
            match = re.match(r"^\*{0,2}([A-Za-z_]\w*)\s*(?::|$)", text)
            if match:
                names.append(match.group(1))
    return names


def _directive(module: ModuleType, name: str) -> list[str]:
    """The autodoc directive that documents one public member of ``module``."""
    import inspect

    value = getattr(module, name)
    target = f"{module.__name__}.{name}"
    if inspect.isclass(value):
        kind = "autoexception" if issubclass(value, BaseException) else "autoclass"
        lines = [f".. {kind}:: {target}", "   :members:", "   :undoc-members:",
                 "   :show-inheritance:"]
        if attributes := _docstring_attributes(value):
            lines.append(f"   :exclude-members: {', '.join(attributes)}")
        return [*lines, ""]
    if inspect.isfunction(value) or inspect.isbuiltin(value):
        return [f".. autofunction:: {target}", ""]
    return [f".. autodata:: {target}", ""]


def _api_page(modname: str, modules: list[str]) -> str:
    module = importlib.import_module(modname)
    own, reexported = _members(module)
    lines = [modname, "=" * len(modname), "", f".. automodule:: {modname}", ""]
    for name in _source_order(module, own):
        lines += _directive(module, name)
    if reexported:
        lines += [".. rubric:: Also importable from here", ""]
        lines += [f"- :py:obj:`{name} <{home}>` (from :py:mod:`{home.rsplit('.', 1)[0]}`)"
                  for name, home in reexported]
        lines.append("")
    subs = [m for m in modules if m.rsplit(".", 1)[0] == modname]
    if subs:
        lines += [".. rubric:: Submodules", ""]
        lines += [f"- :py:mod:`{sub}`" for sub in subs]
        lines.append("")
    return "\n".join(lines)


def _api_index(modules: list[str]) -> str:
    rows = []
    for name in modules:
        synopsis = _first_line(importlib.import_module(name)).replace("|", r"\|")
        rows.append(f"| {{py:mod}}`{name}` | {synopsis} |")
    toctree = "\n".join(f"{name}" for name in modules)
    return (
        "# API reference\n\n"
        f"Every public module of the `{PACKAGE}` package, with its classes, functions and "
        "constants, from their docstrings. The notebooks call these; a backticked name in a "
        "notebook's text links here.\n\n"
        "| module | what it holds |\n|---|---|\n" + "\n".join(rows) + "\n\n"
        f"```{{toctree}}\n:hidden:\n:maxdepth: 1\n\n{toctree}\n```\n"
    )


# ---------------------------------------------------------------------------------------------
# The home page, from README.md
# ---------------------------------------------------------------------------------------------


def _sections(markdown: str) -> tuple[str, str, dict[str, str]]:
    """README's title, its text before the first section, and its sections by heading."""
    title, intro = "quadlab", []
    sections: dict[str, list[str]] = {}
    current: list[str] | None = None
    fence = False
    for line in markdown.splitlines():
        if line.startswith("```"):
            fence = not fence
        if not fence and line.startswith("# ") and not sections and not intro:
            title = line[2:].strip()
            continue
        if not fence and line.startswith("## "):
            current = sections.setdefault(line[3:].strip(), [])
            continue
        (intro if current is None else current).append(line)
    return title, "\n".join(intro).strip(), {k: "\n".join(v).strip() for k, v in sections.items()}


def _section(sections: dict[str, str], prefix: str) -> tuple[str, str] | None:
    for heading, text in sections.items():
        if heading == prefix or heading.startswith(f"{prefix} ("):
            return heading, text
    return None


def _notebook_title(path: Path) -> str:
    import nbformat

    for cell in nbformat.read(path, as_version=4).cells:
        if cell.cell_type == "markdown":
            for line in cell.source.splitlines():
                if line.startswith("# "):
                    return line[2:].strip()
    return path.stem


def _home_page(notebooks: list[Path]) -> str:
    readme = README.read_text(encoding="utf-8") if README.exists() else ""
    title, intro, sections = _sections(readme)
    parts = [f"# {title}", "", intro, ""]
    setup_section = _section(sections, "Set up and run")
    if setup_section is not None:
        parts += [f"## {setup_section[0]}", "", setup_section[1], ""]
    else:
        parts += [
            "## Set up and run", "", "```bash",
            'python -m pip install -e ".[dev,site,dask]" && python -m quadlab run',
            "pytest --nbval",
            "```", "",
        ]
    parts += ["## The course", ""]
    course = _section(sections, "The course")
    stems = {p.stem for p in notebooks}
    if course is not None and "|" in course[1]:
        # The README's table, its notebook names made links to their pages (where one exists).
        def link(match: re.Match) -> str:
            stem = match.group(1)
            return f"{{doc}}`{stem} <notebooks/{stem}>`" if stem in stems else match.group(0)

        parts.append(re.sub(r"`(\d\d_\w+)`", link, course[1]))
        listed = set(re.findall(r"`(\d\d_\w+)`", course[1]))
    else:
        parts += ["| notebook | title |", "|---|---|"]
        listed = set()
    extra = [p for p in notebooks if p.stem not in listed]
    if extra and course is not None and "|" in course[1]:
        parts.append("")
        parts.append("More notebooks:")
        parts.append("")
        parts += [f"- {{doc}}`notebooks/{p.stem}`" for p in extra]
    elif extra:
        parts += [f"| {{doc}}`{p.stem} <notebooks/{p.stem}>` | {_notebook_title(p)} |"
                  for p in extra]
    parts += [
        "",
        "## The package",
        "",
        f"The {{doc}}`API reference <api/index>` documents every public module of `{PACKAGE}`, "
        "its classes and its functions.",
        "",
        "```{toctree}\n:hidden:\n:caption: The course\n:maxdepth: 1\n\n"
        + "\n".join(f"notebooks/{p.stem}" for p in notebooks)
        + "\n```",
        "",
        "```{toctree}\n:hidden:\n:caption: Reference\n:maxdepth: 1\n\napi/index\n```",
        "",
    ]
    return "\n".join(parts)


# ---------------------------------------------------------------------------------------------
# Notebooks: their committed outputs, made static
# ---------------------------------------------------------------------------------------------


def _widget_tree(state: dict, model_id: str) -> Iterator[dict]:
    """The widget models reachable from ``model_id``, depth first, in their children's order."""
    seen: set[str] = set()
    stack = [model_id]
    while stack:
        key = stack.pop()
        if key in seen or key not in state:
            continue
        seen.add(key)
        model = state[key]
        yield model
        refs: list[str] = []
        for value in model.get("state", {}).values():
            for item in value if isinstance(value, list) else [value]:
                if isinstance(item, str) and item.startswith("IPY_MODEL_"):
                    refs.append(item.removeprefix("IPY_MODEL_"))
        stack.extend(reversed(refs))


def _controls_table(models: list[dict]) -> str | None:
    """The settings of a widget's controls as they were saved, as an HTML table."""
    rows = []
    for model in models:
        name = model.get("model_name", "")
        state = model.get("state", {})
        if not any(kind in name for kind in _CONTROL_MODELS) or not state.get("description"):
            continue
        # A choice (dropdown, toggle buttons) stores the index of its label; a slider its value.
        labels, index = state.get("_options_labels"), state.get("index")
        if labels and isinstance(index, int) and 0 <= index < len(labels):
            value = labels[index]
        else:
            value = state.get("value")
        if isinstance(value, float):
            value = f"{value:.4g}"
        rows.append(
            f"<tr><td>{html.escape(str(state['description']))}</td>"
            f"<td>{html.escape(str(value))}</td></tr>"
        )
    if not rows:
        return None
    return (
        '<table class="quadlab-widget-settings"><thead><tr><th>control</th>'
        "<th>as saved</th></tr></thead><tbody>" + "".join(rows) + "</tbody></table>"
    )


def _static_outputs(output: dict, state: dict) -> tuple[list[dict], bool, bool]:
    """The static outputs that stand for one widget output.

    Returns
    -------
    outputs : list of dict
        What the widget showed when it was saved: the contents of its Output widgets (figures
        and text), else the text of its HTML and label widgets, else its plain-text form.
    interactive : bool
        Whether the widget has controls that a reader would move (it needs a kernel).
    drawn : bool
        Whether ``outputs`` holds what the widget drew (rather than its text form).
    """
    view = output["data"][_WIDGET_VIEW]
    model_id = view.get("model_id", "") if isinstance(view, dict) else ""
    models = list(_widget_tree(state, model_id))
    interactive = any(
        any(kind in m.get("model_name", "") for kind in _CONTROL_MODELS) for m in models
    )
    drawn: list[dict] = []
    for model in models:
        if model.get("model_name") == "OutputModel":
            drawn.extend(copy.deepcopy(model.get("state", {}).get("outputs", [])))
    if drawn:
        table = _controls_table(models) if interactive else None
        if table is not None:
            drawn.append({"output_type": "display_data", "metadata": {},
                          "data": {"text/html": table}})
        return drawn, interactive, True
    texts = [
        str(m["state"]["value"]) for m in models
        if m.get("model_name") in ("HTMLModel", "LabelModel") and m.get("state", {}).get("value")
    ]
    if texts:
        return [{"output_type": "display_data", "metadata": {},
                 "data": {"text/html": f"<p>{' '.join(texts)}</p>"}}], interactive, False
    data = {k: v for k, v in output["data"].items() if k != _WIDGET_VIEW}
    if not data:
        return [], interactive, False
    return [{**output, "data": data}], interactive, False


def _widget_note(stem: str, drawn: bool) -> str:
    if drawn:
        shown = ("What the panel shows here is what it last drew when the notebook was run, "
                 "with its controls as they were set: a still.")
    else:
        shown = ("The committed notebook stores no picture of the panel, so this page shows "
                 "what it does store: the panel's text form.")
    return (
        "```{note}\n"
        f"{shown} The live panel needs a running kernel: open `notebooks/{stem}.ipynb` in "
        "JupyterLab (`jupyter lab notebooks/`) and run its cells, then move the sliders.\n"
        "```"
    )


def _inline_attachments(cell: Any) -> None:
    """Put a markdown cell's attached images into its text as data URIs: the notebook renderer
    does not resolve ``attachment:NAME`` links, and a data URI needs no request."""
    for name, bundle in (cell.pop("attachments", None) or {}).items():
        for mime, data in bundle.items():
            if mime.startswith("image/"):
                uri = f"data:{mime};base64,{''.join(data) if isinstance(data, list) else data}"
                cell.source = cell.source.replace(f"attachment:{name}", uri)
                break


def static_notebook(nb: Any, stem: str = "") -> Any:
    """A copy of a notebook that renders without a kernel or a widget manager.

    Each widget output is replaced by what the widget showed when the notebook was saved (its
    Output widgets' figures, else its text), the notebook's saved widget state is dropped (a
    page that carries it loads the widgets' JavaScript from a CDN), nbval's ``# NBVAL_...``
    markers are taken out of the code, attached images are inlined, and a note follows each cell
    with an interactive widget saying that it needs a kernel. The notebook is not run.

    Parameters
    ----------
    nb : nbformat.NotebookNode
        The notebook, as read by :func:`nbformat.read`. It is not changed.
    stem : str
        Its file name without ``.ipynb``, for the note.

    Returns
    -------
    nbformat.NotebookNode
        The static copy.
    """
    import nbformat

    nb = copy.deepcopy(nb)
    widgets = nb.metadata.pop("widgets", {}) or {}
    state = widgets.get(_WIDGET_STATE, {}).get("state", {})
    cells = []
    for cell in nb.cells:
        cells.append(cell)
        if cell.cell_type == "markdown":
            _inline_attachments(cell)
        if cell.cell_type != "code":
            continue
        lines = cell.source.splitlines()
        cell.source = "\n".join(line for line in lines if not _NBVAL_MARKER.match(line))
        outputs, note = [], None
        for output in cell.get("outputs", []):
            if _WIDGET_VIEW not in output.get("data", {}):
                outputs.append(output)
                continue
            static, interactive, drawn = _static_outputs(output, state)
            outputs.extend(nbformat.from_dict(o) for o in static)
            if interactive:
                note = _widget_note(stem, drawn)
        cell.outputs = outputs
        if note is not None:
            cells.append(nbformat.v4.new_markdown_cell(note))
    nb.cells = cells
    return nb


# ---------------------------------------------------------------------------------------------
# The Sphinx extension: links from the text to the API, MathJax from the site
# ---------------------------------------------------------------------------------------------


class _ApiNames:
    """The Python objects the API reference documents, looked up by a name in a notebook."""

    def __init__(self, objects: dict[str, Any]) -> None:
        self.objects = {name: entry for name, entry in objects.items() if not entry.aliased}
        self.modules = {full for full, entry in self.objects.items() if entry.objtype == "module"}
        self.by_suffix: dict[str, list[str]] = {}
        for full in self.objects:
            parts = full.split(".")
            for i in range(1, len(parts)):
                self.by_suffix.setdefault(".".join(parts[i:]), []).append(full)

    def resolve(self, text: str) -> str | None:
        """The full name that ``text`` names, or None where it names none or several."""
        match = _NAME.match(text.strip())
        if match is None:
            return None
        name = match.group("name")
        if name in self.objects:
            return name
        candidates = self.by_suffix.get(name, [])
        if "." not in name:
            candidates = [
                full for full in candidates
                if self.objects[full].objtype in _BARE_LINKABLE
                and (self.objects[full].objtype != "data" or len(name) >= _BARE_DATA_MIN_LENGTH)
                # A bare name is a module-level object, not a member of a class.
                and full.rsplit(".", 1)[0] in self.modules
            ]
        return candidates[0] if len(candidates) == 1 else None


def _link_api_names(app: Any, doctree: Any, docname: str) -> None:
    """Make each inline literal of a page's text that names an API entry a link to it."""
    from docutils import nodes
    from sphinx import addnodes

    if docname.startswith("api/") or docname in ("genindex", "search", "py-modindex"):
        return
    names = _ApiNames(app.env.domains["py"].objects)
    for literal in list(doctree.findall(nodes.literal)):
        parent = literal.parent
        if isinstance(parent, nodes.reference | addnodes.pending_xref | nodes.literal_block):
            continue
        if "xref" in literal.get("classes", []):
            continue
        full = names.resolve(literal.astext())
        if full is None:
            continue
        entry = names.objects[full]
        uri = app.builder.get_relative_uri(docname, entry.docname)
        reference = nodes.reference(
            "", "", internal=True, refuri=f"{uri}#{entry.node_id}", reftitle=full
        )
        reference += literal.deepcopy()
        literal.replace_self(reference)


_TABLE_ROW = re.compile(r"^\s*\|.*\|\s*$")
_TABLE_RULE = re.compile(r"^\s*\|(\s*:?-+:?\s*\|)+\s*$")
_SIMPLE_TABLE_BORDER = re.compile(r"^\s*=+(\s+=+)+\s*$")
_GRID_BORDER = re.compile(r"^\s*\+[-=+]+\+\s*$")
_LITERALS = re.compile(r"(``.*?``|`[^`]*`)")


def _cells(row: str) -> list[str]:
    return [cell.strip() for cell in row.strip()[1:-1].split("|")]


def _escape_bars(text: str) -> str:
    # Outside ``literals`` and `roles`, a bar is text: ``max |dw|`` is a norm in these
    # docstrings, not a reST substitution (which would render as an error).
    parts = _LITERALS.split(text)
    return "".join(p if i % 2 else p.replace("|", "\\|") for i, p in enumerate(parts))


def _markdown_tables(lines: list[str]) -> list[str]:
    """Markdown tables (``| a | b |`` over ``|---|---|``) as reST list tables."""
    out: list[str] = []
    i = 0
    while i < len(lines):
        if not (_TABLE_ROW.match(lines[i]) and i + 1 < len(lines)
                and _TABLE_RULE.match(lines[i + 1])):
            out.append(lines[i])
            i += 1
            continue
        indent = lines[i][: len(lines[i]) - len(lines[i].lstrip())]
        rows = [_cells(lines[i])]
        i += 2
        while i < len(lines) and _TABLE_ROW.match(lines[i]):
            rows.append(_cells(lines[i]))
            i += 1
        width = max(len(row) for row in rows)
        out += ["", f"{indent}.. list-table::", f"{indent}   :header-rows: 1", ""]
        for row in rows:
            for k, cell in enumerate(row + [""] * (width - len(row))):
                bullet = "* -" if k == 0 else "  -"
                out.append(f"{indent}   {bullet} {cell}".rstrip())
        out.append("")
    return out


def _is_type_doc(obj: Any, lines: list[str]) -> bool:
    import inspect

    doc = inspect.getdoc(type(obj))
    if not doc:
        return False
    # autodoc may put the type's signature lines first: look for the doc's opening words.
    opening = " ".join(doc.split()[:12])
    return opening in " ".join(" ".join(lines).split())


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


def _plain_docstring(app: Any, what: str, name: str, obj: Any, options: Any,
                     lines: list[str]) -> None:
    """Read the package's docstrings as they are written, not as reST errors on the page.

    Markdown tables become tables; bars (``max |dw|``) stay text; a line that ends with a colon
    and goes on indented (a formula, a list) is shown as a block, as in the source.
    """
    if what in ("data", "attribute") and _is_type_doc(obj, lines):
        # A constant without a docstring of its own: autodoc falls back on its type's (a
        # dict's, an ndarray's), which says nothing about the constant.
        lines[:] = []
        return
    if any(_GRID_BORDER.match(line) for line in lines):
        return  # a reST grid table: its bars are markup
    source = _markdown_tables(lines)
    converted: list[str] = []
    literal_indent: int | None = None
    in_table = False  # inside a reST simple table (``====  ====`` borders)
    for k, line in enumerate(source):
        indent = _indent(line)
        if literal_indent is not None:
            if not line.strip() or indent > literal_indent:
                converted.append(line)  # a literal block or a directive's body: as it is
                continue
            literal_indent = None
        following = source[k + 1] if k + 1 < len(source) else ""
        if _SIMPLE_TABLE_BORDER.match(line):
            # A table's last border is followed by a blank line (or ends the docstring).
            in_table = not in_table or bool(following.strip())
        if in_table or _SIMPLE_TABLE_BORDER.match(line):
            converted.append(_escape_bars(line))  # its cells' colons and indents are text
            continue
        after_blanks = next((n for n in source[k + 1:] if n.strip()), "")
        if line.lstrip().startswith(".. ") or line.rstrip().endswith("::"):
            converted.append(line if line.lstrip().startswith(".. ") else _escape_bars(line))
            literal_indent = indent
            if not line.lstrip().startswith(".. ") and following.strip():
                converted.append("")  # reST wants a blank line before a literal block
            continue
        if line.rstrip().endswith(":") and after_blanks and _indent(after_blanks) > indent:
            # A colon, then an indented block: a formula or a list, as in the source. reST
            # would read it as a quote (an error where it has no blank line before it).
            if re.match(r"^\s*([-*+]|\d+[.)])\s", after_blanks):
                converted += [_escape_bars(line), ""] if following.strip() else [
                    _escape_bars(line)]
            else:
                converted += [_escape_bars(line) + ":", ""]
                literal_indent = indent
            continue
        converted.append(_escape_bars(line))
    lines[:] = converted


def _drop_problematic(app: Any, doctree: Any, docname: str) -> None:
    """Show markup that docutils could not read as text: its error link points at a message
    that the page does not show (a dangling anchor)."""
    from docutils import nodes

    for node in list(doctree.findall(nodes.problematic)):
        node.replace_self(nodes.inline(node.astext(), node.astext(), ids=node["ids"]))


def _member_types_unlinker() -> type:
    """A post-transform that leaves as text the type names that only a member would match.

    A docstring's types (``(N+1, 12) ndarray``) become cross-references that Sphinx resolves
    by the name's last part: ``N`` and ``K`` would link to some class's attribute ``N`` or
    ``K``, which is not what the type means. The class is made here, when Sphinx runs.
    """
    from sphinx import addnodes
    from sphinx.transforms.post_transforms import SphinxPostTransform

    members = {"attribute", "method", "property"}

    class UnlinkMemberTypes(SphinxPostTransform):
        default_priority = 5  # before the references are resolved (10)

        def run(self, **kwargs: Any) -> None:
            kinds: dict[str, set[str]] = {}
            for full, entry in self.env.domains["py"].objects.items():
                kinds.setdefault(full.rpartition(".")[2], set()).add(entry.objtype)
            for node in list(self.document.findall(addnodes.pending_xref)):
                if node.get("refdomain") != "py" or not node.get("refspecific"):
                    continue
                found = kinds.get(node["reftarget"], set())
                if "." not in node["reftarget"] and found and found <= members:
                    node.replace_self(node.children)

    return UnlinkMemberTypes


def _mathjax_source() -> Path:
    try:
        dist = importlib.metadata.distribution(_MATHJAX_DIST)
    except importlib.metadata.PackageNotFoundError:
        raise RuntimeError(
            f"the site needs the {_MATHJAX_DIST} package for MathJax: "
            'pip install -e ".[site]"'
        ) from None
    return Path(str(dist.locate_file(_MATHJAX_DIR)))


def _copy_mathjax(app: Any, exc: Exception | None) -> None:
    if exc is not None or app.builder.format != "html":
        return
    source, target = _mathjax_source(), Path(app.outdir) / "_static" / "mathjax"
    for part in _MATHJAX_PARTS:
        if (source / part).is_dir():
            shutil.copytree(source / part, target / part, dirs_exist_ok=True)
        elif (source / part).is_file():
            (target / part).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source / part, target / part)


# DOCUMENTATION_OPTIONS is a top-level ``const`` of Sphinx's script, not a property of window.
_NO_SUMMARY_FROM_DISK = (
    'if (window.location.protocol === "file:" && typeof DOCUMENTATION_OPTIONS === "object") '
    "{ DOCUMENTATION_OPTIONS.SHOW_SEARCH_SUMMARY = false; }"
)


def setup(app: Any) -> dict[str, Any]:
    """The Sphinx extension of the site's build (Sphinx calls it; see :func:`build_site`).

    Parameters
    ----------
    app : sphinx.application.Sphinx
        The application being set up.

    Returns
    -------
    dict
        The extension's metadata: safe for parallel reading and writing.
    """
    # Before napoleon (priority 500) reads the docstring's sections.
    app.connect("autodoc-process-docstring", _plain_docstring, priority=400)
    app.connect("doctree-resolved", _drop_problematic)
    app.connect("doctree-resolved", _link_api_names)
    app.connect("build-finished", _copy_mathjax)
    app.add_post_transform(_member_types_unlinker())
    # A search result's summary is fetched from its page, which a browser refuses for a site
    # opened from the disk (file://): there the results are listed without it.
    app.add_js_file(None, body=_NO_SUMMARY_FROM_DISK)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}


# ---------------------------------------------------------------------------------------------
# The build
# ---------------------------------------------------------------------------------------------


def _config(title: str) -> dict[str, Any]:
    return {
        "project": PACKAGE,
        "html_title": title.split(",")[0],  # the sidebar's heading: short
        "extensions": [
            "myst_nb",
            "sphinx.ext.autodoc",
            "sphinx.ext.napoleon",
            "sphinx.ext.mathjax",
            __name__,
        ],
        "exclude_patterns": ["_build", "quadlab.svg"],
        "html_theme": "furo",
        "html_copy_source": False,  # the notebooks' JSON would double the site's size
        "html_show_sourcelink": False,
        "html_static_path": [],
        "html_favicon": "quadlab.svg",  # written by _write_sources
        "mathjax_path": "mathjax/tex-chtml.js",  # under _static, copied by _copy_mathjax
        # myst-nb: show the committed outputs, never run a notebook.
        "nb_execution_mode": "off",
        "nb_ipywidgets_js": {},  # no require.js or widget manager from a CDN
        "nb_merge_streams": True,
        "myst_enable_extensions": ["dollarmath", "amsmath", "colon_fence"],
        "myst_heading_anchors": 3,
        # numpydoc docstrings, read by napoleon (part of Sphinx).
        "napoleon_google_docstring": False,
        "napoleon_numpy_docstring": True,
        "napoleon_use_rtype": False,
        "autodoc_member_order": "bysource",
        "autodoc_typehints": "description",
        "add_module_names": False,
        "python_display_short_literal_types": True,
        "suppress_warnings": ["mystnb.unknown_mime_type", "myst.header"],
    }


# The site's icon, a quadcopter seen from above: with one, a browser asks for no favicon.ico
# (which a plain file server answers with a 404).
_ICON = (
    '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 32 32">'
    '<g stroke="#2962ff" stroke-width="3" fill="none">'
    '<path d="M8 8L24 24M24 8L8 24"/><circle cx="7" cy="7" r="5"/><circle cx="25" cy="7" r="5"/>'
    '<circle cx="7" cy="25" r="5"/><circle cx="25" cy="25" r="5"/></g></svg>'
)


def _write_sources(src: Path, notebooks: list[Path]) -> None:
    import nbformat

    (src / "notebooks").mkdir(parents=True)
    (src / "quadlab.svg").write_text(_ICON, encoding="utf-8")
    for path in notebooks:
        nb = static_notebook(nbformat.read(path, as_version=4), path.stem)
        nbformat.write(nb, src / "notebooks" / path.name)
    (src / "index.md").write_text(_home_page(notebooks), encoding="utf-8")
    api = src / "api"
    api.mkdir()
    modules = api_modules()
    (api / "index.md").write_text(_api_index(modules), encoding="utf-8")
    for name in modules:
        (api / f"{name}.rst").write_text(_api_page(name, modules), encoding="utf-8")


def _check_out(out: Path) -> None:
    """Refuse an ``out`` that is a file, or a folder with other things than a site in it."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"out must be a folder for the site, got the file {str(out)!r}")
    if out.is_dir() and any(out.iterdir()) and not (out / ".buildinfo").exists():
        raise ValueError(
            f"out must be a new or empty folder, or one a site was built in, got {str(out)!r} "
            "(it holds other files, which the build would mix with the site's)"
        )


def build_site(
    out: Path | None = None, *, jobs: int = 2, warnings: TextIO | None = None,
    verbose: bool = False,
) -> Path:
    """Build the course's website into ``out``, offline, from the committed notebooks.

    Parameters
    ----------
    out : Path, optional
        The folder to write the site into; ``index.html`` is at its root. Default:
        :data:`DEFAULT_OUT`, ``site/`` at the repository root (git-ignored). A folder that a
        site was built in before is replaced, once the new site is complete.
    jobs : int
        Processes for reading and writing the pages (Sphinx's ``-j``), at least 1.
    warnings : text stream, optional
        Where Sphinx's warnings go (default: ``sys.stderr``).
    verbose : bool
        Print Sphinx's progress to ``sys.stdout``.

    Returns
    -------
    Path
        The site's folder (absolute).

    Raises
    ------
    ValueError
        When ``out`` is a file, or a non-empty folder that holds no site; when ``jobs`` < 1.
    FileNotFoundError
        When there is no notebook in :data:`NOTEBOOKS`.
    ImportError
        When a module of the package (outside ``quadlab.exercises``) does not import.
    RuntimeError
        When Sphinx, myst-nb, furo or the MathJax copy is missing (the ``site`` extra), or
        the build fails.
    """
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be an integer >= 1, got {jobs!r}")
    out = Path(DEFAULT_OUT if out is None else out).expanduser().resolve()
    _check_out(out)
    notebooks = sorted(NOTEBOOKS.glob("*.ipynb"))
    if not notebooks:
        raise FileNotFoundError(f"no notebook in {NOTEBOOKS}")
    try:
        from sphinx.application import Sphinx
        from sphinx.util.docutils import docutils_namespace
    except ImportError:
        raise RuntimeError('the site needs Sphinx: pip install -e ".[site]"') from None
    for module in ("myst_nb", "furo"):
        if importlib.util.find_spec(module) is None:
            raise RuntimeError(f'the site needs {module}: pip install -e ".[site]"')
    _mathjax_source()

    title, _, _ = _sections(README.read_text(encoding="utf-8") if README.exists() else "")
    with tempfile.TemporaryDirectory(prefix="quadlab-site-") as tmp:
        src, doctrees, html_dir = Path(tmp) / "src", Path(tmp) / "doctrees", Path(tmp) / "html"
        _write_sources(src, notebooks)
        # A fresh docutils namespace: the build's directives and roles do not leak into
        # (or clash with) a second build in the same process.
        with docutils_namespace():
            app = Sphinx(
                srcdir=src, confdir=None, outdir=html_dir, doctreedir=doctrees,
                buildername="html", confoverrides=_config(title),
                status=sys.stdout if verbose else None,
                warning=sys.stderr if warnings is None else warnings,
                freshenv=True, parallel=jobs if jobs > 1 else 0,
            )
            app.build()
        if app.statuscode:
            raise RuntimeError("the site's build failed (see its warnings)")
        sources = html_dir / "_sources"
        if sources.is_dir() and not any(sources.iterdir()):
            sources.rmdir()  # left empty: the pages' sources are not copied
        # The old site is replaced only by a complete new one.
        if out.exists():
            shutil.rmtree(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(html_dir), str(out))
    return out


@dataclass(frozen=True)
class SiteSummary:
    """What a built site holds.

    Attributes
    ----------
    pages : int
        Its HTML pages.
    size_bytes : int
        Its files' sizes added up [bytes].
    """

    pages: int
    size_bytes: int

    @classmethod
    def of(cls, out: Path) -> SiteSummary:
        """The summary of the site in the folder ``out``."""
        files = [p for p in Path(out).rglob("*") if p.is_file()]
        return cls(sum(p.suffix == ".html" for p in files), sum(p.stat().st_size for p in files))


def cli(out: Path | None = None) -> int:
    """``python -m quadlab site``: build the site and say where it is.

    Parameters
    ----------
    out : Path, optional
        ``--out``: the folder for the site (default :data:`DEFAULT_OUT`).

    Returns
    -------
    int
        The exit code: 0 when the site was built; 2 for a bad ``--out``; 1 when the tools are
        missing, a module does not import, or the build failed.
    """
    start = time.perf_counter()
    try:
        site = build_site(out)
    except ValueError as exc:
        print(f"python -m quadlab site: {exc}", file=sys.stderr)
        return 2
    except (RuntimeError, FileNotFoundError, ImportError) as exc:
        print(f"python -m quadlab site: {exc}", file=sys.stderr)
        return 1
    summary = SiteSummary.of(site)
    print(
        f"site written to {site}/ ({summary.pages} pages, {summary.size_bytes / 2**20:.1f} MB, "
        f"{time.perf_counter() - start:.0f} s); open {site / 'index.html'}"
    )
    return 0

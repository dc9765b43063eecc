"""The docstrings, read from the source with ``ast`` (nothing is imported).

* every public function and public method (``__init__`` and ``__call__`` included) names each
  of its parameters in the numpydoc ``Parameters`` (or ``Other Parameters``) section of its
  docstring, ``__init__``'s in the class's docstring or its own; ``self``/``cls`` excepted,
  ``*args``/``**kwargs`` by their names;
* every ``*.md`` file the package and the benchmarks cite exists in the repository (nothing
  cites notes outside it).

Public: a module-level function or a method of a module-level class, in a module, class and
function whose names do not start with ``_``; properties are attributes, not functions.
"""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ((ROOT / "pwaqr_drake", "pwaqr_drake"), (ROOT / "systems", "systems"))
#: Files ``reproduce`` writes (cited as outputs, not read).
OUTPUTS = {"report.md"}


def _sources():
    for base, label in PACKAGES:
        for path in sorted(base.rglob("*.py")):
            parts = path.relative_to(base).parts
            if label == "pwaqr_drake" and parts[0] == "systems":
                continue  # the development symlink to systems/
            if any(part.startswith("_") and part != "__init__.py" for part in parts):
                continue
            yield f"{label}/{'/'.join(parts)}", path


def documented(docstring: str | None) -> set[str]:
    """The names the numpydoc ``Parameters`` and ``Other Parameters`` sections list."""
    lines = (docstring or "").expandtabs().splitlines()

    def header(k):
        return (k + 1 < len(lines) and lines[k].strip()
                and set(lines[k + 1].strip()) == {"-"} and len(lines[k + 1].strip()) >= 3)

    names, inside, indent = set(), False, 0
    for k, line in enumerate(lines):
        if header(k):
            inside = lines[k].strip() in ("Parameters", "Other Parameters")
            indent = len(line) - len(line.lstrip())
            continue
        stripped = line.strip()
        if (inside and stripped and len(line) - len(line.lstrip()) == indent
                and not set(stripped) <= {"-"}):
            entry = stripped.split(" : ")[0].rstrip(":")
            names.update(part.strip() for part in entry.split(","))
    return names


def _parameters(function, method: bool) -> list[str]:
    arguments = function.args
    names = [a.arg for a in arguments.posonlyargs + arguments.args + arguments.kwonlyargs]
    static = any(isinstance(d, ast.Name) and d.id == "staticmethod"
                 for d in function.decorator_list)
    if method and not static and names and names[0] in ("self", "cls"):
        names = names[1:]
    if arguments.vararg:
        names.append("*" + arguments.vararg.arg)
    if arguments.kwarg:
        names.append("**" + arguments.kwarg.arg)
    return names


def _is_property(function) -> bool:
    return any((isinstance(d, ast.Name) and d.id in ("property", "cached_property"))
               or (isinstance(d, ast.Attribute) and d.attr in ("setter", "deleter"))
               for d in function.decorator_list)


def _undocumented_in(tree) -> list[tuple[str, list[str]]]:
    found = []

    def check(name, function, listed, method):
        missing = [p for p in _parameters(function, method)
                   if p not in listed and p.lstrip("*") not in listed]
        if missing:
            found.append((name, missing))

    functions = (ast.FunctionDef, ast.AsyncFunctionDef)
    for node in tree.body:
        if isinstance(node, functions) and not node.name.startswith("_"):
            check(node.name, node, documented(ast.get_docstring(node)), False)
        if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            for item in node.body:
                public = not item.name.startswith("_") if isinstance(item, functions) else False
                if (isinstance(item, functions) and not _is_property(item)
                        and (public or item.name in ("__init__", "__call__"))):
                    listed = documented(ast.get_docstring(item))
                    if item.name == "__init__":
                        listed |= documented(ast.get_docstring(node))
                    check(f"{node.name}.{item.name}", item, listed, True)
    return found


def undocumented() -> list[str]:
    return [f"{where}: {name} ({', '.join(missing)})"
            for where, path in _sources()
            for name, missing in _undocumented_in(ast.parse(path.read_text()))]


def test_the_scan_reads_numpydoc_and_sees_the_package():
    doc = """Summary.

    Parameters
    ----------
    a, b : int
        The first two.
    c
    **options
        Passed on.

    Returns
    -------
    d : int
        Not a parameter.
    """
    assert documented(doc) == {"a", "b", "c", "**options"}
    source = ("def f(a, b, c, *, d=1, **options):\n    '''S.\n\n    Parameters\n    ----------\n"
              "    a, b : int\n    c\n    **options\n    '''\n\n\nclass K:\n    '''K.\n\n"
              "    Parameters\n    ----------\n    x : float\n    '''\n\n"
              "    def __init__(self, x):\n        pass\n\n    def m(self, y):\n        pass\n\n"
              "    @property\n    def p(self):\n        return 1\n")
    assert _undocumented_in(ast.parse(source)) == [("f", ["d"]), ("K.m", ["y"])]
    sources = dict(_sources())
    assert "pwaqr_drake/synthesis/pl.py" in sources and "systems/box_valkyrie/model.py" in sources
    assert "pwaqr_drake/experiments/contract.py" in sources


def test_every_public_function_documents_its_parameters():
    assert undocumented() == []


def test_every_cited_markdown_file_is_in_the_repository():
    cited = set()
    for path in [*ROOT.glob("pwaqr_drake/**/*.py"), *ROOT.glob("systems/**/*.py"),
                 *ROOT.glob("benchmarks/*.py"), *ROOT.glob("notebooks/*.ipynb")]:
        cited |= set(re.findall(r"[A-Za-z0-9_./-]+\.md\b", path.read_text()))
    assert "docs/math.md" in cited
    missing = sorted(name for name in cited if name.lstrip("/") not in OUTPUTS
                     and not (ROOT / name.lstrip("/")).is_file())
    assert missing == []

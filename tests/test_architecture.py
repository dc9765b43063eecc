"""The package's layout rules, read from the source with ``ast`` (nothing is imported).

* no module imports a private (underscore) name of another module: a name another module
  needs is public;
* the modules of ``pwaqr_drake`` import each other without a cycle, counting function-level
  imports (a cycle hidden in a function is still a cycle) but not ``if TYPE_CHECKING:`` ones,
  and counting the package ``__init__`` files an import runs;
* no module is over :data:`MAX_LINES` lines;
* no module imports from a higher floor of ``docs/architecture.md`` (:data:`FLOORS`), type-only
  (``if TYPE_CHECKING:``) imports included;
* a module imports modules, or names of modules, never names or subpackages through another
  package's ``__init__`` (the front doors are for users: the package itself imports by
  module path).

The example systems (``systems/``) are installed as ``pwaqr_drake.systems`` and count as
modules of the package. Importing ``pwaqr_drake.synthesis.methods`` from a module of
another floor first runs ``pwaqr_drake/synthesis/__init__.py``, which imports
every module of that floor: the import graph has an edge to each package whose ``__init__`` an
import runs, except the importer's own packages (those are already being initialized, and
their modules import each other by module path). A cycle through an ``__init__`` fails at
import time or not depending on which module is imported first.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MAX_LINES = 500


def _modules():
    """``{module name: (path, is_package)}`` of ``pwaqr_drake`` and ``systems``."""
    modules = {}
    for base, package in ((ROOT / "pwaqr_drake", "pwaqr_drake"),
                          (ROOT / "systems", "pwaqr_drake.systems")):
        for path in sorted(base.rglob("*.py")):
            parts = path.relative_to(base).with_suffix("").parts
            if package == "pwaqr_drake" and parts[0] == "systems":
                continue  # the development symlink to systems/
            is_package = parts[-1] == "__init__"
            if is_package:
                parts = parts[:-1]
            modules[".".join((package,) + parts)] = (path, is_package)
    return modules


MODULES = _modules()


def _is_type_checking(test) -> bool:
    return ((isinstance(test, ast.Name) and test.id == "TYPE_CHECKING")
            or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"))


def _imports(tree, type_only: bool = False):
    """Every ``Import`` and ``ImportFrom`` node, at any depth, outside ``if TYPE_CHECKING:``
    (inside too when ``type_only``)."""
    found = []

    def visit(node):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child.test) and not type_only:
                for grandchild in child.orelse:
                    visit_node(grandchild)
                continue
            visit_node(child)

    def visit_node(node):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found.append(node)
        visit(node)

    visit(tree)
    return found


def _source_module(name, node):
    """The absolute module a ``from ... import`` node reads from."""
    if not node.level:
        return node.module
    path, is_package = MODULES[name]
    package = name.split(".") if is_package else name.split(".")[:-1]
    base = package[:len(package) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def _edges(name, type_only: bool = False):
    """``[(imported module, imported name or None, line)]`` of the package's modules (with
    the type-only imports when ``type_only``)."""
    path, _ = MODULES[name]
    edges = []
    for node in _imports(ast.parse(path.read_text(), str(path)), type_only):
        if isinstance(node, ast.Import):
            edges.extend((alias.name, None, node.lineno) for alias in node.names
                         if alias.name in MODULES)
            continue
        source = _source_module(name, node)
        for alias in node.names:
            submodule = f"{source}.{alias.name}"
            if submodule in MODULES:
                edges.append((submodule, None, node.lineno))
            elif source in MODULES:
                edges.append((source, alias.name, node.lineno))
    return edges


GRAPH = {name: _edges(name) for name in MODULES}
#: The same with the type-only imports: a type-only import is a dependency too.
TYPED_GRAPH = {name: _edges(name, type_only=True) for name in MODULES}

#: The floors of ``docs/architecture.md``, lowest first, by the first part of a module's name
#: after ``pwaqr_drake``. The base is ``errors``, ``validation``, ``records`` and
#: ``version``; ``fileio`` (with ``file_reader`` and ``lcs_file``), ``plotting`` and ``testing``
#: use the model alone and sit on its
#: floor; ``result_file`` saves synthesis results; the example systems sit above the Drake
#: floor (the cart-pole's plant is a Diagram) and below the experiments; the front door
#: (``pwaqr_drake/__init__.py``), ``reproduce`` with ``report_summary``, and ``cli`` are the top.
FLOORS = (("errors", "validation", "records", "version"),
          ("model", "fileio", "file_reader", "lcs_file", "plotting", "testing"), ("sdp",),
          ("analysis",),
          ("synthesis", "result_file"), ("mpc",), ("drake",), ("systems",), ("experiments",),
          ("", "reproduce", "report_summary", "cli"))


def floor(name: str) -> int:
    """The floor of the module or package ``name`` (an index of :data:`FLOORS`)."""
    part = name.split(".")[1] if "." in name else ""
    (found,) = [k for k, parts in enumerate(FLOORS) if part in parts]
    return found


def _upward_imports():
    return sorted(f"{name}:{line} imports {target} (floor {floor(target)} above {floor(name)})"
                  for name, edges in TYPED_GRAPH.items()
                  for source, _, line in edges
                  for target in [source] + _packages_run(name, source)
                  if floor(target) > floor(name))


def _through_front_doors():
    """Imports of a name, or of a subpackage, from a package that is not the importer's own
    (``from ..systems.cartpole import Q``, ``from ..systems import cartpole``)."""
    found = []
    for name, edges in TYPED_GRAPH.items():
        own = {".".join(name.split(".")[:k]) for k in range(1, name.count(".") + 1)}
        if MODULES[name][1]:
            own.add(name)
        for source, imported, line in edges:
            package = MODULES[source][1] and source not in own
            if package and (imported is not None or source != name):
                found.append(f"{name}:{line} imports {imported or source} through "
                             f"{source}/__init__.py")
    return sorted(found)


def _packages_run(importer, imported):
    """The packages whose ``__init__`` importing ``imported`` from ``importer`` runs."""
    parts = imported.split(".")
    ancestors = {".".join(parts[:k]) for k in range(1, len(parts))}
    own = {".".join(importer.split(".")[:k]) for k in range(1, len(importer.split(".")) + 1)}
    return sorted(package for package in ancestors - own if package in MODULES)


def _successors():
    """The import graph, type-only imports included: explicit imports and the package
    ``__init__`` files they run."""
    return {name: sorted({target for source, _, _ in edges
                          for target in [source] + _packages_run(name, source)})
            for name, edges in TYPED_GRAPH.items()}


def _private_imports():
    return sorted(f"{name}:{line} imports {imported} from {source}"
                  for name, edges in GRAPH.items()
                  for source, imported, line in edges
                  if imported is not None and imported.startswith("_")
                  and not (imported.startswith("__") and imported.endswith("__"))
                  and source != name)


def _cycles():
    """One cycle per strongly connected component of more than one module (Tarjan)."""
    successors = _successors()
    index, low, stack, on_stack, components = {}, {}, [], set(), []

    def connect(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in successors[v]:
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in successors[v]:
                components.append(sorted(component))

    for name in sorted(successors):
        if name not in index:
            connect(name)
    return components


def _long_modules():
    return sorted(f"{name} ({count} lines)" for name, (path, _) in MODULES.items()
                  if (count := len(path.read_text().splitlines())) > MAX_LINES)


def test_the_scan_sees_the_package():
    # The rules below are vacuous if the scan finds nothing: it sees the floors, the systems
    # and the edges between them.
    for name in ("pwaqr_drake.model.pwa", "pwaqr_drake.synthesis.pl", "pwaqr_drake.mpc.hybrid",
                 "pwaqr_drake.systems.box_valkyrie.plant", "pwaqr_drake.experiments.comparison"):
        assert name in MODULES
    assert ("pwaqr_drake.model.pwa", "PiecewiseAffineSystem") in {
        (source, imported) for source, imported, _ in GRAPH["pwaqr_drake.synthesis.pl"]}
    # A function-level import is an edge too, and so is the floor's __init__ it runs.
    assert any(source == "pwaqr_drake.synthesis.pl"
               for source, _, _ in GRAPH["pwaqr_drake.cli"])
    assert "pwaqr_drake.synthesis" in _successors()["pwaqr_drake.cli"]
    assert "pwaqr_drake.synthesis" not in _successors()["pwaqr_drake.synthesis.pwa_bmi"]


def test_no_private_name_is_imported_across_modules():
    assert _private_imports() == []


def test_no_import_cycle():
    assert _cycles() == []


def test_every_module_is_on_a_floor_and_the_scan_sees_type_only_imports():
    assert {floor(name) for name in MODULES} == set(range(len(FLOORS)))
    assert floor("pwaqr_drake.systems.box_valkyrie.plant") == floor("pwaqr_drake.drake") + 1
    assert floor("pwaqr_drake.experiments.box_valkyrie.push_mpc") == floor("pwaqr_drake.cli") - 1
    # result_file imports the synthesis result for its annotation only.
    assert "pwaqr_drake.synthesis.pl" in {source for source, _, _
                                          in TYPED_GRAPH["pwaqr_drake.result_file"]}
    assert "pwaqr_drake.synthesis.pl" not in {source for source, _, _
                                              in GRAPH["pwaqr_drake.result_file"]}


def test_no_module_imports_from_a_higher_floor():
    assert _upward_imports() == []


def test_the_package_imports_by_module_path_not_through_front_doors():
    assert _through_front_doors() == []


def test_no_module_is_over_500_lines():
    assert _long_modules() == []

"""The layering contract (docs/ARCHITECTURE.md): every import inside the library points down the layers,
nothing but the bakes layer reaches the file readers and writers in ``bakekit.io``, and no module imports
itself back through others.

The imports are read from the source (``ast``), function-local ones included, so an upward call cannot
hide in a function body. Imports under ``if TYPE_CHECKING:`` are annotations and do not count.
"""
from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

LIBRARY = Path(__file__).resolve().parent.parent / "bakekit"

# Lowest first. A module may import from its own layer (the graph must stay acyclic) and from any layer
# below. A module is placed by its full dotted name, else by its first component (``io.images`` -> io).
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("base", ("__init__", "errors", "conventions", "encode", "progress", "summary", "limits")),
    ("kernels", ("sampling", "raster", "raycast", "geometry", "parallel", "teapot", "groups", "udim", "sh", "dfg",
                 "blockcompress", "texformats")),
    ("io", ("io",)),
    ("models", ("surfaces", "expr", "tangents")),
    ("domain", ("height", "bump", "meshbake", "lightvec", "preview", "compare", "envmap", "cubemap", "scene",
                "ibl", "mips")),
    # mipoutput writes mip chains to files (io.images, io.textures): a file-level module like the bakes
    ("bakes", ("bakes", "recipe", "mipoutput")),
)

# Layers that may import bakekit.io: io itself and the file-to-file layer. The array layers above io take
# arrays and return arrays; files are the bakes' business.
IO_USERS = ("io", "bakes")

# Packages outside the contract: none since bench left the library for cli/bench (issue 10, item 3).
OUTSIDE: tuple[str, ...] = ()

# Known edges that break a rule, each with the reason it remains. Keep this short; an entry that is no
# longer needed fails the test, so the list cannot go stale.
EXCEPTIONS: dict[tuple[str, str], str] = {
    ("meshbake", "io.meshes"): "MeshData (the mesh type lives with its readers; mesh geometry is in "
                               "bakekit.geometry)",
    ("scene", "io.scene"): "Scene, SceneMesh: the scene description lives with its file format (as MeshData "
                           "does with io.meshes); capture builds none from files",
}


def module_name(path: Path) -> str:
    parts = path.relative_to(LIBRARY).with_suffix("").parts
    if parts[-1] == "__init__" and len(parts) > 1:
        parts = parts[:-1]
    return ".".join(parts)


def _is_package(name: str, root: Path) -> bool:
    return (root.joinpath(*name.split(".")) / "__init__.py").is_file()


def _exists(name: str, root: Path) -> bool:
    p = root.joinpath(*name.split("."))
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    """ids of the import nodes inside ``if TYPE_CHECKING:`` blocks."""
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If):
            test = node.test
            name = test.id if isinstance(test, ast.Name) else test.attr if isinstance(test, ast.Attribute) else None
            if name == "TYPE_CHECKING":
                for inner in node.body:
                    for sub in ast.walk(inner):
                        skip.add(id(sub))
    return skip


def imports_of(source: str | ast.AST, module: str, root: Path = LIBRARY) -> set[str]:
    """The ``bakekit`` modules ``source`` (the text of ``module``, a dotted name under ``bakekit``, or its
    parsed tree) imports, anywhere in the file, as dotted names under ``bakekit`` (``"io.images"``)."""
    tree = ast.parse(source) if isinstance(source, str) else source
    skip = _type_checking_nodes(tree)
    package = module if _is_package(module, root) else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == "bakekit" or alias.name.startswith("bakekit."):
                    found.add(alias.name.removeprefix("bakekit").lstrip(".") or "__init__")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".") if package else []
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                target = ".".join(base + ([node.module] if node.module else []))
            elif node.module and (node.module == "bakekit" or node.module.startswith("bakekit.")):
                target = node.module.removeprefix("bakekit").lstrip(".")
            else:
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}" if target else alias.name
                if _exists(sub, root):
                    found.add(sub)  # ``from . import lightvec``: the submodule itself
                else:
                    found.add(target or "__init__")
    found.discard(module)
    return found


@functools.lru_cache(maxsize=None)
def _sources(root: Path = LIBRARY) -> tuple[tuple[str, Path, ast.AST], ...]:
    """``(module name, path, parsed tree)`` of every library module inside the contract, parsed once."""
    out = []
    for path in sorted(root.rglob("*.py")):
        name = module_name(path)
        if name.split(".")[0] not in OUTSIDE:
            out.append((name, path, ast.parse(path.read_text(encoding="utf-8"))))
    return tuple(out)


@functools.lru_cache(maxsize=None)
def _graph(root: Path) -> dict[str, frozenset[str]]:
    return {name: frozenset(imports_of(tree, name, root)) for name, _, tree in _sources(root)}


def import_graph(root: Path = LIBRARY) -> dict[str, set[str]]:
    return {name: set(targets) for name, targets in _graph(root).items()}


def layer_of(module: str) -> int | None:
    for candidate in (module, module.split(".")[0]):
        for rank, (_, members) in enumerate(LAYERS):
            if candidate in members:
                return rank
    return None


def violations(graph: dict[str, set[str]], exceptions=EXCEPTIONS) -> list[str]:
    """Every edge of ``graph`` that points up a layer, or into io from an array layer, not excused."""
    found = []
    for importer, targets in sorted(graph.items()):
        a = layer_of(importer)
        if a is None:
            found.append(f"{importer}: not placed in a layer (add it to LAYERS in tests/test_layers.py)")
            continue
        for target in sorted(targets):
            b = layer_of(target)
            if b is None:
                if target.split(".")[0] not in OUTSIDE:
                    found.append(f"{target}: not placed in a layer (imported by {importer})")
                else:
                    found.append(f"{importer} imports {target}, which is outside the library")
                continue
            if (importer, target) in exceptions:
                continue
            if b > a:
                found.append(f"{importer} ({LAYERS[a][0]}) imports {target} ({LAYERS[b][0]}): an upward import")
            elif LAYERS[b][0] == "io" and LAYERS[a][0] not in IO_USERS:
                found.append(f"{importer} ({LAYERS[a][0]}) imports {target}: only {', '.join(IO_USERS)} touch files")
    return found


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), each sorted."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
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
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


# ---------------------------------------------------------------------------------------------------
# The contract on the real library
# ---------------------------------------------------------------------------------------------------
def test_every_import_points_down_the_layers():
    graph = import_graph()
    assert len(graph) > 20 and "bakes.normal" in graph  # the walk found the library
    assert violations(graph) == []


def test_no_import_cycles():
    assert cycles(import_graph()) == []


def test_every_exception_is_still_needed():
    graph = import_graph()
    stale = [f"{a} -> {b}" for (a, b) in EXCEPTIONS if b not in graph.get(a, set())]
    assert stale == [], "remove these entries from EXCEPTIONS: the import is gone"


def test_the_library_never_imports_the_cli_or_click():
    for _, path, tree in _sources(LIBRARY):
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else [])
            for name in names:
                assert name.split(".")[0] not in ("click", "bakekit_cli"), f"{path}: imports {name}"


def test_only_the_bakes_build_summaries():
    """``BakeSummary(...)`` is called only in the bakes layer (the domain returns arrays and stats)."""
    callers = []
    for name, _, tree in _sources(LIBRARY):
        if layer_of(name) == layer_of("bakes"):
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", None)) == "BakeSummary":
                callers.append(name)
    assert callers == []


# ---------------------------------------------------------------------------------------------------
# The rule itself: it must catch what it exists to catch
# ---------------------------------------------------------------------------------------------------
def test_a_function_local_upward_import_is_seen():
    source = (
        "import numpy as np\n"
        "from .encode import encode_vectors\n"
        "def f():\n"
        "    from .bakes.normal import bake_normal\n"
        "    from .io.images import write_image\n"
        "    return bake_normal\n"
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n"
        "    from .summary import BakeSummary\n"
    )
    found = imports_of(source, "height")
    assert found == {"encode", "bakes.normal", "io.images"}
    problems = violations({"height": found})
    assert any("bakes.normal" in p and "upward" in p for p in problems)
    assert any("io.images" in p and "touch files" in p for p in problems)
    assert len(problems) == 2


def test_relative_imports_resolve_from_packages():
    assert imports_of("from .. import lightvec\nfrom . import sources\nfrom ..io.images import read_image\n",
                      "bakes.preview") == {"lightvec", "bakes.sources", "io.images"}
    assert imports_of("from ..errors import MeshError\nfrom .paths import atomic_path\n",
                      "io.images") == {"errors", "io.paths"}
    assert imports_of("import bakekit.height\nfrom bakekit import cubemap\n", "bakes.cubemap") == {"height", "cubemap"}


@pytest.mark.parametrize("graph, expected", [
    ({"height": {"bakes.normal"}}, ["upward"]),             # domain -> bakes
    ({"encode": {"raster"}}, ["upward"]),                   # base -> kernels
    ({"cubemap": {"io.images"}}, ["touch files"]),          # domain -> io
    ({"bakes.cubemap": {"io.images", "cubemap"}}, []),      # bakes -> io and domain: fine
    ({"io.images": {"encode"}}, []),                        # io -> base: fine
    ({"io.images": {"cubemap"}}, ["upward"]),               # io -> domain
    ({"newthing": {"encode"}}, ["not placed"]),             # an unplaced module
])
def test_the_rule_on_synthetic_graphs(graph, expected):
    problems = violations(graph, exceptions={})
    assert len(problems) == len(expected)
    for p, word in zip(problems, expected):
        assert word in p


def test_cycles_are_found():
    assert cycles({"cubemap": {"scene"}, "scene": {"cubemap"}, "height": {"encode"}}) == [["cubemap", "scene"]]
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []

"""The package's layers, read from the source (ast; nothing is imported): every
`import` and `from ... import` of every module, function-local ones included, so a lazy
import cannot hide a dependency.

- Nothing below the nodes imports them: `beltgrip.nodes.<type>` are shells over the
  logic, started by name (`beltgrip.pipeline.node_module`, importlib, not a static
  import). The exceptions are the CLI verbs that run one node in their own process,
  `beltgrip record` (the recorder) and `beltgrip replay` (the replayer): they are the
  launcher, above the nodes, not logic below them.
- The simulator, which judges a trial, does not import the controller it judges (its
  rules: beltgrip.sim.rules).
- The contact analysis is perception's (perception/contacts.py: computed from the hull
  the camera sees, carried by the observation, measured by the accuracy bench); the
  controller reads it. Perception uses of control only `control.equations`, the paper's
  equations as pure functions importing nothing of the package (eq. 3's rotation).
- No import cycles between modules, counting function-local imports too: a local import
  defers the cost of loading a module, not the dependency, and none is needed to break a
  cycle. Imports under `if TYPE_CHECKING:` are not counted (never run).
"""

from __future__ import annotations

import ast
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# The CLI verbs that run a node in-process (see the module docstring), and the dora
# bench's recorder, a node shell on dora's events that takes our recorder node's
# parameters as that node maps them: (importer, node).
NODE_IMPORTS_ALLOWED = {
    ("beltgrip.commands.record", "beltgrip.nodes.recorder"),
    ("beltgrip.commands.replay", "beltgrip.nodes.replayer"),
    ("beltgrip.bench.dora_nodes.recorder", "beltgrip.nodes.recorder"),
}


@dataclass(frozen=True)
class Edge:
    src: str
    dst: str
    line: int
    local: bool  # inside a function

    def __str__(self) -> str:
        where = "function-local" if self.local else "top-level"
        return f"{self.src} -> {self.dst} (line {self.line}, {where})"


def _modules() -> dict[str, Path]:
    """Every module of the package, by dotted name, from pyproject's package-dir."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    dirs = {pkg: ROOT / d for pkg, d in cfg["package-dir"].items()}
    mods: dict[str, Path] = {}
    for pkg, folder in dirs.items():
        # a folder mapped to a package of its own, inside this one, is that package's
        nested = [d for d in dirs.values() if d != folder and d.is_relative_to(folder)]
        for path in sorted(folder.rglob("*.py")):
            if any(path.is_relative_to(d) for d in nested):
                continue
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            mods[".".join([pkg, *parts])] = path
    return mods


def _is_type_checking(test: ast.expr) -> bool:
    return "TYPE_CHECKING" in ast.unparse(test)


def _imports(name: str, path: Path, mods: dict[str, Path]) -> Iterator[Edge]:
    is_pkg = path.name == "__init__.py"

    def resolve(node: ast.ImportFrom) -> str:
        if not node.level:
            return node.module or ""
        base = name.split(".") if is_pkg else name.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        return ".".join(base + ([node.module] if node.module else []))

    def walk(node: ast.AST, local: bool) -> Iterator[Edge]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                yield from (e for s in child.orelse for e in walk(s, local))
                continue
            in_func = local or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef)
            if isinstance(child, ast.Import):
                for alias in child.names:
                    yield Edge(name, alias.name, child.lineno, local)
            elif isinstance(child, ast.ImportFrom):
                mod = resolve(child)
                for alias in child.names:
                    sub = f"{mod}.{alias.name}"
                    yield Edge(name, sub if sub in mods else mod, child.lineno, local)
            yield from walk(child, in_func)

    tree = ast.parse(path.read_text(), str(path))
    for edge in walk(tree, False):
        if edge.dst == "beltgrip" or edge.dst.startswith("beltgrip."):
            yield edge


def _graph() -> tuple[dict[str, Path], list[Edge]]:
    mods = _modules()
    return mods, [e for n, p in mods.items() for e in _imports(n, p, mods)]


def _in(name: str, pkg: str) -> bool:
    return name == pkg or name.startswith(pkg + ".")


def test_the_walk_sees_the_package() -> None:
    """Guards the rules below against passing on an empty or misread graph."""
    mods, edges = _graph()
    assert {"beltgrip.bus.runtime", "beltgrip.nodes.sim", "beltgrip.schemas.topics"} <= set(mods)
    pairs = {(e.src, e.dst) for e in edges}
    assert ("beltgrip.nodes.sim", "beltgrip.bus.runtime") in pairs
    assert ("beltgrip.commands.record", "beltgrip.nodes.recorder") in pairs  # function-local
    assert all(e.dst in mods for e in edges if _in(e.dst, "beltgrip.nodes")), "unresolved"


def test_nothing_below_the_nodes_imports_them() -> None:
    _, edges = _graph()
    bad = [
        str(e)
        for e in edges
        if _in(e.dst, "beltgrip.nodes")
        and not _in(e.src, "beltgrip.nodes")
        and (e.src, e.dst) not in NODE_IMPORTS_ALLOWED
    ]
    assert not bad, "modules below the nodes import them:\n" + "\n".join(bad)


def test_the_simulator_does_not_import_the_controller() -> None:
    _, edges = _graph()
    bad = [str(e) for e in edges if _in(e.src, "beltgrip.sim") and _in(e.dst, "beltgrip.control")]
    assert not bad, "the judge imports the judged:\n" + "\n".join(bad)


def test_perception_uses_only_the_equations_of_control() -> None:
    _, edges = _graph()
    bad = [
        str(e)
        for e in edges
        if _in(e.src, "beltgrip.perception")
        and _in(e.dst, "beltgrip.control")
        and e.dst != "beltgrip.control.equations"
    ]
    assert not bad, "perception depends on the controller:\n" + "\n".join(bad)
    eq = [str(e) for e in edges if e.src == "beltgrip.control.equations"]
    assert not eq, "control.equations must stay a leaf:\n" + "\n".join(eq)


def _cycles(nodes: set[str], edges: list[Edge]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    adj: dict[str, set[str]] = {n: set() for n in nodes}
    for e in edges:
        if e.dst in adj and e.dst != e.src:
            adj[e.src].add(e.dst)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    for root in sorted(adj):
        if root in index:
            continue
        work = [(root, iter(sorted(adj[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        x = stack.pop()
                        on_stack.discard(x)
                        comp.append(x)
                        if x == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
            elif w not in index:
                index[w] = low[w] = len(index)
                stack.append(w)
                on_stack.add(w)
                work.append((w, iter(sorted(adj[w]))))
            elif w in on_stack:
                low[v] = min(low[v], index[w])
    return out


def test_no_import_cycles() -> None:
    mods, edges = _graph()
    cycles = _cycles(set(mods), edges)
    shown = [" <-> ".join(c) for c in cycles]
    assert not cycles, "import cycles (function-local imports counted):\n" + "\n".join(shown)


def test_the_cycle_check_finds_a_cycle() -> None:
    e = [Edge("a", "b", 1, False), Edge("b", "c", 1, True), Edge("c", "a", 1, False)]
    assert _cycles({"a", "b", "c", "d"}, [*e, Edge("d", "a", 1, False)]) == [["a", "b", "c"]]


def test_the_package_is_imported_by_its_installed_names() -> None:
    """nodes/ and schemas/ install as beltgrip.nodes and beltgrip.schemas: `import nodes.x`
    resolves only when the repository root is the working directory (a launch from any
    other folder fails), and loads the module a second time under another name."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    top_level = {d.split("/")[0] for d in cfg["package-dir"].values()} - {"beltgrip"}
    bad = []
    for name, path in _modules().items():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            mods = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom) and not node.level
                else []
            )
            bad += [f"{name}: {m}" for m in mods if m.split(".")[0] in top_level]
    assert top_level == {"nodes", "schemas"}
    assert not bad, "imports by the folder's name, not the installed one:\n" + "\n".join(bad)

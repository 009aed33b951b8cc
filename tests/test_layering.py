"""The package layering, checked two independent ways:

1. by running Python: every module of runtime/ imports in a fresh process where export/, bench/, demo/ and
   torch are made unimportable (a meta-path finder that raises ImportError for them);
2. by reading the source: the import graph of the first-party modules (every ``import`` statement, those
   inside functions included, parsed with ``ast``) has only downward edges (runtime <- export <- bench/demo)
   and no circle (Tarjan's strongly connected components: each must be a single module without a self-edge);
3. the wings of runtime/ (docs/runtime.md, "The house"): runtime/ holds the hall's modules and the wings'
   packages and nothing else, and a wing reaches another wing only through that wing's package (what its
   ``__init__.py`` exports), never its inner modules.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

from conftest import REPO

PACKAGES = ("runtime", "export", "bench", "demo")
LAYER = {"runtime": 0, "export": 1, "bench": 2, "demo": 2}
# module edges that may point upwards (none left: the metrics moved to runtime/metrics.py, the demo to demo/)
ALLOWED_UP: set[str] = set()


def module_files() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        root = REPO / pkg
        if not root.is_dir():
            continue
        for path in sorted(root.rglob("*.py")):
            rel = path.relative_to(REPO).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def imports_of(path: Path, name: str, modules: set[str]) -> set[str]:
    """First-party modules imported anywhere in the file (resolved to the longest known module name)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = set()
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(tree):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative import
                parent = name.split(".") if is_pkg else name.split(".")[:-1]
                parent = parent[: len(parent) - (node.level - 1)]
                base = ".".join(parent + ([base] if base else []))
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        for t in targets:
            while t and t not in modules:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def graph() -> dict[str, set[str]]:
    files = module_files()
    mods = set(files)
    return {m: imports_of(p, m, mods) for m, p in files.items()}


def strongly_connected(g: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's algorithm (iterative)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]
    for root in g:
        if root in index:
            continue
        work = [(root, iter(sorted(g[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(g.get(w, ())))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    out.append(comp)
    return out


def test_tarjan_finds_a_planted_circle():
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    comps = sorted(sorted(c) for c in strongly_connected(g))
    assert comps == [["a", "b", "c"], ["d"]]


def test_imports_point_down_only():
    bad = []
    for mod, deps in graph().items():
        for dep in deps:
            a, b = mod.split(".")[0], dep.split(".")[0]
            if LAYER[b] > LAYER[a] or (LAYER[b] == LAYER[a] and a != b):
                if f"{mod} -> {dep}" not in ALLOWED_UP:
                    bad.append(f"{mod} -> {dep}")
    assert bad == [], bad


def test_no_module_imports_itself_through_a_circle():
    g = graph()
    assert len(g) > 30  # the walk really found the tree
    circles = [sorted(c) for c in strongly_connected(g) if len(c) > 1]
    assert circles == [], circles


def test_runtime_imports_without_export_bench_or_torch():
    code = (
        "import sys, pkgutil, importlib, importlib.abc\n"
        "BLOCKED = ('export', 'bench', 'demo', 'torch')\n"
        "class Block(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in BLOCKED:\n"
        "            raise ImportError(f'{name} is blocked in this test')\n"
        "sys.meta_path.insert(0, Block())\n"
        "import runtime\n"
        "names = sorted(m.name for m in pkgutil.walk_packages(runtime.__path__, 'runtime.'))\n"
        "for n in names:\n"
        "    importlib.import_module(n)\n"
        "assert not [m for m in sys.modules if m.split('.')[0] in BLOCKED]\n"
        "print(len(names))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert int(proc.stdout.strip()) >= 20


HALL = {"__init__", "cli", "pipeline", "stream", "types", "errors", "geometry", "timing", "progress", "metrics"}
WINGS = {"contract", "detect", "track", "hoe", "heading", "robot", "ros", "io", "engine", "batch"}


def wing_violations(g: dict[str, set[str]]) -> list[str]:
    """Edges from a module inside one wing to an inner module of another wing (runtime.W.x -> runtime.V.y)."""
    bad = []
    for mod, deps in g.items():
        parts = mod.split(".")
        if parts[0] != "runtime" or len(parts) < 3 or parts[1] not in WINGS:
            continue
        for dep in deps:
            d = dep.split(".")
            if d[0] == "runtime" and len(d) >= 3 and d[1] in WINGS and d[1] != parts[1]:
                bad.append(f"{mod} -> {dep}")
    return sorted(bad)


def test_runtime_is_the_hall_and_the_wings():
    root = REPO / "runtime"
    loose = sorted(p.stem for p in root.glob("*.py") if p.stem not in HALL)
    assert loose == [], f"runtime/ should hold only the hall's modules, found {loose}"
    packages = {p.name for p in root.iterdir() if p.is_dir() and (p / "__init__.py").is_file()}
    assert packages == WINGS
    for wing in sorted(WINGS):
        doc = ast.get_docstring(ast.parse((root / wing / "__init__.py").read_text(encoding="utf-8")))
        assert doc and f"The {wing} wing" in doc and "xports" in doc, wing


def test_wings_meet_only_through_their_packages():
    assert wing_violations(graph()) == []


def test_the_wing_rule_catches_a_private_import(tmp_path):
    """The rule's own check, on a planted edge and on the allowed forms."""
    g = {"runtime.ros.bag_source": {"runtime.io.sources", "runtime.io", "runtime.types"},
         "runtime.ros.messages": {"runtime.ros.bag_source"}, "runtime.pipeline": {"runtime.heading.temporal"}}
    assert wing_violations(g) == ["runtime.ros.bag_source -> runtime.io.sources"]
    # and on source text, through the same parser the real tree goes through
    pkg = tmp_path / "runtime"
    for rel in ("__init__.py", "io/__init__.py", "io/sources.py", "ros/__init__.py"):
        (pkg / rel).parent.mkdir(parents=True, exist_ok=True)
        (pkg / rel).write_text("")
    (pkg / "ros" / "bag.py").write_text("from runtime.io.sources import PrefetchSource\nfrom runtime.io import x\n")
    mods = {"runtime", "runtime.io", "runtime.io.sources", "runtime.ros", "runtime.ros.bag"}
    found = imports_of(pkg / "ros" / "bag.py", "runtime.ros.bag", mods)
    assert wing_violations({"runtime.ros.bag": found}) == ["runtime.ros.bag -> runtime.io.sources"]


def test_the_hall_base_imports_no_wing():
    """types, errors, geometry, timing, progress: the words every stage speaks, below every wing."""
    composers = {"runtime", "runtime.cli", "runtime.pipeline", "runtime.stream", "runtime.metrics"}
    g = graph()
    bad = sorted(f"{m} -> {d}" for m, deps in g.items() for d in deps
                 if m.count(".") == 1 and m.startswith("runtime.") and m not in composers and m[8:] not in WINGS
                 and d.split(".")[:2][-1] in WINGS and d.startswith("runtime."))
    assert bad == []


MAIN_GUARD = 'if __name__ == "__main__"'


def test_bench_top_level_holds_the_commands_and_its_packages_the_rest():
    """bench/'s layout (bench/__init__.py): a module directly in bench/ is a command; bench.worlds, bench.tracking
    and bench.ros2 hold what the commands share and no command (boxmot's worker runs in another environment, by
    path)."""
    bench = REPO / "bench"
    top = [p for p in bench.glob("*.py") if p.name != "__init__.py"]
    assert top and all(MAIN_GUARD in p.read_text(encoding="utf-8") for p in top), [
        p.name for p in top if MAIN_GUARD not in p.read_text(encoding="utf-8")]
    for pkg in ("worlds", "tracking", "ros2"):
        libs = [p for p in (bench / pkg).glob("*.py") if p.name != "__init__.py"]
        assert libs
        commands = [p.name for p in libs
                    if MAIN_GUARD in p.read_text(encoding="utf-8") and not p.stem.endswith("_worker")]
        assert commands == [], f"bench.{pkg} holds a command: {commands}"
    assert {p.parent.name for p in bench.glob("*/__init__.py")} == {"latency", "real_check", "worlds", "tracking",
                                                                  "ros2"}

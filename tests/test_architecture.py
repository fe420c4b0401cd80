"""The package's shape: data flows one way, so no module imports one above it (top-level
or inside a function) and the import graph has no cycles."""

from __future__ import annotations

import ast
import re
from pathlib import Path

PKG = Path(__file__).resolve().parent.parent / "eits"

#: Layers from the bottom; a module may import only its own layer or those below.
LAYERS = [
    {"eits", "eits._numeric", "eits._strict", "eits.fsutil", "eits.io", "eits.ondisk", "eits.chunks",
     "eits.orientation", "eits.config", "eits.safehtml", "eits.micromotion"},
    {"eits.faults", "eits.workers", "eits.store"},
    {"eits.stationary"},
    {"eits.calibration", "eits.frames", "eits.drift"},
    {"eits.epochs"},
    {"eits.wear"},
    {"eits.posture"},
    {"eits.regimen"},  # compliance against the prescription, from the posture epochs
    {"eits.simulate"},  # above every production step: none imports it
    {"eits.evaluation", "eits.plots", "eits.params"},
    {"eits.chain"},
    {"eits.pipeline"},
    {"eits.compare", "eits.exports"},
    {"eits.reporting", "eits.wording"},
    {"eits.study"},
    {"eits.cli", "eits.cli_simulate", "eits.cli_study"},
]


def node(module: str) -> str:
    """Sub-packages count as one node (eits.io.cwa -> eits.io)."""
    parts = module.split(".")
    return ".".join(parts[:2]) if len(parts) > 1 else module


def imports() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for f in PKG.rglob("*.py"):
        rel = f.relative_to(PKG.parent).with_suffix("")
        mod = ".".join(p for p in rel.parts if p != "__init__")
        src = node(mod)
        deps = graph.setdefault(src, set())
        for n in ast.walk(ast.parse(f.read_text())):
            names = []
            if isinstance(n, ast.Import):
                names = [a.name for a in n.names]
            elif isinstance(n, ast.ImportFrom) and n.module and n.level == 0:
                names = [n.module] + [f"eits.{a.name}" for a in n.names
                                      if n.module == "eits" and ((PKG / a.name).is_dir()
                                                                 or (PKG / f"{a.name}.py")
                                                                 .exists())]
            for name in names:
                if name.startswith("eits"):
                    dep = node(name)
                    if dep != src and dep != "eits":
                        deps.add(dep)
    return graph


def layer(mod: str) -> int:
    for i, group in enumerate(LAYERS):
        if mod in group:
            return i
    raise AssertionError(f"{mod} is in no layer of tests/test_architecture.py; add it")


def test_no_module_imports_one_above_it():
    bad = [(m, d) for m, deps in imports().items() for d in deps if layer(d) > layer(m)]
    assert not bad, f"imports upwards: {bad}"


def test_import_graph_has_no_cycles():
    graph = imports()
    state: dict[str, int] = {}

    def visit(m, path):
        if state.get(m) == 1:
            raise AssertionError(f"import cycle: {' -> '.join([*path, m])}")
        if state.get(m) == 2:
            return
        state[m] = 1
        for d in graph.get(m, ()):
            visit(d, [*path, m])
        state[m] = 2

    for m in graph:
        visit(m, [])


def test_one_cache_key_recipe():
    """Stage keys are made by eits.store.stage_key alone: no other module hashes JSON into
    a key of its own (issue 23: four recipes had grown)."""
    import re

    pattern = re.compile(r"sha256\(\s*json\.dumps")
    own = [f.relative_to(PKG).as_posix() for f in PKG.rglob("*.py")
           if f.name != "store.py" and pattern.search(f.read_text())]
    assert own == []


def test_no_production_module_imports_the_simulator():
    """The simulator sits above the steps it imitates: only the simulator itself, the
    command line and the comparison of a simulated patient with its truth may import it."""
    allowed = {"eits.simulate", "eits.cli", "eits.cli_simulate", "eits.compare"}
    users = {m for m, deps in imports().items() if "eits.simulate" in deps}
    assert users <= allowed, sorted(users - allowed)


def test_no_upper_module_forks_or_tunes_the_allocator():
    """Parallel work goes through concurrent.futures (eits.workers); no module sets malloc
    options, numpy's hugepage switch or pauses the garbage collector."""
    bad = re.compile(r"mallopt|_set_madvise_hugepage|gc\.disable\(|os\.fork\(|PR_SET_PDEATHSIG")
    hits = [f.relative_to(PKG).as_posix() for f in PKG.rglob("*.py") if bad.search(f.read_text())]
    assert hits == []


def test_no_module_waits_on_a_lock_but_the_manifest():
    """A report or study never waits for another process (a busy lock is refused,
    fsutil.Busy); only a folder's manifest, held for a few milliseconds, is waited for."""
    waits = re.compile(r"wait=True")
    hits = [f.relative_to(PKG).as_posix() for f in PKG.rglob("*.py")
            if waits.search(f.read_text())]
    assert hits == ["fsutil.py"]
    assert "wait=True" in (PKG / "fsutil.py").read_text().split("def _manifest")[1][:400]


def test_tests_mirror_the_package():
    """The tests of a sub-package live in the folder of its name (tests/io/ for eits.io),
    so a module's test is found in one hop."""
    tests = Path(__file__).parent
    folders = [d.name for d in tests.iterdir() if d.is_dir() and d.name not in ("data",)
               and not d.name.startswith((".", "__"))]
    assert sorted(folders) == sorted(f for f in folders if (PKG / f).is_dir())
    for sub in ("io", "calibration", "orientation", "simulate", "config", "study", "compare",
                "reporting", "plots"):
        assert (tests / sub).is_dir(), sub
        assert not list(tests.glob(f"test_{sub}_*.py")), f"flat tests of eits.{sub} left"

"""The folder map in docs/architecture.md holds: every runtime subpackage imports only the ones
its row allows, every subpackage and top-level module of both packages has a row, and the
figure is the picture of its Graphviz source.

Imports are read with ``ast`` (function-level imports included), so an import hidden inside
a function to dodge the rule is still found."""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from conftest import ROOT

RUNTIME = ROOT / "host" / "armor_runtime"
TRAINING = ROOT / "training" / "armor_train"
ARCH = (ROOT / "docs" / "architecture.md").read_text()

#: docs/architecture.md, "Folder map: host/armor_runtime", the "may import" column.
ALLOWED = {
    "core": set(),
    "robot": {"core"},
    "sensors": {"core", "robot"},
    "ingest": {"core", "sensors"},
    "planning": {"core", "robot", "sensors"},
    "links": {"core", "robot"},
    "view": {"core", "robot", "sensors", "planning"},
    "service": {"core", "robot", "sensors", "ingest", "planning", "links", "view"},
}
#: Where the code does not follow its row yet; docs/architecture.md names each one and why.
#: An entry that no longer happens is fine; a new crossing not listed here fails.
KNOWN_CROSSINGS: set[tuple[str, str]] = set()
TOP = ("cli", "commands", "__main__", "__init__")  # the command-line layer may import everything


def _imported(path: Path, package: str = "armor_runtime") -> set[str]:
    return _imports_of(path.read_text(), path.relative_to(RUNTIME if package == "armor_runtime" else TRAINING),
                       package)


def _imports_of(source: str, rel: Path, package: str) -> set[str]:
    """Top-level names under ``package`` (``armor_runtime.X`` -> X, or another package) a file imports."""
    tree = ast.parse(source, str(rel))
    annotation_only = {id(n) for block in ast.walk(tree) if isinstance(block, ast.If) and _is_type_checking(block.test)
                       for stmt in block.body for n in ast.walk(stmt)}
    out = set()
    for node in ast.walk(tree):
        if id(node) in annotation_only:  # ``if TYPE_CHECKING:``: never imported at run time
            continue
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the file's package
                base = list(rel.parent.parts)[: len(rel.parent.parts) - (node.level - 1)]
                mod = ".".join([package, *base, *(node.module.split(".") if node.module else [])])
                names = [mod] if node.module else [f"{mod}.{a.name}" for a in node.names]
            elif node.module == package:  # from armor_runtime import __version__ / a subpackage
                names = [f"{package}.{a.name}" for a in node.names]
            else:
                names = [node.module or ""]
        root = RUNTIME if package == "armor_runtime" else TRAINING
        for name in names:
            parts = name.split(".")
            if parts[0] == package and len(parts) > 1:
                if (root / parts[1]).is_dir() or (root / f"{parts[1]}.py").is_file():
                    out.add(parts[1])  # else an attribute of the package itself (its version)
            elif parts[0] in ("armor_runtime", "armor_train"):
                out.add(parts[0])
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _stage(path: Path) -> str:
    rel = path.relative_to(RUNTIME)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def test_runtime_stages_import_only_what_their_row_allows():
    crossings = []
    for path in sorted(RUNTIME.rglob("*.py")):
        stage = _stage(path)
        if stage in TOP:
            continue
        assert stage in ALLOWED, f"{path.relative_to(RUNTIME)}: subpackage {stage!r} has no row in ALLOWED"
        for dep in _imported(path, "armor_runtime") - {stage}:
            rel = str(path.relative_to(RUNTIME))
            if dep not in ALLOWED[stage] and (rel, dep) not in KNOWN_CROSSINGS:
                crossings.append(f"{rel} imports {dep}")
    assert not crossings, crossings


def test_the_rule_check_finds_a_crossing():
    """The import reader sees absolute, relative and function-level imports (so the test above can fail),
    and leaves out what is imported for annotations only."""
    source = ("def f():\n    from armor_runtime.planning.tick import Runtime\n"
              "from ..service import config\nfrom . import protocol\nimport armor_train.demo\n"
              "if TYPE_CHECKING:\n    from armor_runtime.links.udp import ControllerLink\n")
    assert _imports_of(source, Path("ingest/probe.py"), "armor_runtime") == {"planning", "service", "ingest",
                                                                              "armor_train"}


def test_the_runtime_does_not_import_training_code():
    users = sorted(str(p.relative_to(RUNTIME)) for p in RUNTIME.rglob("*.py")
                   if "armor_train" in _imported(p, "armor_runtime"))
    assert users == [], users  # armor demo is armor-train's, found through the armor.commands entry points


#: docs/architecture.md, "Folder map: training/armor_train", the "may import" column: per folder or
#: top-level module, (the training modules, the runtime modules) it may import; a dotted name allows
#: that module only (``planning.perception``), a plain one the whole package; None: everything.
EVERYTHING_ABOVE = {"motions", "sim", "strategies", "dataset", "datagen", "stats", "coverage", "dataview", "admission",
                    "machine", "policy", "baselines"}
TRAINING_ALLOWED: dict[str, tuple[set[str] | None, set[str] | None]] = {
    "motions": (set(), {"core", "robot"}),
    "sim": ({"motions", "strategies"}, {"core", "robot", "sensors", "ingest"}),
    "strategies": (set(), set()),
    "dataset": ({"strategies"}, {"core", "robot"}),
    "datagen": ({"sim", "motions", "dataset", "strategies"}, {"core", "robot", "sensors"}),
    **dict.fromkeys(("stats", "coverage", "dataview", "admission", "ambiguity"),
                    ({"dataset", "sim", "motions", "strategies", "dataview", "admission", "ambiguity"},
                     {"core", "robot", "sensors", "planning.perception", "planning.ranker", "planning.costkernel",
                      "view"})),
    "machine": (set(), set()),
    "policy": ({"dataset", "strategies", "sim", "machine", "admission", "evaluation.metrics"},
               {"core", "robot", "sensors", "service.config"}),
    "baselines": (set(), {"robot"}),
    "evaluation": (EVERYTHING_ABOVE, {"core", "robot", "sensors", "planning", "service"}),
    "demo": ({"sim"}, None),
}
TRAINING_TOP = ("cli", "commands", "__init__")  # the armor-train command may import everything


def _modules_of(source: str, rel: Path) -> dict[str, set[str]]:
    """Dotted module names a training file imports, under each package: ``{"armor_train":
    {"sim.tof", ...}, "armor_runtime": {"core.errors", ...}}`` (relative imports resolved;
    annotation-only imports left out, as in :func:`_imports_of`)."""
    tree = ast.parse(source, str(rel))
    skip = {id(n) for block in ast.walk(tree) if isinstance(block, ast.If) and _is_type_checking(block.test)
            for stmt in block.body for n in ast.walk(stmt)}
    out: dict[str, set[str]] = {"armor_train": set(), "armor_runtime": set()}
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(rel.parent.parts)[: len(rel.parent.parts) - (node.level - 1)]
                mod = ".".join(["armor_train", *base, *([node.module] if node.module else [])])
            else:
                mod = node.module or ""
            names = [mod] if node.module else [f"{mod}.{a.name}" for a in node.names]
            if node.module in ("armor_train", "armor_runtime"):  # from armor_runtime import cli
                names = [f"{mod}.{a.name}" for a in node.names]
        else:
            continue
        for name in names:
            package, _, rest = name.partition(".")
            if package in out and rest:
                out[package].add(rest)
    return out


def _allowed(module: str, allowed: set[str] | None) -> bool:
    return allowed is None or any(module == a or module.startswith(a + ".") or
                                  ("." not in a and module.split(".")[0] == a) for a in allowed)


def _training_crossings(rel: Path, source: str) -> list[str]:
    stage = rel.parts[0] if len(rel.parts) > 1 else rel.stem
    if stage in TRAINING_TOP:
        return []
    assert stage in TRAINING_ALLOWED, f"{rel}: {stage!r} has no row in TRAINING_ALLOWED"
    mods = _modules_of(source, rel)
    own, runtime = TRAINING_ALLOWED[stage]
    out = [f"{rel} imports armor_train.{m}" for m in sorted(mods["armor_train"])
           if m.split(".")[0] not in (stage, "__version__") and not _allowed(m, own)]
    out += [f"{rel} imports armor_runtime.{m}" for m in sorted(mods["armor_runtime"])
            if m != "__version__" and not _allowed(m, runtime)]
    return out


def test_training_modules_import_only_what_their_row_allows():
    """The training folder map was documented but nothing checked it (issue #29)."""
    crossings = []
    for path in sorted(TRAINING.rglob("*.py")):
        crossings += _training_crossings(path.relative_to(TRAINING), path.read_text())
    assert not crossings, crossings


def test_the_training_rule_check_finds_a_crossing():
    source = ("from armor_runtime.service.loop import ControlLoop\nfrom ..datagen import run\n"
              "def f():\n    from armor_runtime.planning import tick\n"
              "from armor_runtime.service.config import PlannerConfig\nfrom ..evaluation.metrics import densify\n")
    assert _training_crossings(Path("policy/probe.py"), source) == [
        "policy/probe.py imports armor_train.datagen", "policy/probe.py imports armor_runtime.planning",
        "policy/probe.py imports armor_runtime.service.loop"]
    assert _training_crossings(Path("demo/probe.py"), source) == ["demo/probe.py imports armor_train.datagen",
                                                                 "demo/probe.py imports armor_train.evaluation.metrics"]


def test_the_training_rows_name_what_the_test_allows():
    """The table in docs/architecture.md and TRAINING_ALLOWED say the same (each allowed name appears
    in its row's last cell), so neither can change alone."""
    table = ARCH.split("## Folder map: `training/armor_train`", 1)[1].split("\n## ", 1)[0]
    cells = {}
    for first, last in re.findall(r"^\| ([^|]+) \|[^|]+\| ([^|]+) \|$", table, flags=re.M):
        for name in re.findall(r"`([^`]+)`", first):
            cells[name.rstrip("/").removesuffix(".py")] = last
    missing = []
    for stage, (own, runtime) in TRAINING_ALLOWED.items():
        cell = cells[stage]
        names = set() if own is EVERYTHING_ABOVE else (own or set())
        if own is EVERYTHING_ABOVE and "everything above" not in cell:
            missing.append(f"{stage}: everything above")
        if runtime is None and "the whole runtime" not in cell:
            missing.append(f"{stage}: the whole runtime")
        missing += [f"{stage}: {n}" for n in sorted(names | (runtime or set())) if f"`{n}`" not in cell]
    assert not missing, missing


def _rows() -> set[str]:
    """The names in the first column of every table row (a cell may name several: `a/`, `b.py`)."""
    firsts = re.findall(r"^\| ([^|]+) \|", ARCH, flags=re.M)
    return {name for cell in firsts for name in re.findall(r"`([^`]+)`", cell)}


@pytest.mark.parametrize("root", [RUNTIME, TRAINING], ids=["armor_runtime", "armor_train"])
def test_every_subpackage_and_module_has_a_row(root):
    rows = _rows()
    entries = [p for p in sorted(root.iterdir()) if not p.name.startswith(("_", "."))
               and (p.is_dir() and any(p.iterdir()) or p.suffix == ".py")]
    missing = [p.name for p in entries if (p.name + "/" if p.is_dir() else p.name) not in rows
               and not (p.is_dir() and any(r.startswith(p.name + "/") for r in rows))]
    assert not missing, f"docs/architecture.md has no row for {missing}"


def test_the_figure_shows_every_node_of_its_source():
    dot = (ROOT / "docs" / "images" / "architecture.dot").read_text()
    svg = (ROOT / "docs" / "images" / "architecture.svg").read_text()
    nodes = re.findall(r"^\s*(\w+)\s+\[label=", dot, flags=re.M)
    assert len(nodes) > 10
    missing = [n for n in nodes if f"<title>{n}</title>" not in svg]
    assert not missing, f"architecture.svg is older than architecture.dot (make docs-figures): {missing}"
    assert "images/architecture.svg" in ARCH


@pytest.mark.skipif(shutil.which("dot") is None, reason="graphviz not installed (.ci/apt-packages: graphviz)")
def test_make_docs_figures_renders_the_source(tmp_path):
    out = tmp_path / "a.svg"
    res = subprocess.run(["dot", "-Tsvg", str(ROOT / "docs" / "images" / "architecture.dot"), "-o", str(out)],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert "make docs-figures" in ARCH and "docs-figures:" in (ROOT / "Makefile").read_text()
    titles = set(re.findall(r"<title>(\w+)</title>", out.read_text()))
    assert titles == set(re.findall(r"<title>(\w+)</title>", (ROOT / "docs/images/architecture.svg").read_text()))

"""Two distributions: armor-runtime (host/, what the Jetson installs) carries no training code and
never imports it; armor-train (training/) depends on it and adds ``armor demo`` through the
entry-point group ``armor.commands``.

The wheels are built for real (pip, setuptools, from a copy of each folder so the checkout stays
clean) and read back; the plugin tests go through importlib.metadata with real dist-info folders.
"""

from __future__ import annotations

import ast
import email
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest
from conftest import ROOT

import armor_runtime
from armor_runtime import cli
from armor_runtime.commands import plugins

RUNTIME = ROOT / "host" / "armor_runtime"
SKIP = shutil.ignore_patterns("__pycache__", "*.pyc", "build", "*.egg-info")


def _build_wheel(folder: Path, tmp: Path) -> Path:
    src = tmp / folder.name
    shutil.copytree(folder, src, ignore=SKIP)
    out = tmp / "wheels"
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                          "--no-index", str(src), "-w", str(out)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    print(f"{folder.name} wheel built in {time.perf_counter() - t0:.1f} s")
    package = {"host": "armor_runtime", "training": "armor_train"}[folder.name]
    (wheel,) = out.glob(f"{package}-*.whl")
    return wheel


@pytest.fixture(scope="module")
def wheels(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wheels")
    return {name: _build_wheel(ROOT / name, tmp) for name in ("host", "training")}


def _dist_info(wheel: Path, name: str) -> str:
    with zipfile.ZipFile(wheel) as z:
        (path,) = [n for n in z.namelist() if n.endswith(f".dist-info/{name}")]
        return z.read(path).decode()


def _requires(wheel: Path) -> list[str]:
    return email.message_from_string(_dist_info(wheel, "METADATA")).get_all("Requires-Dist") or []


def test_the_runtime_wheel_holds_the_whole_runtime_with_its_data_and_no_training_code(wheels):
    with zipfile.ZipFile(wheels["host"]) as z:
        names = set(z.namelist())
    package = {n for n in names if not n.startswith("armor_runtime-")}
    tree = {p.relative_to(RUNTIME.parent).as_posix() for p in RUNTIME.rglob("*")
            if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc"}
    assert package == tree, (sorted(tree - package), sorted(package - tree))  # every module and data file
    for needed in ("armor_runtime/robots/gr1t2/gr1t2_upper.urdf", "armor_runtime/robots/gr1t2/gr1t2_spheres.toml",
                   "armor_runtime/robots/gr1t2/constellations/armor_tof40.toml",
                   "armor_runtime/models/armor_small.onnx"):
        assert needed in names
    assert not any(n.startswith("armor_train") for n in names)
    entry_points = _dist_info(wheels["host"], "entry_points.txt")
    assert "armor = armor_runtime.cli:main" in entry_points and "armor-train" not in entry_points
    core = sorted(r.split(">")[0].split(";")[0] for r in _requires(wheels["host"]) if "extra ==" not in r)
    assert core == ["cobs", "numpy", "pyserial", "tomli"]  # the Jetson's install: lean, no onnxruntime pin
    assert not any(r.startswith(("torch", "mujoco", "armor-train")) for r in _requires(wheels["host"]))


def test_the_train_wheel_holds_training_only_depends_on_this_runtime_and_registers_demo(wheels):
    with zipfile.ZipFile(wheels["training"]) as z:
        names = z.namelist()
    assert "armor_train/commands/demo.py" in names and "armor_train/models/armor_small_exo.onnx" in names
    # the v2 candidate and the checkpoint a user's 'train --init' warm-starts from
    assert {"armor_train/models/armor_small_v2.onnx", "armor_train/models/armor_small_v2.ckpt.pt"} <= set(names)
    assert not any(n.startswith("armor_runtime") for n in names)
    requires = _requires(wheels["training"])
    assert f"armor-runtime[cpu,record]=={armor_runtime.__version__}" in requires
    assert "torch==2.13.0" in requires  # the CPU build CI finds on local disk (README "Install")
    meta = email.message_from_string(_dist_info(wheels["training"], "METADATA"))
    assert meta["Version"] == armor_runtime.__version__
    entry_points = _dist_info(wheels["training"], "entry_points.txt")
    assert f"[{plugins.GROUP}]\ndemo = armor_train.commands.demo:register" in entry_points
    assert "armor-train = armor_train.cli:main" in entry_points


def training_imports(source: str) -> list[str]:
    """The ``armor_train`` modules a source imports: import statements, ``importlib.import_module``
    and ``__import__`` with a literal name (mentions in comments and docstrings do not count)."""
    found = []
    for node in ast.walk(ast.parse(source)):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names = [node.module or ""]
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            func = node.func
            called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if called in ("import_module", "__import__") and isinstance(node.args[0].value, str):
                names = [node.args[0].value]
        found += [n for n in names if n == "armor_train" or n.startswith("armor_train.")]
    return found


def test_the_import_check_sees_every_way_of_importing():
    source = ("import armor_train.demo\nfrom armor_train.sim import scene\nimport importlib\n"
              "importlib.import_module('armor_train.demo.loop')\n__import__('armor_train')\n"
              "'''armor_train.demo is mentioned'''  # import armor_train\nimport armor_trainer\n")
    assert training_imports(source) == ["armor_train.demo", "armor_train.sim", "armor_train.demo.loop",
                                        "armor_train"]


def test_no_runtime_module_imports_the_training_package():
    modules = sorted(RUNTIME.rglob("*.py"))
    assert len(modules) > 50
    offenders = {p.relative_to(ROOT).as_posix(): found for p in modules
                 if (found := training_imports(p.read_text(encoding="utf-8")))}
    assert offenders == {}


def test_armor_demo_without_armor_train_says_what_to_install(monkeypatch, capsys):
    monkeypatch.setattr(plugins, "entry_points", lambda group=plugins.GROUP: [])
    for argv in (["demo"], ["demo", "--out", "build/demo", "--goals", "1"], ["demo", "--help"]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert err == "armor: error: armor demo needs the workstation package: pip install armor-train\n"
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    assert "(needs armor-train)" in capsys.readouterr().out


def _install_metadata(site: Path, dist: str, version: str, entry_points: str) -> None:
    info = site / f"{dist.replace('-', '_')}-{version}.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: {version}\n")
    (info / "entry_points.txt").write_text(entry_points)


def test_armor_finds_demo_through_armor_trains_entry_point(wheels, tmp_path, monkeypatch):
    site = tmp_path / "site"
    with zipfile.ZipFile(wheels["training"]) as z:  # the metadata pip installs, code from this checkout
        z.extractall(site, [n for n in z.namelist() if ".dist-info/" in n])
    monkeypatch.syspath_prepend(str(site))
    parser = cli.build_parser(plugins=plugins.GROUP)
    demo = parser.parse_args(["demo", "--goals", "2"])
    from armor_train.commands import demo as demo_command

    assert demo.func is demo_command.cmd_demo and demo.goals == 2
    assert "demo" in _commands(parser) and "demo" not in _commands(cli.build_parser())  # armor-train's own parser


def _commands(parser) -> set[str]:
    return {name for a in parser._actions if a.dest == "command" for name in a.choices}


def test_a_plugin_that_fails_to_load_breaks_only_its_own_command(tmp_path, monkeypatch, capsys):
    _install_metadata(tmp_path, "broken-plugin", "1.0",
                      f"[{plugins.GROUP}]\nghost = armor_no_such_module.commands:register\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert cli.main(["ghost", "--out", "x"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "armor ghost could not be loaded from broken-plugin" in err
    assert "ModuleNotFoundError" in err and "pip install --force-reinstall broken-plugin" in err
    assert cli.main(["robot", "show"]) == 0  # the runtime's own commands are untouched


def test_make_setup_installs_both_packages_from_the_checkout_and_reinstalls_when_either_changes():
    text = (ROOT / "Makefile").read_text()
    stamp = next(line for line in text.splitlines() if line.startswith("$(STAMP):"))
    assert set(stamp.split(":", 1)[1].split()) == {"host/pyproject.toml", "training/pyproject.toml"}
    recipe = text.split("\n$(STAMP):")[1].split("\n\n")[0]
    assert "-e ./host -e './training[dev]'" in recipe  # named together: pip takes armor-runtime from host/
    install_runtime = text.split("\ninstall-runtime:")[1].split("\n\n")[0]
    assert "'./host[$(ARMOR_EXTRAS)]'" in install_runtime and "training" not in install_runtime
    assert all((ROOT / p).is_file() for p in ("host/pyproject.toml", "training/pyproject.toml"))

"""The package's layering (README, "Layout"): imports point only down, the library never
imports the study, modules stay short, and the API reference builds from the docstrings."""

import ast
import importlib
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "gridjax"

def readme_layers() -> list[list[str]]:
    """The layers of the README's picture ("Layout"), lowest first: each row's modules
    (its first 40 columns; a row continues on lines that begin with two spaces), names
    relative to ``gridjax`` (``gridjax`` is the package's ``__init__``)."""
    text = (ROOT / "README.md").read_text()
    picture = text[text.index("## Layout"):].split("```\n")[1]
    rows = []
    for line in picture.splitlines():
        if line.startswith("─"):
            continue
        names = [n.strip() for n in line[:40].split(",") if n.strip()]
        if line.startswith("  "):
            rows[-1] += names
        else:
            rows.append(names)
    return rows[::-1]


LAYERS = readme_layers()
"""Each module's layer: a module imports only modules of lower layers."""

MAX_LINES = 600


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {module_name(path): path for path in sorted(PACKAGE.rglob("*.py"))}


def imported(path: Path) -> set[str]:
    """The gridjax modules ``path`` imports, at its top or inside a function."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and (
                node.module or "").startswith("gridjax"):
            for alias in node.names:
                name = f"{node.module}.{alias.name}"
                found.add(name if name in MODULES else node.module)
        elif isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names if alias.name.startswith("gridjax")}
    return found - {module_name(path)}


def layer(module: str) -> int:
    short = "gridjax" if module == "gridjax" else module.removeprefix("gridjax.")
    return next(i for i, names in enumerate(LAYERS) if short in names)


def test_every_module_has_a_layer():
    placed = {name for names in LAYERS for name in names}
    short = {"gridjax" if m == "gridjax" else m.removeprefix("gridjax.") for m in MODULES}
    assert short == placed


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_point_down(module):
    upward = sorted(name for name in imported(MODULES[module]) if layer(name) >= layer(module))
    assert not upward, f"{module} imports {upward} of its own layer or above"


def test_the_library_never_imports_the_study():
    for module, path in MODULES.items():
        if module.startswith("gridjax.thesis") or module == "gridjax.cli":
            continue
        assert not any(name.startswith("gridjax.thesis") for name in imported(path)), module


def test_import_gridjax_loads_nothing_of_the_study():
    code = ("import sys, gridjax; "
            "print(sorted(m for m in sys.modules if m.startswith('gridjax.thesis')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120).stdout
    assert out.strip() == "[]"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_long_modules_say_why(module):
    path = MODULES[module]
    if len(path.read_text().splitlines()) > MAX_LINES:
        doc = ast.get_docstring(ast.parse(path.read_text())) or ""
        assert f"over {MAX_LINES} lines" in doc, f"{module}: over {MAX_LINES} lines, no reason"


def defined(tree: ast.Module) -> set[str]:
    """The names a module defines at its top (functions, classes, assigned names)."""
    names = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.Assign):
            names |= {t.id for t in node.targets if isinstance(t, ast.Name)}
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
    return names


@pytest.mark.parametrize("module", sorted(MODULES))
def test_public_names_are_listed(module):
    """Every name a module defines without a leading underscore is in its ``__all__``,
    and every name there is the module's."""
    names = defined(ast.parse(MODULES[module].read_text()))
    assert "__all__" in names, f"{module} has no __all__"
    listed = importlib.import_module(module).__all__
    public = {name for name in names if not name.startswith("_")}
    assert public <= set(listed), f"{module}: {sorted(public - set(listed))} not in __all__"
    for name in listed:
        if not hasattr(importlib.import_module(module), name):
            importlib.import_module(f"{module}.{name}")  # a submodule a package lists


def test_the_api_reference_builds_without_warnings(tmp_path):
    spec = importlib.util.spec_from_file_location("build_api", ROOT / "docs" / "build_api.py")
    build_api = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build_api)
    assert build_api.build(tmp_path) == []
    for module in MODULES:
        assert (tmp_path / (module.replace(".", "/") + ".html")).exists(), module

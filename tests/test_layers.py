"""The package layers, enforced from the import statements (module-level and inside functions).

Bottom to top:

- ``deftrack.core``: shared primitives; imports nothing of the project.
- ``deftrack.sources``, ``deftrack.tracker`` and ``robot``: each on ``deftrack.core`` only.
- ``deftrack.synthetic`` (the renderer and the recording writers): core, sources and tracker.
- ``calibration``: core, sources (its camera frames) and robot (capture).
- the application (``deftrack.config``, ``deftrack.guide``, ``deftrack.track``, ``deftrack.output``,
  ``deftrack.cli``, ``deftrack.bench``, ``deftrack.make_demo``): anything.

An import inside a function is allowed only for an optional hardware or viewer SDK, so that the tracker
and the dry run never need a device, and it says so in a comment on its line or the line before.

One exception, for start-up time (what a user of a command line waits for, as git and pip do): a CLI
module (one named ``cli``) may name each subcommand's handler module in one table of strings, a
module-level ``COMMAND_MODULES = {subcommand: "package.module", ...}``, and import only the chosen one with
``importlib.import_module(COMMAND_MODULES[...])``. Each module named there counts as an import of it by the
CLI module, at module level, and is checked against the layers like one; it must be a module of the
project. That table is the only place a module may be imported by name: any other call of
``importlib.import_module`` or ``__import__``, or a table anywhere but in a CLI module, is a violation.
"""

from __future__ import annotations

import ast
import shutil
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("deftrack", "robot", "calibration")

#: Layer name -> module prefixes it is made of (longest prefix wins).
LAYERS: dict[str, tuple[str, ...]] = {
    "core": ("deftrack.core",),
    "sources": ("deftrack.sources",),
    "tracker": ("deftrack.tracker",),
    "robot": ("robot",),
    "synthetic": ("deftrack.synthetic",),
    "calibration": ("calibration",),
    "app": ("deftrack",),
}
#: Layer name -> the layers it may import (besides itself).
ALLOWED: dict[str, set[str]] = {
    "core": set(),
    "sources": {"core"},
    "tracker": {"core"},
    "robot": {"core"},
    "synthetic": {"core", "sources", "tracker"},
    "calibration": {"core", "sources", "robot"},
    "app": {"core", "sources", "tracker", "robot", "synthetic", "calibration"},
}
#: Top-level modules that may be imported inside a function: hardware SDKs and optional viewers.
#: The one table of modules imported by name (see the module docstring), and the module name it may be in.
TABLE_NAME, TABLE_MODULE = "COMMAND_MODULES", "cli"
#: Calls that import a module by name.
IMPORT_CALLS = {"import_module", "__import__"}
LAZY_OK = {"pyrealsense2", "rtde_control", "rtde_receive", "rtde_io", "dashboard_client", "script_client", "rerun",
           "matplotlib"}


@dataclass(frozen=True)
class Violation:
    file: str
    line: int
    what: str

    def __str__(self) -> str:
        return f"{self.file}:{self.line}: {self.what}"


def layer_of(module: str) -> str | None:
    best: tuple[int, str] | None = None
    for name, prefixes in LAYERS.items():
        for prefix in prefixes:
            if module == prefix or module.startswith(prefix + "."):
                if best is None or len(prefix) > best[0]:
                    best = (len(prefix), name)
    return None if best is None else best[1]


def _module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(tree: ast.AST, module: str, is_package: bool):
    """(node, imported module, inside a function) for every import statement."""
    def visit(node: ast.AST, in_function: bool):
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
            if isinstance(child, ast.Import):
                for alias in child.names:
                    yield child, alias.name, in_function
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = module.split(".")
                    base = base if is_package else base[:-1]
                    base = base[: len(base) - (child.level - 1)]
                    target = ".".join(base + ([child.module] if child.module else []))
                else:
                    target = child.module or ""
                yield child, target, in_function
            yield from visit(child, inner)

    yield from visit(tree, False)


def _table_entries(tree: ast.Module) -> list[tuple[ast.AST, object]]:
    """(node, value) of every entry of a module-level ``COMMAND_MODULES`` table (a dict)."""
    entries: list[tuple[ast.AST, object]] = []
    for node in tree.body:
        target = node.targets[0] if isinstance(node, ast.Assign) and len(node.targets) == 1 else getattr(
            node, "target", None) if isinstance(node, ast.AnnAssign) else None
        if isinstance(target, ast.Name) and target.id == TABLE_NAME:
            if not isinstance(node.value, ast.Dict):
                entries.append((node, None))
                continue
            entries += [(v, v.value if isinstance(v, ast.Constant) else None) for v in node.value.values]
    return entries


def _by_name_imports(tree: ast.AST) -> list[tuple[ast.Call, bool]]:
    """(call, whether it imports ``COMMAND_MODULES[...]``) for every ``import_module`` / ``__import__`` call."""
    calls = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else ""
            if name in IMPORT_CALLS:
                arg = node.args[0] if len(node.args) == 1 and not node.keywords else None
                from_table = (name == "import_module" and isinstance(arg, ast.Subscript)
                              and isinstance(arg.value, ast.Name) and arg.value.id == TABLE_NAME)
                calls.append((node, from_table))
    return calls


def _is_project_module(root: Path, module: str) -> bool:
    path = root.joinpath(*module.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def check_layers(root: Path) -> list[Violation]:
    """Every import in ``root``'s packages that breaks the layers, or is a function-level import of
    something that is not an optional SDK, or such an import without a comment saying why."""
    violations: list[Violation] = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            rel = str(path.relative_to(root))
            module = _module_name(root, path)
            here = layer_of(module)
            source = path.read_text()
            lines = source.splitlines()
            tree = ast.parse(source)
            imports = list(_imports(tree, module, path.name == "__init__.py"))
            table = _table_entries(tree)
            if table and module.split(".")[-1] != TABLE_MODULE:
                violations.append(Violation(rel, table[0][0].lineno, f"a {TABLE_NAME} table outside a CLI module "
                                            f"(only a module named {TABLE_MODULE} may import by name)"))
            for node, name in table:
                if not isinstance(name, str) or name.split(".")[0] not in PACKAGES or not _is_project_module(
                        root, name):
                    violations.append(Violation(rel, node.lineno, f"{TABLE_NAME} entry {name!r} is not a module of "
                                                                  "the project"))
                else:
                    imports.append((node, name, False))
            for call, from_table in _by_name_imports(tree):
                if not (from_table and table and module.split(".")[-1] == TABLE_MODULE):
                    violations.append(Violation(rel, call.lineno, f"import by name (only of {TABLE_NAME}[...] in a "
                                                                  "CLI module)"))
            for node, target, in_function in imports:
                top = target.split(".")[0]
                if top in PACKAGES:
                    there = layer_of(target)
                    if there is not None and there != here and there not in ALLOWED[here]:
                        violations.append(Violation(rel, node.lineno, f"{here} layer imports {target} ({there} layer)"))
                if in_function:
                    if top not in LAZY_OK:
                        violations.append(Violation(
                            rel, node.lineno, f"import of {target} inside a function (only optional SDKs may be)"))
                    else:
                        said = "#" in lines[node.lineno - 1] or lines[node.lineno - 2].strip().startswith("#")
                        if not said:
                            violations.append(Violation(
                                rel, node.lineno, f"function-level import of {target} without a comment saying why"))
    return violations


def test_the_project_keeps_its_layers() -> None:
    violations = check_layers(ROOT)
    assert not violations, "imports that break the layers:\n" + "\n".join(map(str, violations))


def test_a_planted_wrong_import_is_named_with_file_and_line(tmp_path: Path) -> None:
    for package in PACKAGES:
        shutil.copytree(ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__", "data"))
    assert check_layers(tmp_path) == []
    # robot/ reaching up into the application, inside a function as the old late imports did.
    safety = tmp_path / "robot" / "safety.py"
    text = safety.read_text()
    safety.write_text(text + "\n\ndef _planted():\n    from deftrack.guide import run_guide\n    return run_guide\n")
    planted_line = len((text + "\n\ndef _planted():\n").splitlines()) + 1
    # core importing a higher layer at module level.
    errors = tmp_path / "deftrack" / "core" / "errors.py"
    errors.write_text("from deftrack.tracker.result import TrackResult\n" + errors.read_text())
    found = {str(v) for v in check_layers(tmp_path)}
    assert f"robot/safety.py:{planted_line}: robot layer imports deftrack.guide (app layer)" in found
    assert (f"robot/safety.py:{planted_line}: import of deftrack.guide inside a function (only optional SDKs may be)"
            in found)
    assert "deftrack/core/errors.py:1: core layer imports deftrack.tracker.result (tracker layer)" in found
    assert len(found) == 3


def test_layer_of_takes_the_longest_prefix() -> None:
    assert layer_of("deftrack.core.transforms") == "core"
    assert layer_of("deftrack.guide") == "app"
    assert layer_of("deftrack.synthetic.scene") == "synthetic"
    assert layer_of("robot.emulator.server") == "robot"
    assert layer_of("numpy") is None


def test_the_cli_table_is_checked_and_the_only_import_by_name(tmp_path: Path) -> None:
    for package in PACKAGES:
        shutil.copytree(ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__", "data"))
    cli = tmp_path / "calibration" / "cli.py"
    text = cli.read_text()
    lines = text.splitlines()
    # The table's entries count as imports by calibration.cli: one naming the application breaks the layers,
    # one naming no module is caught here rather than when that subcommand first runs.
    solve_line = next(k for k, line in enumerate(lines, 1) if '"solve": "calibration.commands.solve"' in line)
    check_line = next(k for k, line in enumerate(lines, 1) if '"check": "calibration.commands.check"' in line)
    text = text.replace('"solve": "calibration.commands.solve"', '"solve": "deftrack.guide"')
    text = text.replace('"check": "calibration.commands.check"', '"check": "calibration.commands.chekc"')
    # An import by name other than from the table, in the CLI module itself.
    text += '\n\ndef _planted():\n    return importlib.import_module("calibration.hover")\n'
    cli.write_text(text)
    planted_cli_line = len(text.splitlines())
    # A table and an import by name in a module that is no CLI.
    safety = tmp_path / "robot" / "safety.py"
    body = safety.read_text()
    body += ('\n\nCOMMAND_MODULES = {"x": "robot.config"}\n\n\n'
             'def _planted():\n    return __import__("deftrack.guide")\n')
    safety.write_text(body)
    n = len(body.splitlines())
    found = {str(v) for v in check_layers(tmp_path)}
    assert f"calibration/cli.py:{solve_line}: calibration layer imports deftrack.guide (app layer)" in found
    assert (f"calibration/cli.py:{check_line}: COMMAND_MODULES entry 'calibration.commands.chekc' is not a module "
            "of the project") in found
    assert (f"calibration/cli.py:{planted_cli_line}: import by name (only of COMMAND_MODULES[...] in a CLI module)"
            in found)
    assert (f"robot/safety.py:{n - 4}: a COMMAND_MODULES table outside a CLI module (only a module named cli may "
            "import by name)") in found
    assert f"robot/safety.py:{n}: import by name (only of COMMAND_MODULES[...] in a CLI module)" in found
    assert len(found) == 5, found

"""The package's layering, read from the source with ``ast`` (every import, including those inside functions).

* No module of ``facemap_core`` has an ``import bpy`` or ``from bpy ...``: Blender is reached only through
  ``blender_addon`` (``cli/blender.py`` imports ``blender_addon.commands`` inside its handlers).
* ``facemap_core.io`` and ``facemap_core.model`` never import the later stages (fit, annotate, targets, evaluate,
  synth, cli), and ``io`` never imports ``model``.
* Nothing outside ``facemap_core.cli`` imports ``facemap_core.cli``.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "facemap_core"
LATER_STAGES = ("fit", "annotate", "targets", "evaluate", "synth", "cli")


@dataclass(frozen=True)
class Import:
    module: str  # the importing module, dotted
    target: str  # the imported module, dotted and absolute
    line: int

    def __str__(self) -> str:
        return f"{self.module}:{self.line} imports {self.target}"


def _module_name(path: Path) -> tuple[str, list[str]]:
    """(dotted module name, its package's parts) of a file under the repository root."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
        return ".".join(parts), parts
    return ".".join(parts), parts[:-1]


def imports_of(path: Path) -> list[Import]:
    """Every import in a file, relative ones resolved; ``from X import name`` also yields ``X.name``
    (which may be a submodule), and ``importlib.import_module("...")`` / ``__import__("...")`` calls
    with a literal name count too."""
    module, package = _module_name(path)
    out: list[Import] = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [Import(module, a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                if node.level - 1 > len(package):
                    raise AssertionError(f"{module}:{node.lineno}: relative import beyond the top package")
                base = package[: len(package) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            out.append(Import(module, target, node.lineno))
            out += [Import(module, f"{target}.{a.name}", node.lineno) for a in node.names if a.name != "*"]
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
            if name in ("import_module", "__import__"):
                out.append(Import(module, node.args[0].value, node.lineno))
    return out


def _is(target: str, module: str) -> bool:
    return target == module or target.startswith(module + ".")


@pytest.fixture(scope="module")
def all_imports() -> list[Import]:
    files = sorted(PACKAGE.rglob("*.py"))
    assert len(files) > 40, files  # the scan really reads the package
    return [imp for f in files for imp in imports_of(f)]


def test_the_scanner_sees_relative_and_function_level_imports(tmp_path: Path):
    """The rules below would pass vacuously if the scan missed imports: check it on this very package."""
    found = {(i.module, i.target) for i in imports_of(PACKAGE / "cli" / "blender.py")}
    assert ("facemap_core.cli.blender", "facemap_core.errors") in found  # `from ..errors import ...`
    assert ("facemap_core.cli.blender", "blender_addon") in found  # inside a function
    tracking = {i.target for i in imports_of(PACKAGE / "fit" / "tracking.py")}
    assert "facemap_core.io.video" in tracking and "facemap_core.model.appearance" in tracking


def test_facemap_core_never_imports_bpy(all_imports: list[Import]):
    bad = [str(i) for i in all_imports if _is(i.target, "bpy")]
    assert not bad, "facemap_core must reach Blender only through blender_addon:\n" + "\n".join(bad)


@pytest.mark.parametrize("stage", ["io", "model"])
def test_early_stages_never_import_later_ones(all_imports: list[Import], stage: str):
    later = LATER_STAGES + (("model",) if stage == "io" else ())
    bad = [str(i) for i in all_imports if _is(i.module, f"facemap_core.{stage}")
           and any(_is(i.target, f"facemap_core.{s}") for s in later)]
    assert not bad, f"facemap_core.{stage} imports a later stage:\n" + "\n".join(bad)


def test_only_the_cli_imports_the_cli(all_imports: list[Import]):
    bad = [str(i) for i in all_imports if _is(i.target, "facemap_core.cli") and not _is(i.module, "facemap_core.cli")]
    assert not bad, "\n".join(bad)

"""Build FaceMap's Blender extension zip into dist/ and check it.

    python scripts/build_addon.py            # -> dist/facemap-<version>.zip, validated, smoke-tested if bpy imports
    python scripts/build_addon.py --no-smoke # skip importing the built zip with bpy

The zip holds the add-on (``blender_addon/*.py`` and ``blender_manifest.toml``
at its root) and a copy of facemap_core's numpy-only modules as
``_vendor/facemap_core``. No numpy or other wheels are bundled: the add-on uses
Blender's own numpy. ``blender --command extension validate`` is not available
here, so this script validates the manifest itself (tomllib, the rules of
Blender's extension manifest schema 1.0.0), checks that every shipped module
imports only the stdlib, numpy, bpy and each other, checks the zip's contents,
and (with bpy) installs the zip into a temporary folder, imports it under
another package name, and registers/unregisters it.

Install in Blender: Edit > Preferences > Get Extensions > Install from Disk...,
or ``blender --command extension install-file -r user_default dist/facemap-<version>.zip``.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import re
import sys
import tempfile
import tomllib
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ADDON = ROOT / "blender_addon"
CORE = ROOT / "facemap_core"

#: facemap_core modules the add-on needs (paths inside the package); they must import only numpy and the stdlib.
VENDORED = ("__init__", "actions", "errors", "progress", "io/__init__", "io/files", "io/trajectories",
            "io/livelinkface", "targets/arkit",
            "targets/__init__", "targets/mapping", "targets/table", "targets/weights", "targets/gaps",
            "targets/automap", "targets/presets", "targets/head", "targets/head_relief", "targets/head_targets")
ADDON_THIRD_PARTY = {"bpy", "bpy_extras", "numpy", "mathutils", "facemap_core"}
CORE_THIRD_PARTY = {"numpy"}
_TIMESTAMP = (1980, 1, 1, 0, 0, 0)  # fixed: the zip is reproducible


class BuildError(Exception):
    pass


# --------------------------------------------------------------------------- manifest


def _semver(v: object) -> tuple[int, int, int] | None:
    if not isinstance(v, str):
        return None
    m = re.fullmatch(r"(\d+)\.(\d+)\.(\d+)(?:[-+][0-9A-Za-z.-]+)?", v)
    return (int(m[1]), int(m[2]), int(m[3])) if m else None


def validate_manifest(data: dict, where: str = "blender_manifest.toml") -> list[str]:
    """Problems with an extension manifest (empty when valid)."""
    errs: list[str] = []

    def need_str(key: str) -> str | None:
        v = data.get(key)
        if not isinstance(v, str) or not v.strip():
            errs.append(f"{where}: '{key}' is required and must be a non-empty string")
            return None
        return v

    if data.get("schema_version") != "1.0.0":
        errs.append(f"{where}: schema_version must be \"1.0.0\", not {data.get('schema_version')!r}")
    ext_id = need_str("id")
    if ext_id is not None and (not ext_id.isidentifier() or ext_id.startswith("_") or ext_id.endswith("_")
                               or "__" in ext_id):
        errs.append(f"{where}: id {ext_id!r} must be a Python identifier without leading/trailing/double underscores")
    if _semver(need_str("version")) is None and "version" in data:
        errs.append(f"{where}: version {data['version']!r} is not semantic (x.y.z)")
    need_str("name")
    tagline = need_str("tagline")
    if tagline is not None:
        if len(tagline) > 64:
            errs.append(f"{where}: tagline is {len(tagline)} characters; the limit is 64")
        if tagline[-1] in ".!?,;:":
            errs.append(f"{where}: tagline must not end with punctuation")
    need_str("maintainer")
    if data.get("type") not in ("add-on", "theme"):
        errs.append(f"{where}: type must be \"add-on\" or \"theme\", not {data.get('type')!r}")
    vmin = _semver(need_str("blender_version_min"))
    if vmin is None:
        errs.append(f"{where}: blender_version_min must be x.y.z")
    elif vmin < (4, 2, 0):
        errs.append(f"{where}: blender_version_min must be at least 4.2.0 (extensions start there)")
    if "blender_version_max" in data:
        vmax = _semver(data["blender_version_max"])
        if vmax is None or (vmin is not None and vmax <= vmin):
            errs.append(f"{where}: blender_version_max must be x.y.z above blender_version_min")
    lic = data.get("license")
    if not isinstance(lic, list) or not lic or not all(isinstance(x, str) and x.startswith("SPDX:") for x in lic):
        errs.append(f"{where}: license must be a non-empty list of \"SPDX:<id>\" strings")
    for key in ("tags", "platforms", "copyright", "wheels"):
        if key in data and (not isinstance(data[key], list) or not all(isinstance(x, str) for x in data[key])):
            errs.append(f"{where}: {key} must be a list of strings")
    for whl in data.get("wheels", []) or []:
        if not (ADDON / whl).is_file():
            errs.append(f"{where}: wheel {whl} does not exist")
    perms = data.get("permissions", {})
    if not isinstance(perms, dict):
        errs.append(f"{where}: [permissions] must be a table")
    else:
        for k, v in perms.items():
            if k not in ("files", "network", "clipboard", "camera", "microphone"):
                errs.append(f"{where}: unknown permission {k!r}")
            if not isinstance(v, str) or not v or v.endswith(".") or len(v) > 64:
                errs.append(f"{where}: permission {k!r} needs a short reason (<= 64 chars, no final period)")
    known = {"schema_version", "id", "version", "name", "tagline", "maintainer", "type", "website", "tags",
             "blender_version_min", "blender_version_max", "license", "copyright", "platforms", "wheels",
             "permissions", "build"}
    for k in sorted(set(data) - known):
        errs.append(f"{where}: unknown field {k!r}")
    return errs


# --------------------------------------------------------------------------- import checks


def imports_of(path: Path) -> list[tuple[str, int, int]]:
    """(module, level, line) for every import in a file."""
    tree = ast.parse(path.read_text(), str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, 0, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            out.append((node.module or "", node.level, node.lineno))
    return out


def check_imports(path: Path, allowed: set[str]) -> list[str]:
    errs = []
    for mod, level, line in imports_of(path):
        if level > 0:
            continue
        top = mod.split(".")[0]
        if top in sys.stdlib_module_names or top == "__future__" or top in allowed:
            continue
        errs.append(f"{path.relative_to(ROOT)}:{line}: imports {mod!r}, which Blender's Python does not have")
    return errs


def check_vendored_relative(path: Path) -> list[str]:
    """Relative imports of a vendored module that resolve to a module outside VENDORED."""
    errs = []
    package = path.relative_to(CORE).parent.parts
    for mod, level, line in imports_of(path):
        if level == 0:
            continue
        base = package[: len(package) - (level - 1)] if level > 1 else package
        target = "/".join([*base, *mod.split(".")]) if mod else "/".join(base)
        if target not in VENDORED and f"{target}/__init__" not in VENDORED:
            errs.append(f"{path.relative_to(ROOT)}:{line}: imports {'.' * level}{mod}, which is not vendored")
    return errs


# --------------------------------------------------------------------------- build


def collect() -> dict[str, Path]:
    """arcname -> source file."""
    files: dict[str, Path] = {"blender_manifest.toml": ADDON / "blender_manifest.toml"}
    for p in sorted(ADDON.glob("*.py")):
        files[p.name] = p
    files["_vendor/__init__.py"] = Path(__file__)  # replaced by a stub below
    for name in VENDORED:
        files[f"_vendor/facemap_core/{name}.py"] = CORE / f"{name}.py"
    return files


def build(out_dir: Path) -> Path:
    manifest = tomllib.loads((ADDON / "blender_manifest.toml").read_text())
    errs = validate_manifest(manifest)
    pyver = re.search(r'^version\s*=\s*"([^"]+)"', (ROOT / "pyproject.toml").read_text(), re.M)
    if pyver and pyver[1] != manifest.get("version"):
        errs.append(f"blender_manifest.toml: version {manifest.get('version')} differs from pyproject's {pyver[1]}")
    for p in sorted(ADDON.glob("*.py")):
        errs += check_imports(p, ADDON_THIRD_PARTY)
    for name in VENDORED:
        p = CORE / f"{name}.py"
        if not p.is_file():
            errs.append(f"facemap_core/{name}.py is missing")
            continue
        errs += check_imports(p, CORE_THIRD_PARTY) + check_vendored_relative(p)
    if errs:
        raise BuildError("\n".join(errs))
    out_dir.mkdir(parents=True, exist_ok=True)
    zpath = out_dir / f"{manifest['id']}-{manifest['version']}.zip"
    tmp = zpath.with_suffix(".zip.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for arc, src in collect().items():
            info = zipfile.ZipInfo(arc, _TIMESTAMP)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            data = (b'"""Third-party-free copies of FaceMap modules (built by scripts/build_addon.py)."""\n'
                    if arc == "_vendor/__init__.py" else src.read_bytes())
            z.writestr(info, data)
    tmp.replace(zpath)
    return zpath


def check_zip(zpath: Path) -> list[str]:
    """Problems with a built zip (empty when fine)."""
    errs = []
    with zipfile.ZipFile(zpath) as z:
        names = z.namelist()
        if "blender_manifest.toml" not in names:
            errs.append("blender_manifest.toml is not at the zip's root")
        else:
            errs += validate_manifest(tomllib.loads(z.read("blender_manifest.toml").decode()), f"{zpath.name}!manifest")
        for need in ["__init__.py", "bake.py", "headless.py", "takes.py", "scene.py", "render.py", "export.py",
                     "commands.py", "operators.py", "panel.py", "properties.py", "_core.py",
                     *(f"_vendor/facemap_core/{n}.py" for n in VENDORED)]:
            if need not in names:
                errs.append(f"{need} is missing from the zip")
        for n in names:
            if n.endswith((".pyc", ".so", ".pyd", ".dll")) or "__pycache__" in n or n.startswith("numpy"):
                errs.append(f"{n} should not be in the zip")
            if n.startswith("/") or ".." in n.split("/"):
                errs.append(f"unsafe path {n} in the zip")
        if z.testzip() is not None:
            errs.append("the zip is corrupt")
    return errs


def smoke(zpath: Path) -> str:
    """Unzip into a temp folder, import it as another package, register and unregister it with bpy."""
    import bpy

    with tempfile.TemporaryDirectory() as d:
        pkg = Path(d) / "facemap_ext_smoke"
        with zipfile.ZipFile(zpath) as z:
            z.extractall(pkg)
        sys.path.insert(0, d)
        try:
            bpy.ops.wm.read_factory_settings(use_empty=True)
            mod = importlib.import_module("facemap_ext_smoke")
            core = importlib.import_module("facemap_ext_smoke._core")
            if not core.mapping.__name__.startswith("facemap_ext_smoke._vendor."):
                raise BuildError(f"the built add-on used {core.mapping.__name__}, not its vendored copy")
            mod.register()
            try:
                if not hasattr(bpy.types.Object, "facemap") or not hasattr(bpy.ops.facemap, "bake"):
                    raise BuildError("register() did not add the FaceMap properties and operators")
                headless = importlib.import_module("facemap_ext_smoke.headless")
                obj = headless.make_default_head("SmokeHead")
                n_keys = len(obj.data.shape_keys.key_blocks) - 1
            finally:
                mod.unregister()
        finally:
            sys.path.remove(d)
            for name in [m for m in sys.modules if m.split(".")[0] == "facemap_ext_smoke"]:
                del sys.modules[name]
    return f"imported from the zip with bpy {bpy.app.version_string}, registered, built a head with {n_keys} keys"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--out-dir", default=str(ROOT / "dist"))
    ap.add_argument("--no-smoke", action="store_true", help="do not import the built zip with bpy")
    args = ap.parse_args(argv)
    try:
        zpath = build(Path(args.out_dir))
        errs = check_zip(zpath)
        if errs:
            raise BuildError("\n".join(errs))
        with zipfile.ZipFile(zpath) as z:
            n = len(z.namelist())
        print(f"built {zpath} ({zpath.stat().st_size / 1024:.0f} KiB, {n} files; manifest valid; "
              f"vendored facemap_core: {', '.join(VENDORED[1:])})")
        if not args.no_smoke:
            try:
                import bpy  # noqa: F401
            except ModuleNotFoundError:
                print("smoke test skipped: no bpy module")
            else:
                print("smoke test: " + smoke(zpath))
    except BuildError as e:
        print(f"build_addon: error:\n{e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

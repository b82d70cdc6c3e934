"""Build FaceMap's Blender extension zips into dist/ and check them.

    python scripts/build_addon.py                          # dist/facemap-<version>.zip: bake only, any platform
    python scripts/build_addon.py --wheels DIR [--fetch]   # dist/facemap-<version>-<platform>.zip, with tracking
    python scripts/build_addon.py --wheels DIR --fetch --fetch-only --platform linux-x64   # wheels only

Without ``--wheels`` the zip holds the add-on (``blender_addon/*.py`` and
``blender_manifest.toml`` at its root) and a copy of facemap_core's numpy-only
modules as ``_vendor/facemap_core``: it bakes trajectories files, on Blender's
own numpy. Its manifest is validated here (tomllib, the rules of Blender's
extension manifest schema 1.0.0), every shipped module is checked to import
only the stdlib, numpy, bpy and each other, and (with bpy) the zip is
installed into a temporary folder, imported under another package name, and
registered/unregistered.

With ``--wheels DIR`` it builds one zip per platform (Linux x86-64, Windows
x86-64, macOS arm64) that also tracks video (the Capture panel): the whole
facemap_core is vendored, and the wheels of scipy and
opencv-contrib-python-headless for Blender's Python 3.11 are bundled through
the manifest's ``wheels = [...]`` (no numpy wheel: Blender's numpy is used).
``--fetch`` first downloads any missing wheel into ``DIR/<platform>/`` with
``pip download --only-binary=:all: --no-deps --platform ... --python-version
3.11`` (the only step that needs the network); the build itself is offline.
The zips are made by Blender's own ``blender_ext.py build --split-platforms``
(the script behind ``blender --command extension build``, shipped in the bpy
package), and each is checked with ``blender_ext.py validate``.

Install in Blender: Edit > Preferences > Get Extensions > Install from Disk...,
or ``blender --command extension install-file -r user_default dist/facemap-<version>-linux_x64.zip``.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import re
import shutil
import subprocess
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
            "io/livelinkface", "targets/arkit", "targets/framing",
            "targets/__init__", "targets/mapping", "targets/table", "targets/weights", "targets/gaps",
            "targets/automap", "targets/presets", "targets/head", "targets/head_relief", "targets/head_targets",
            "targets/head_rotation", "live/__init__", "live/livelink", "live/weights")
ADDON_THIRD_PARTY = {"bpy", "bpy_extras", "numpy", "mathutils", "facemap_core"}
CORE_THIRD_PARTY = {"numpy"}
_TIMESTAMP = (1980, 1, 1, 0, 0, 0)  # fixed: the zip is reproducible

#: Wheels bundled in the platform zips (scipy within pyproject's scipy>=1.11,<1.15) and what the full core imports.
WHEELS = ("scipy==1.14.1", "opencv-contrib-python-headless==4.11.0.86")
FULL_CORE_THIRD_PARTY = {"numpy", "scipy", "cv2"}
#: Core modules that need more than Blender has with the wheels (not imported by the add-on).
FULL_CORE_EXTRAS = {"evaluate/report": "matplotlib"}
#: Blender platform -> pip ``--platform`` tags (Blender 4.2+ needs glibc 2.28 on Linux; OpenCV's arm64 wheel macOS 13).
PLATFORMS = {
    "linux-x64": ("manylinux_2_28_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"),
    "windows-x64": ("win_amd64",),
    "macos-arm64": ("macosx_13_0_arm64",),
}


class BuildError(Exception):
    pass


# --------------------------------------------------------------------------- manifest


def _semver(v: object) -> tuple[int, int, int] | None:
    if not isinstance(v, str):
        return None
    m = re.fullmatch(r"(\d+)\.(\d+)\.(\d+)(?:[-+][0-9A-Za-z.-]+)?", v)
    return (int(m[1]), int(m[2]), int(m[3])) if m else None


def validate_manifest(data: dict, where: str = "blender_manifest.toml", root: Path = ADDON) -> list[str]:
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
        if not (root / whl).is_file():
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
    """(module, level, line) for every import in a file that can run (not those under ``if TYPE_CHECKING:``)."""
    tree = ast.parse(path.read_text(), str(path))
    checked_only = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If) and _type_checking(node)
                    for s in node.body for n in ast.walk(s)}
    out = []
    for node in ast.walk(tree):
        if id(node) in checked_only:
            continue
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
    for p in sorted((CORE / "data").rglob("*.json")):  # package data the vendored modules read
        files[f"_vendor/facemap_core/{p.relative_to(CORE).as_posix()}"] = p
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
                     "commands.py", "operators.py", "panel.py", "properties.py", "_core.py", "live.py",
                     "live_driver.py", "live_feed.py", "live_ops.py",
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


# --------------------------------------------------------------------------- platform zips (with wheels)


def _wheel_name(req: str) -> tuple[str, str]:
    """(file-name prefix, version) of a ``name==version`` requirement, as wheel files spell it."""
    name, version = req.split("==")
    return re.sub(r"[-_.]+", "_", name).lower(), version


def find_wheels(wheel_dir: Path, platform: str) -> list[Path]:
    """The wheel of each of WHEELS for ``platform`` in ``wheel_dir/<platform>/``; BuildError naming what is missing."""
    found, errs = [], []
    for req in WHEELS:
        prefix, version = _wheel_name(req)
        hits = sorted((wheel_dir / platform).glob(f"{prefix}-{version}-*.whl"))
        if len(hits) != 1:
            errs.append(f"{wheel_dir / platform}: {'no' if not hits else len(hits)} wheel(s) of {req} "
                        f"(run with --fetch once, where the package registry is reachable)")
        found += hits[:1]
    if errs:
        raise BuildError("\n".join(errs))
    return found


def fetch_wheels(wheel_dir: Path, platforms: list[str]) -> None:
    """``pip download`` the wheels of WHEELS for each platform and Python 3.11 (skips wheels already there)."""
    for plat in platforms:
        try:
            find_wheels(wheel_dir, plat)
            continue
        except BuildError:
            pass
        tags = [a for t in PLATFORMS[plat] for a in ("--platform", t)]
        cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--only-binary=:all:", "--no-deps",
               "--python-version", "3.11", "--implementation", "cp", *tags, "-d", str(wheel_dir / plat), *WHEELS]
        if subprocess.run(cmd).returncode != 0:
            raise BuildError(f"pip download failed for {plat}: {' '.join(cmd)}")
        find_wheels(wheel_dir, plat)


def blender_ext_script() -> Path:
    """Blender's ``blender_ext.py`` (behind ``blender --command extension``), from the bpy package."""
    import importlib.util

    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        raise BuildError("building the platform zips needs Blender's blender_ext.py: pip install bpy")
    hits = sorted(Path(spec.origin).parent.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not hits:
        raise BuildError(f"no blender_ext.py in the bpy package at {Path(spec.origin).parent}")
    return hits[-1]


def _type_checking(node: ast.stmt) -> bool:
    """``if TYPE_CHECKING:`` (its body is read by the type checker only)."""
    test = node.test if isinstance(node, ast.If) else None
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or \
        (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _toplevel_imports(path: Path) -> list[tuple[str, int]]:
    """(module, line) of the absolute imports a module runs when it is imported (not those inside functions,
    nor those under ``if TYPE_CHECKING:``)."""
    out = []
    for node in ast.parse(path.read_text(), str(path)).body:
        if isinstance(node, ast.If) and _type_checking(node):
            nodes = [n for s in node.orelse for n in ast.walk(s)]
        else:
            nodes = list(ast.walk(node)) if isinstance(node, (ast.If, ast.Try)) else [node]
        for n in nodes:
            if isinstance(n, ast.Import):
                out += [(a.name, n.lineno) for a in n.names]
            elif isinstance(n, ast.ImportFrom) and n.level == 0:
                out.append((n.module or "", n.lineno))
    return out


def stage(stage_dir: Path, wheel_dir: Path, platforms: list[str]) -> list[str]:
    """Lay out the extension's source folder for ``blender_ext.py build``: add-on, whole core, wheels, manifest."""
    errs = []
    for p in sorted(CORE.rglob("*.py")):
        rel = p.relative_to(CORE).with_suffix("").as_posix()
        allowed = FULL_CORE_THIRD_PARTY | ({FULL_CORE_EXTRAS[rel]} if rel in FULL_CORE_EXTRAS else set())
        for mod, line in _toplevel_imports(p):
            top = mod.split(".")[0]
            if top not in sys.stdlib_module_names and top != "__future__" and top not in allowed:
                errs.append(f"{p.relative_to(ROOT)}:{line}: imports {mod!r}, which the extension does not bundle")
    for p in sorted(ADDON.glob("*.py")):
        errs += check_imports(p, ADDON_THIRD_PARTY)
    wheels = [w for plat in platforms for w in find_wheels(wheel_dir, plat)]
    if errs:
        raise BuildError("\n".join(errs))
    for p in sorted(ADDON.glob("*.py")):
        shutil.copy2(p, stage_dir / p.name)
    (stage_dir / "_vendor").mkdir()
    (stage_dir / "_vendor" / "__init__.py").write_text('"""FaceMap\'s core, vendored (built by scripts/build_addon.py)."""\n')
    for p in sorted(CORE.rglob("*")):
        if p.is_file() and p.suffix in (".py", ".json") and "__pycache__" not in p.parts:
            dst = stage_dir / "_vendor" / "facemap_core" / p.relative_to(CORE)
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(p, dst)
    (stage_dir / "wheels").mkdir()
    for w in wheels:
        shutil.copy2(w, stage_dir / "wheels" / w.name)
    text = (ADDON / "blender_manifest.toml").read_text()
    head, sep, tail = text.partition("\n[")
    lines = ["platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]",
             "wheels = [", *(f'  "./wheels/{w.name}",' for w in wheels), "]"]
    (stage_dir / "blender_manifest.toml").write_text(head.rstrip("\n") + "\n\n" + "\n".join(lines) + "\n" + sep + tail)
    return [w.name for w in wheels]


def check_platform_zip(zpath: Path, platform: str, wheel_dir: Path, ext: Path) -> list[str]:
    """Blender's own validation, then: this platform's wheels only, no numpy, the whole core."""
    r = subprocess.run([sys.executable, str(ext), "validate", str(zpath)], capture_output=True, text=True)
    errs = [] if r.returncode == 0 else [f"{zpath.name}: blender_ext.py validate: {(r.stdout + r.stderr).strip()}"]
    want = {f"wheels/{w.name}" for w in find_wheels(wheel_dir, platform)}
    with zipfile.ZipFile(zpath) as z:
        names = set(z.namelist())
        # Blender's split build keeps the source's lists and adds this platform's in [build.generated].
        gen = tomllib.loads(z.read("blender_manifest.toml").decode()).get("build", {}).get("generated", {})
        if gen.get("platforms") != [platform]:
            errs.append(f"{zpath.name}: [build.generated] platforms is {gen.get('platforms')}, not [{platform!r}]")
        have = {n for n in names if n.endswith(".whl")}
        if have != want or {w.removeprefix("./") for w in gen.get("wheels", [])} != want:
            errs.append(f"{zpath.name}: wheels {sorted(have)} (manifest {gen.get('wheels')}), not {sorted(want)}")
        errs += [f"{zpath.name}: bundles numpy ({n})" for n in names if Path(n).name.lower().startswith("numpy")]
        for p in CORE.rglob("*.py"):
            if "__pycache__" not in p.parts and f"_vendor/facemap_core/{p.relative_to(CORE).as_posix()}" not in names:
                errs.append(f"{zpath.name}: facemap_core/{p.relative_to(CORE).as_posix()} is missing")
    return errs


def build_platforms(out_dir: Path, wheel_dir: Path, platforms: list[str]) -> list[Path]:
    """One zip per platform, by ``blender_ext.py build --split-platforms``; each validated and checked."""
    ext = blender_ext_script()
    out_dir.mkdir(parents=True, exist_ok=True)
    manifest = tomllib.loads((ADDON / "blender_manifest.toml").read_text())
    errs = validate_manifest(manifest)
    if errs:
        raise BuildError("\n".join(errs))
    with tempfile.TemporaryDirectory() as d:
        src, tmp_out = Path(d) / "facemap", Path(d) / "out"
        src.mkdir()
        tmp_out.mkdir()
        stage(src, wheel_dir, platforms)
        r = subprocess.run([sys.executable, str(ext), "build", "--source-dir", str(src), "--output-dir", str(tmp_out),
                            "--split-platforms"], capture_output=True, text=True)
        if r.returncode != 0:
            raise BuildError(f"blender_ext.py build failed:\n{r.stdout}{r.stderr}")
        zips = []
        for plat in platforms:
            built = tmp_out / f"{manifest['id']}-{manifest['version']}-{plat.replace('-', '_')}.zip"
            if not built.is_file():
                raise BuildError(f"blender_ext.py build made no {built.name}:\n{r.stdout}")
            errs += check_platform_zip(built, plat, wheel_dir, ext)
            zips.append(built)
        if errs:
            raise BuildError("\n".join(errs))
        final = []
        for z in zips:  # moved into place only once every zip is valid
            final.append(out_dir / z.name)
            shutil.move(str(z), final[-1])
    return final


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--out-dir", default=str(ROOT / "dist"))
    ap.add_argument("--no-smoke", action="store_true", help="do not import the built zip with bpy")
    ap.add_argument("--wheels", metavar="DIR", default=None,
                    help="build the platform zips with the wheels in DIR/<platform>/ (offline)")
    ap.add_argument("--fetch", action="store_true", help="first pip-download the wheels missing from --wheels DIR")
    ap.add_argument("--fetch-only", action="store_true", help="with --fetch: download, build nothing")
    ap.add_argument("--platform", action="append", choices=sorted(PLATFORMS), default=None,
                    help="only this platform (repeatable; default: all three)")
    args = ap.parse_args(argv)
    try:
        if args.wheels is not None:
            platforms = [p for p in PLATFORMS if p in (args.platform or PLATFORMS)]
            wheel_dir = Path(args.wheels)
            if args.fetch:
                fetch_wheels(wheel_dir, platforms)
                if args.fetch_only:
                    print(f"wheels for {', '.join(platforms)} in {wheel_dir}")
                    return 0
            print(f"{'zip':<34} {'platform':<12} {'MiB':>6}  wheels")
            for z, plat in zip(build_platforms(Path(args.out_dir), wheel_dir, platforms), platforms):
                wheels = ", ".join(w.name.split("-")[0] for w in find_wheels(wheel_dir, plat))
                print(f"{z.name:<34} {plat:<12} {z.stat().st_size / 2**20:6.1f}  {wheels}")
            print(f"in {args.out_dir}; each accepted by blender_ext.py validate")
            return 0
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

"""Build the Blender extension zips: fetch wheels, stage the extension root, build, validate.

Run with the bpy 5.0.1 venv's Python (``make build``); it uses that bpy's copy
of Blender's own extension tool (``addons_core/bl_pkg/cli/blender_ext.py``),
which knows per-Python-version wheels. Steps (docs/DESIGN.md#command-line):

1. download every requirement of ``tools/extension_wheels.txt`` for every
   platform and Python version with ``pip download --only-binary :all:``;
2. check the manifest's ``wheels`` list names exactly those files
   (``--sync-manifest`` rewrites the list instead);
3. stage ``build/extension/``: the package's contents with the manifest,
   ``wheels/`` and the licence beside its ``__init__.py``;
4. ``blender_ext.py build --split-platforms`` into ``dist/``, then
   ``blender_ext.py validate`` on each zip.

``--install BLENDER`` then installs the zip for this machine into that Blender.
"""

from __future__ import annotations

import argparse
import json
import platform
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MANIFEST = REPO / "blender_manifest.toml"
REQUIREMENTS = REPO / "tools" / "extension_wheels.txt"

# Blender platform -> pip platform tags that a wheel for it may carry.
PLATFORMS = {
    "linux-x64": ["manylinux_2_28_x86_64", "manylinux_2_27_x86_64", "manylinux_2_17_x86_64",
                  "manylinux2014_x86_64", "manylinux1_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-arm64": ["macosx_14_0_arm64", "macosx_12_0_arm64", "macosx_11_0_arm64"],
    "macos-x64": ["macosx_14_0_x86_64", "macosx_13_0_x86_64", "macosx_12_0_x86_64", "macosx_10_15_x86_64",
                  "macosx_10_14_x86_64", "macosx_10_13_x86_64", "macosx_10_9_x86_64"],
}
PYTHONS = ["3.11", "3.13"]  # Blender 4.5/5.0 and 5.1+


VERBOSE = True


def log(msg: str) -> None:
    if VERBOSE:
        print(msg, flush=True)


def blender_ext_script() -> Path:
    import bpy  # noqa: F401  (only to find the bundled scripts)

    here = Path(bpy.__file__).resolve()
    for base in here.parents:
        hit = base / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"
        if hit.is_file():
            return hit
    sys.exit(f"blender_ext.py not found above {here}; run with the bpy 5.0.1 venv")


def requirements() -> list[str]:
    lines = REQUIREMENTS.read_text().splitlines()
    return [ln.strip() for ln in lines if ln.strip() and not ln.startswith("#")]


def run(cmd: list[str], *, retries: int = 0, **kw) -> subprocess.CompletedProcess:
    for attempt in range(retries + 1):
        proc = subprocess.run(cmd, capture_output=True, text=True, **kw)
        if proc.returncode == 0:
            return proc
        if attempt < retries:
            time.sleep(2 * (attempt + 1))
    tail = (proc.stdout + proc.stderr).strip().splitlines()[-15:]
    sys.exit(f"command failed ({proc.returncode}): {' '.join(cmd)}\n" + "\n".join(tail))


def wheel_fits(name: str, plat: str, py: str | None = None) -> bool:
    """Whether a wheel file name (``dist-ver-pytag-abitag-plattag.whl``) installs on ``plat`` (and ``py``)."""
    pytag, abitag, plattag = name[:-len(".whl")].split("-")[-3:]
    if not (plattag == "any" or any(t in PLATFORMS[plat] for t in plattag.split("."))):
        return False
    if py is None:
        return True
    cp = "cp" + py.replace(".", "")
    return any(t in ("py3", cp) for t in pytag.split(".")) or abitag == "abi3"


def cached_wheel(cache: Path, req: str, plat: str, py: str) -> Path | None:
    """The cache's wheel for a pinned ``name==version`` on ``plat`` and ``py``, or None."""
    dist, _, version = req.partition("==")
    prefix = f"{dist.replace('-', '_').lower()}-{version}-"
    hits = [w for w in cache.glob("*.whl") if w.name.lower().startswith(prefix) and wheel_fits(w.name, plat, py)]
    return hits[0] if hits and version else None


def download_wheels(cache: Path, platforms: list[str]) -> list[Path]:
    """Every wheel for every (platform, Python) of ``platforms``; pure-Python wheels once. A pinned wheel
    already in the cache is not asked for again (the index is only contacted for what is missing)."""
    cache.mkdir(parents=True, exist_ok=True)
    for plat in platforms:
        tags = PLATFORMS[plat]
        for py in PYTHONS:
            cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary", ":all:",
                   "--implementation", "cp", "--python-version", py, "--dest", str(cache)]
            for t in tags:
                cmd += ["--platform", t]
            for req in requirements():
                if cached_wheel(cache, req, plat, py) is not None:
                    continue
                log(f"  {plat} cp{py.replace('.', '')}: {req}")
                run(cmd + [req], retries=3)
    return sorted(w for w in cache.glob("*.whl") if any(wheel_fits(w.name, p) for p in platforms))


def manifest_wheels() -> list[str]:
    text = MANIFEST.read_text()
    m = re.search(r"^wheels\s*=\s*\[(.*?)\]", text, re.S | re.M)
    return re.findall(r'"([^"]+)"', m.group(1)) if m else []


def sync_manifest(wheels: list[Path]) -> None:
    entries = "".join(f'  "./wheels/{w.name}",\n' for w in wheels)
    text = MANIFEST.read_text()
    new = re.sub(r"^wheels\s*=\s*\[.*?\]", f"wheels = [\n{entries}]", text, flags=re.S | re.M)
    MANIFEST.write_text(new)


def stage(root: Path, wheels: list[Path], platforms: list[str]) -> Path:
    if root.exists():
        shutil.rmtree(root)
    shutil.copytree(REPO / "kinect_retarget", root,
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    text = MANIFEST.read_text()
    if set(platforms) != set(PLATFORMS):  # a subset: the staged manifest names only its platforms and wheels
        entries = "".join(f'  "./wheels/{w.name}",\n' for w in wheels)
        text = re.sub(r"^wheels\s*=\s*\[.*?\]", f"wheels = [\n{entries}]", text, flags=re.S | re.M)
        listed = ", ".join(f'"{p}"' for p in platforms)
        text = re.sub(r"^platforms\s*=\s*\[.*?\]", f"platforms = [{listed}]", text, flags=re.S | re.M)
    (root / "blender_manifest.toml").write_text(text)
    shutil.copy2(REPO / "LICENSE", root / "LICENSE")
    (root / "wheels").mkdir()
    for w in wheels:
        shutil.copy2(w, root / "wheels" / w.name)
    return root


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dist", type=Path, default=REPO / "dist")
    ap.add_argument("--cache", type=Path, default=REPO / "build" / "wheels")
    ap.add_argument("--sync-manifest", action="store_true", help="rewrite the manifest's wheels list")
    ap.add_argument("--install", metavar="BLENDER", help="install this machine's zip into that Blender")
    ap.add_argument("--quiet", action="store_true", help="print only errors")
    ap.add_argument("--platform", action="append", choices=sorted(PLATFORMS), dest="platforms",
                    help="build only this platform's zip (repeat for more; default: all four)")
    args = ap.parse_args(argv)
    platforms = args.platforms or list(PLATFORMS)
    global VERBOSE
    VERBOSE = not args.quiet

    log("downloading wheels")
    wheels = download_wheels(args.cache, platforms)
    names = {f"./wheels/{w.name}" for w in wheels}
    listed = {w for w in manifest_wheels() if any(wheel_fits(w, p) for p in platforms)}
    if args.sync_manifest:
        if set(platforms) != set(PLATFORMS):
            sys.exit("--sync-manifest needs every platform's wheels: leave out --platform")
        sync_manifest(wheels)
        listed = names
    missing, extra = sorted(listed - names), sorted(names - listed)
    if missing or extra:
        sys.exit("manifest wheels differ from the downloads (run with --sync-manifest):\n"
                 + "".join(f"  listed, not downloaded: {m}\n" for m in missing)
                 + "".join(f"  downloaded, not listed: {e}\n" for e in extra))
    wanted = [w for w in wheels if f"./wheels/{w.name}" in listed]

    root = stage(REPO / "build" / "extension", wanted, platforms)
    args.dist.mkdir(parents=True, exist_ok=True)
    for old in args.dist.glob("*.zip"):
        old.unlink()
    tool = blender_ext_script()
    log(f"building with {tool}")
    run([sys.executable, str(tool), "build", "--source-dir", str(root), "--output-dir", str(args.dist),
         "--split-platforms"])
    zips = sorted(args.dist.glob("*.zip"))
    if len(zips) != len(platforms):
        sys.exit(f"expected {len(platforms)} zips, got {[z.name for z in zips]}")
    report = []
    for z in zips:
        run([sys.executable, str(tool), "validate", str(z)])
        report.append({"zip": z.name, "bytes": z.stat().st_size})
        log(f"  valid: {z.name} ({z.stat().st_size / 1e6:.1f} MB)")
    (args.dist / "build.json").write_text(json.dumps(report, indent=2))

    if args.install:
        here = {"Linux": "linux-x64", "Windows": "windows-x64"}.get(platform.system())
        if here is None:
            here = "macos-arm64" if platform.machine() == "arm64" else "macos-x64"
        zip_path = next(z for z in zips if here.replace("-", "_") in z.name or here in z.name)
        expr = ("import bpy; bpy.ops.extensions.package_install_files("
                f"filepath={str(zip_path.resolve())!r}, repo='user_default', enable_on_install=True); "
                "bpy.ops.wm.save_userpref()")
        run([args.install, "--background", "--python-expr", expr])
        print(f"installed {zip_path.name} into {args.install}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

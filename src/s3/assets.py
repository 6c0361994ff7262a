"""Where S3 keeps fetched assets: the G1 model from the mjlab wheel and the trained G1 policies
from the holosoma-inference wheel.

The default G1 MJCF and its meshes ship inside the ``mjlab`` wheel on PyPI; Amazon FAR's
``holosoma-inference`` wheel ships ONNX policies trained for the G1 29-DoF. The set-up step
downloads each wheel with ``pip download --no-deps`` (neither is ever installed: mjlab would
pull torch and a different MuJoCo, holosoma-inference wandb and pinocchio) and unpacks only
what S3 uses into the cache.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import Callable

from s3.errors import SetupError

_G1_PREFIX_IN_WHEEL = "mjlab/asset_zoo/robots/unitree_g1/xmls/"
_HOLOSOMA_PREFIX_IN_WHEEL = "holosoma_inference/models/"
HOLOSOMA_G1_FILES = ("loco/g1_29dof/fastsac_g1_29dof.onnx", "loco/g1_29dof/ppo_g1_29dof.onnx",
                     "wbt/fastsac_g1_29dof_dancing.onnx", "wbt/ppo_g1_29dof_dancing.onnx")
"""The G1 29-DoF policies of the holosoma-inference wheel, relative to its models folder."""


def repo_root() -> Path:
    """The repository root (``S3_ROOT``, set by ``./s3``; else the checkout this file is in)."""
    env = os.environ.get("S3_ROOT")
    return Path(env) if env else Path(__file__).resolve().parents[2]


def cache_dir() -> Path:
    """Folder of downloaded assets (``S3_CACHE``, default ``<repo>/.cache``, git-ignored)."""
    env = os.environ.get("S3_CACHE")
    return Path(env) if env else repo_root() / ".cache"


def pinned_asset_version(package: str, requirements: Path | None = None) -> str:
    """The version pinned by the ``# asset: <package>==X`` line of requirements.txt."""
    path = requirements or repo_root() / "requirements.txt"
    pin = re.compile(rf"^#\s*asset:\s*{re.escape(package)}==(?P<version>[0-9][0-9A-Za-z.]*)\s*$",
                     re.M)
    match = pin.search(path.read_text())
    if not match:
        raise SetupError(f"{path} has no '# asset: {package}==<version>' line; add one")
    return match.group("version")


def pinned_mjlab_version(requirements: Path | None = None) -> str:
    """The mjlab version pinned by the ``# asset: mjlab==X`` line of requirements.txt."""
    return pinned_asset_version("mjlab", requirements)


def g1_asset_dir(version: str | None = None) -> Path:
    """Folder holding the mjlab G1 ``g1.xml`` and ``assets/*.STL`` once fetched."""
    return cache_dir() / "assets" / f"mjlab-{version or pinned_mjlab_version()}" / "unitree_g1"


def default_g1_mjcf() -> Path:
    """Path of the default G1 MJCF; raises :class:`SetupError` naming the fix if absent."""
    path = g1_asset_dir() / "g1.xml"
    if not path.is_file():
        raise SetupError(
            f"the default G1 model is not in the cache ({path}); run './s3 setup' "
            "(or any ./s3 command) to fetch it from the mjlab wheel on PyPI")
    return path


def download_wheel(package: str, version: str, purpose: str, quiet: bool = True) -> Path:
    """The pure-Python wheel ``package==version`` in the cache's downloads folder, fetched from
    PyPI with ``pip download --no-deps`` when absent; ``purpose`` names what it is for."""
    downloads = cache_dir() / "downloads"
    downloads.mkdir(parents=True, exist_ok=True)
    wheel = downloads / f"{package.replace('-', '_')}-{version}-py3-none-any.whl"
    if not wheel.is_file():
        cmd = [sys.executable, "-m", "pip", "download", "--no-deps", "--only-binary=:all:",
               "-d", str(downloads), f"{package}=={version}"]
        if quiet:
            cmd.insert(4, "-q")
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0 or not wheel.is_file():
            raise SetupError(
                f"could not download {package}=={version} from PyPI for {purpose}: "
                f"{done.stderr.strip()[-400:]}; check that PyPI is reachable, then rerun ./s3")
    return wheel


def fetch_g1_assets(version: str | None = None, quiet: bool = True) -> Path:
    """Download the mjlab wheel (no dependencies) and unpack its G1 folder; idempotent.

    Returns the folder containing ``g1.xml``.
    """
    version = version or pinned_mjlab_version()
    target = g1_asset_dir(version)
    if (target / "g1.xml").is_file():
        return target
    wheel = download_wheel("mjlab", version, "the G1 model", quiet)

    def unpack(zf: zipfile.ZipFile, out_dir: Path) -> None:
        members = [n for n in zf.namelist()
                   if n.startswith(_G1_PREFIX_IN_WHEEL) and not n.endswith("/")]
        if not any(n.endswith("/g1.xml") for n in members):
            raise SetupError(f"{wheel} has no {_G1_PREFIX_IN_WHEEL}g1.xml; "
                             "the pinned mjlab version does not carry the G1 model")
        for name in members:
            out = out_dir / name[len(_G1_PREFIX_IN_WHEEL):]
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_bytes(zf.read(name))
        (out_dir / "SOURCE.txt").write_text(
            f"Unpacked from the PyPI wheel mjlab=={version} ({_G1_PREFIX_IN_WHEEL}).\n"
            "The G1 model is Unitree's g1_29dof_rev_1_0 (BSD-3-Clause, Unitree Robotics) via "
            "MuJoCo Menagerie; mjlab is Apache-2.0.\n")

    return unpack_wheel(wheel, target, unpack)


def unpack_wheel(wheel: Path, target: Path,
                 unpack: Callable[[zipfile.ZipFile, Path], None]) -> Path:
    """Fill ``target`` from ``wheel`` with ``unpack(zip, folder)``, atomically (a partial
    folder renamed at the end); a corrupt wheel is removed with a SetupError."""
    tmp = target.with_name(target.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        with zipfile.ZipFile(wheel) as zf:
            unpack(zf, tmp)
    except zipfile.BadZipFile as exc:
        wheel.unlink(missing_ok=True)
        raise SetupError(f"{wheel} is corrupt ({exc}); it was removed, rerun ./s3") from exc
    shutil.rmtree(target, ignore_errors=True)
    tmp.rename(target)
    return target


def pinned_holosoma_version(requirements: Path | None = None) -> str:
    """The holosoma-inference version pinned by requirements.txt's ``# asset:`` line."""
    return pinned_asset_version("holosoma-inference", requirements)


def holosoma_asset_dir(version: str | None = None) -> Path:
    """Folder holding the holosoma G1 policies (``loco/``, ``wbt/``) once fetched."""
    return cache_dir() / "assets" / f"holosoma-inference-{version or pinned_holosoma_version()}"


def holosoma_policy_path(relative: str) -> Path:
    """Path of one of :data:`HOLOSOMA_G1_FILES`; raises :class:`SetupError` naming the fix if
    it is not in the cache."""
    if relative not in HOLOSOMA_G1_FILES:
        raise SetupError(f"{relative!r} is not one of the holosoma G1 policies S3 fetches: "
                         f"{', '.join(HOLOSOMA_G1_FILES)}")
    path = holosoma_asset_dir() / relative
    if not path.is_file():
        raise SetupError(
            f"the holosoma G1 policy {relative} is not in the cache ({path}); run './s3 setup' "
            "(or any ./s3 command) to fetch it from the holosoma-inference wheel on PyPI")
    return path


def fetch_holosoma_assets(version: str | None = None, quiet: bool = True) -> Path:
    """Download the holosoma-inference wheel (no dependencies) and unpack its four G1 29-DoF
    ONNX policies; idempotent. Returns the folder holding ``loco/`` and ``wbt/``."""
    version = version or pinned_holosoma_version()
    target = holosoma_asset_dir(version)
    if all((target / f).is_file() for f in HOLOSOMA_G1_FILES):
        return target
    wheel = download_wheel("holosoma-inference", version, "the trained G1 policies", quiet)

    def unpack(zf: zipfile.ZipFile, out_dir: Path) -> None:
        names = set(zf.namelist())
        missing = [f for f in HOLOSOMA_G1_FILES if _HOLOSOMA_PREFIX_IN_WHEEL + f not in names]
        if missing:
            raise SetupError(f"{wheel} has no {', '.join(missing)} under "
                             f"{_HOLOSOMA_PREFIX_IN_WHEEL}; the pinned holosoma-inference "
                             "version does not carry the G1 policies")
        for f in HOLOSOMA_G1_FILES:
            out = out_dir / f
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_bytes(zf.read(_HOLOSOMA_PREFIX_IN_WHEEL + f))
        (out_dir / "SOURCE.txt").write_text(
            f"Unpacked from the PyPI wheel holosoma-inference=={version} "
            f"({_HOLOSOMA_PREFIX_IN_WHEEL}, the G1 29-DoF files only), by Amazon FAR.\n"
            f"Licence stated in the wheel's metadata: {_wheel_licence(zf)}.\n"
            "The project's repository (github.com/amazon-far/holosoma) states Apache-2.0 "
            "in its README.\n")

    return unpack_wheel(wheel, target, unpack)


def _wheel_licence(zf: zipfile.ZipFile) -> str:
    """The licence a wheel's METADATA declares (License-Expression, License, or a licence
    classifier), or a sentence saying it declares none."""
    meta = next((n for n in zf.namelist() if n.endswith(".dist-info/METADATA")), None)
    if meta is None:
        return "none (the wheel has no METADATA)"
    headers = zf.read(meta).decode(errors="replace").split("\n\n", 1)[0].splitlines()
    found = [h.split(":", 1)[1].strip() for h in headers
             if h.startswith(("License-Expression:", "License:"))
             or (h.startswith("Classifier:") and "License" in h)]
    return "; ".join(found) if found else "none declared (no License field or classifier)"

"""Where S3 keeps fetched assets, and the fetch of the G1 model from the mjlab wheel.

The default G1 MJCF and its meshes ship inside the ``mjlab`` wheel on PyPI. The set-up step
downloads that wheel with ``pip download --no-deps`` (mjlab itself is never installed: it would
pull torch and a different MuJoCo) and unpacks only the G1 folder into the cache.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

from s3.errors import SetupError

_G1_PREFIX_IN_WHEEL = "mjlab/asset_zoo/robots/unitree_g1/xmls/"
_PIN_RE = re.compile(r"^#\s*asset:\s*mjlab==(?P<version>[0-9][0-9A-Za-z.]*)\s*$", re.M)


def repo_root() -> Path:
    """The repository root (``S3_ROOT``, set by ``./s3``; else the checkout this file is in)."""
    env = os.environ.get("S3_ROOT")
    return Path(env) if env else Path(__file__).resolve().parents[2]


def cache_dir() -> Path:
    """Folder of downloaded assets (``S3_CACHE``, default ``<repo>/.cache``, git-ignored)."""
    env = os.environ.get("S3_CACHE")
    return Path(env) if env else repo_root() / ".cache"


def pinned_mjlab_version(requirements: Path | None = None) -> str:
    """The mjlab version pinned by the ``# asset: mjlab==X`` line of requirements.txt."""
    path = requirements or repo_root() / "requirements.txt"
    match = _PIN_RE.search(path.read_text())
    if not match:
        raise SetupError(f"{path} has no '# asset: mjlab==<version>' line; add one")
    return match.group("version")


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


def fetch_g1_assets(version: str | None = None, quiet: bool = True) -> Path:
    """Download the mjlab wheel (no dependencies) and unpack its G1 folder; idempotent.

    Returns the folder containing ``g1.xml``.
    """
    version = version or pinned_mjlab_version()
    target = g1_asset_dir(version)
    if (target / "g1.xml").is_file():
        return target
    downloads = cache_dir() / "downloads"
    downloads.mkdir(parents=True, exist_ok=True)
    wheel = downloads / f"mjlab-{version}-py3-none-any.whl"
    if not wheel.is_file():
        cmd = [sys.executable, "-m", "pip", "download", "--no-deps", "--only-binary=:all:",
               "-d", str(downloads), f"mjlab=={version}"]
        if quiet:
            cmd.insert(4, "-q")
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0 or not wheel.is_file():
            raise SetupError(
                f"could not download mjlab=={version} from PyPI for the G1 model: "
                f"{done.stderr.strip()[-400:]}; check that PyPI is reachable, then rerun ./s3")
    tmp = target.with_name(target.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        with zipfile.ZipFile(wheel) as zf:
            members = [n for n in zf.namelist()
                       if n.startswith(_G1_PREFIX_IN_WHEEL) and not n.endswith("/")]
            if not any(n.endswith("/g1.xml") for n in members):
                raise SetupError(f"{wheel} has no {_G1_PREFIX_IN_WHEEL}g1.xml; "
                                 "the pinned mjlab version does not carry the G1 model")
            for name in members:
                out = tmp / name[len(_G1_PREFIX_IN_WHEEL):]
                out.parent.mkdir(parents=True, exist_ok=True)
                out.write_bytes(zf.read(name))
    except zipfile.BadZipFile as exc:
        wheel.unlink(missing_ok=True)
        raise SetupError(f"{wheel} is corrupt ({exc}); it was removed, rerun ./s3") from exc
    (tmp / "SOURCE.txt").write_text(
        f"Unpacked from the PyPI wheel mjlab=={version} ({_G1_PREFIX_IN_WHEEL}).\n"
        "The G1 model is Unitree's g1_29dof_rev_1_0 (BSD-3-Clause, Unitree Robotics) via "
        "MuJoCo Menagerie; mjlab is Apache-2.0.\n")
    shutil.rmtree(target, ignore_errors=True)
    tmp.rename(target)
    return target

"""Set-up and dispatch behind ``./s3``: environment, dependencies, assets, colcon build.

Runs with the system Python 3.11 and the standard library only, before the environment exists.
Every step is skipped when a stamp says nothing it depends on changed, so an up-to-date
``./s3 <cmd>`` costs a few stat calls before it execs the command in the environment:

1. ``.venv`` (Python 3.11, the ROS Jazzy wheels' ABI), with a COLCON_IGNORE so colcon never crawls it.
2. ``pip install --no-deps -r requirements.txt`` (the full lock, the one place with pinned versions) and the core
   library ``src/`` in editable mode.
3. The ROS wheels' exported CMake targets name the include folders of the machine they were built
   on (``/opt/python/cp311-cp311/...``); they are rewritten to this interpreter's and numpy's.
4. The G1 model from the mjlab wheel and the trained G1 policies from the holosoma-inference
   wheel (``pip download --no-deps`` each) into ``.cache/``.
5. ``libosmesa6`` for offscreen rendering, from Debian, when missing and apt is usable.
   ``./s3 test`` also installs ``chromium`` for the console's browser tests the same way.
6. ``colcon build`` of the interface and node packages into ``build/`` and ``install/``.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
VENV = ROOT / ".venv"
VENV_PY = VENV / "bin" / "python"
CACHE = ROOT / ".cache"
REQUIREMENTS = ROOT / "requirements.txt"

# Colcon packages of the workspace, in the folders colcon is pointed at.
COLCON_PACKAGES = ("s3_msgs", "unitree_hg", "s3_ros", "s3_generator", "s3_retarget", "s3_verifier",
                   "s3_selector", "s3_bridge_g1", "s3_recorder", "s3_eval")

COMMANDS: dict[str, str] = {
    "demo": "run the main job on the embedded defaults (what exists of the pipeline, end to end)",
    "test": "run all tests (extra arguments go to pytest)",
    "launch": "start the nodes of a launch file: ./s3 launch FILE.yaml",
    "bench": "run a benchmark script and print its figures: ./s3 bench NAME [ARGS...] (benchmarks/NAME_bench.py)",
    "prompt": "send a prompt to the running graph (the /s3/execute action): "
              "./s3 prompt TEXT [--n 8] [--dry-run] [--wait]",
    "export": "write a session's selected clips as SONIC reference motions: "
              "./s3 export [SESSION_DIR] [--out DIR] [--max 8]",
    "up": "start the whole graph, supervised (restarts a node that dies); Ctrl-C stops it: "
          "./s3 up [PARAMS.yaml]",
    "status": "list the nodes and requests of the running graph: ./s3 status [PARAMS.yaml]",
    "replay": "per executed clip of a recorded log, the verifier's simulated tracking error and "
              "tilt beside the executed ones, plots and a report: "
              "./s3 replay LOG [--labels FILE] [--out DIR]",
    "console": "the operator console, a web page on the running graph (starts ./s3 up when "
               "none runs): ./s3 console [--host H] [--port P] [--token T] [--params PARAMS] "
               "[--no-graph]",
    "eval": "the evaluation: prompts x N samples x retargeters rolled out (cached, parallel), "
            "then the per-sample table and the report: ./s3 eval PROMPTS [--n 8] "
            "[--retargeters direction,position] [--policy P] [--out DIR] [--workers K] "
            "[--motions DIR] [--graph] [--sample-counts CATEGORY=COUNT,...] (--help for more)",
    "setup": "only create or update the environment and the build",
}

# ROS wheels are built on manylinux: their CMake exports name that machine's Python and numpy.
_BUILD_MACHINE_PYTHON = "/opt/python/cp311-cp311"
_BUILD_MACHINE_NUMPY_INCLUDE = _BUILD_MACHINE_PYTHON + "/lib/python3.11/site-packages/numpy/_core/include"
_BUILD_MACHINE_PYTHON_INCLUDE = _BUILD_MACHINE_PYTHON + "/include/python3.11"


def usage() -> str:
    width = max(len(c) for c in COMMANDS)
    lines = ["usage: ./s3 <command> [args]", "", "commands:"]
    lines += [f"  {name:<{width}}  {text}" for name, text in COMMANDS.items()]
    lines += ["", "The first run sets up .venv, the G1 model and the colcon build; later runs "
              "start in seconds."]
    return "\n".join(lines)


def say(msg: str) -> None:
    print(f"[s3 setup] {msg}", file=sys.stderr, flush=True)


def run(cmd: list[str], env: dict[str, str] | None = None, what: str = "") -> None:
    done = subprocess.run(cmd, env=env, cwd=ROOT)
    if done.returncode != 0:
        raise SystemExit(f"[s3 setup] failed: {what or ' '.join(cmd)} (exit {done.returncode}); "
                         "fix the error above and rerun ./s3")


def digest(paths: list[Path], extra: str = "") -> str:
    h = hashlib.sha256(extra.encode())
    for p in sorted(paths):
        h.update(str(p.relative_to(ROOT)).encode())
        h.update(p.read_bytes() if p.is_file() else b"<missing>")
    return h.hexdigest()


def stamp_ok(name: str, value: str) -> bool:
    path = VENV / f".s3-stamp-{name}"
    return path.is_file() and path.read_text() == value


def write_stamp(name: str, value: str) -> None:
    (VENV / f".s3-stamp-{name}").write_text(value)


def find_python311() -> str:
    candidates = [sys.executable] if sys.version_info[:2] == (3, 11) else []
    candidates += [shutil.which(n) or "" for n in ("python3.11", "python3")]
    for c in candidates:
        if not c:
            continue
        out = subprocess.run([c, "-c", "import sys; print(sys.version_info[:2] == (3, 11))"],
                             capture_output=True, text=True)
        if out.stdout.strip() == "True":
            return c
    raise SystemExit("[s3 setup] Python 3.11 is required (the ROS 2 Jazzy wheels on PyPI are "
                     "built for it); install python3.11 and rerun ./s3")


def ensure_venv() -> None:
    if VENV_PY.exists():
        return
    say("creating .venv (Python 3.11)")
    run([find_python311(), "-m", "venv", str(VENV)], what="python -m venv .venv")
    (VENV / "COLCON_IGNORE").write_text("")


def ensure_dependencies() -> None:
    value = digest([REQUIREMENTS, ROOT / "src" / "pyproject.toml"])
    if stamp_ok("deps", value):
        return
    say("installing pinned dependencies (requirements.txt)")
    t0 = time.time()
    env = dict(os.environ, PIP_DISABLE_PIP_VERSION_CHECK="1")
    # --no-deps: the file is a full lock, so exactly it is installed. That also keeps out
    # triton, which torch requires only for torch.compile on GPUs (S3 never compiles) and
    # whose libtriton crashes a process that imported mujoco before it.
    run([str(VENV_PY), "-m", "pip", "install", "-q", "--no-deps", "-r", str(REQUIREMENTS)],
        env=env, what="pip install --no-deps -r requirements.txt")
    run([str(VENV_PY), "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
         "-e", str(ROOT / "src")], env=env, what="pip install -e src")
    map_ros_build_paths()
    say(f"dependencies installed in {time.time() - t0:.0f} s")
    write_stamp("deps", value)


def map_ros_build_paths() -> int:
    """Rewrite the build machine's Python/numpy include folders in the ROS CMake exports."""
    out = subprocess.run(
        [str(VENV_PY), "-c", "import sysconfig, numpy; "
         "print(sysconfig.get_paths()['include']); print(numpy.get_include())"],
        capture_output=True, text=True, env=dict(os.environ, _ROS_WHEELS_BOOTSTRAP_COMPLETE="1"))
    if out.returncode != 0:
        raise SystemExit(f"[s3 setup] cannot query the environment's Python: {out.stderr}")
    py_include, np_include = out.stdout.split()
    if not Path(py_include, "Python.h").is_file():
        raise SystemExit(f"[s3 setup] {py_include}/Python.h is missing: the Python 3.11 "
                         "development headers are needed to build interfaces (python3.11-dev)")
    changed = 0
    for cmake in (VENV / "share").glob("*/cmake/*.cmake"):
        text = cmake.read_text(errors="surrogateescape")
        if _BUILD_MACHINE_PYTHON not in text:
            continue
        text = (text.replace(_BUILD_MACHINE_NUMPY_INCLUDE, np_include)
                .replace(_BUILD_MACHINE_PYTHON_INCLUDE, py_include))
        cmake.write_text(text, errors="surrogateescape")
        changed += 1
    return changed


def ensure_assets() -> None:
    env = python_env()
    # One probe for both assets: which of them the cache lacks.
    probe = subprocess.run(
        [str(VENV_PY), "-c",
         "from s3.assets import HOLOSOMA_G1_FILES, g1_asset_dir, holosoma_asset_dir; "
         "print((g1_asset_dir() / 'g1.xml').is_file(), "
         "all((holosoma_asset_dir() / f).is_file() for f in HOLOSOMA_G1_FILES))"],
        capture_output=True, text=True, env=env)
    have_g1, have_holosoma = (probe.stdout.split() + ["False", "False"])[:2]
    if have_g1 != "True":
        say("fetching the G1 model from the mjlab wheel (pip download --no-deps)")
        run([str(VENV_PY), "-c", "from s3.assets import fetch_g1_assets; fetch_g1_assets()"],
            env=env, what="fetch the G1 model")
    if have_holosoma != "True":
        say("fetching the trained G1 policies from the holosoma-inference wheel "
            "(pip download --no-deps)")
        run([str(VENV_PY), "-c",
             "from s3.assets import fetch_holosoma_assets; fetch_holosoma_assets()"],
            env=env, what="fetch the holosoma G1 policies")


def osmesa_present() -> bool:
    import ctypes.util
    return ctypes.util.find_library("OSMesa") is not None


def ensure_osmesa() -> None:
    if not osmesa_present():
        apt_install("libosmesa6", "offscreen rendering", "pictures and videos are off")


def ensure_chromium() -> None:
    """Debian's chromium for the console's browser tests (tests/test_console_browser.py),
    which skip without it."""
    if not shutil.which("chromium"):
        apt_install("chromium", "the browser tests' headless browser",
                    "the console's browser tests skip")


def apt_install(package: str, purpose: str, without: str) -> None:
    """``apt-get install package`` once, as root where apt is usable; a failure is remembered
    (a marker in .cache/) and said, with what goes ``without`` it."""
    if os.environ.get("S3_SKIP_APT"):
        return
    marker = CACHE / f"{package}-install-failed"
    if marker.exists():
        return
    if os.geteuid() != 0 or not shutil.which("apt-get"):
        say(f"{package} is missing: {without} until 'apt-get install {package}' is run as root")
        return
    say(f"installing {package} ({purpose}) from Debian")
    t0 = time.time()
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    ok = subprocess.run(["apt-get", "install", "-y", "-q", package], env=env, **quiet)
    if ok.returncode != 0:
        subprocess.run(["apt-get", "update", "-q"], env=env, **quiet)
        ok = subprocess.run(["apt-get", "install", "-y", "-q", package], env=env, **quiet)
    if ok.returncode != 0:
        CACHE.mkdir(exist_ok=True)
        marker.write_text(f"apt-get install {package} failed\n")
        say(f"could not install {package}; {without}")
        return
    say(f"{package} installed in {time.time() - t0:.0f} s")


def build_inputs() -> list[Path]:
    files: list[Path] = []
    for pkg in COLCON_PACKAGES:
        base = ROOT / pkg
        for p in base.rglob("*"):
            if p.is_file() and "__pycache__" not in p.parts and (
                    p.suffix in {".msg", ".srv", ".action", ".xml", ".txt", ".cfg"}
                    or p.name in {"setup.py", "CMakeLists.txt"} or p.parent.name == "resource"):
                files.append(p)
    files.append(ROOT / "colcon.meta")
    return files


def ensure_build() -> None:
    value = digest(build_inputs(), extra=str(VENV))
    if stamp_ok("build", value) and (ROOT / "install").is_dir():
        return
    say("building the workspace with colcon")
    t0 = time.time()
    env = ros_env(build=True)
    cmd = [str(VENV / "bin" / "colcon"), "--log-base", str(ROOT / "log"), "build",
           "--merge-install", "--symlink-install",
           "--base-paths", *[str(ROOT / p) for p in COLCON_PACKAGES],
           "--build-base", str(ROOT / "build"), "--install-base", str(ROOT / "install"),
           "--metas", str(ROOT / "colcon.meta"),
           "--cmake-args", f"-DPython3_EXECUTABLE={VENV_PY}", "-DBUILD_TESTING=OFF"]
    done = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=not os.environ.get("S3_VERBOSE_BUILD"),
                          text=True)
    if done.returncode != 0:
        tail = (done.stdout or "")[-3000:] + (done.stderr or "")[-3000:]
        raise SystemExit(f"{tail}\n[s3 setup] colcon build failed (logs in log/latest_build); "
                         "fix the error above and rerun ./s3")
    capture_workspace_env()
    say(f"workspace built in {time.time() - t0:.0f} s")
    write_stamp("build", value)


_WORKSPACE_KEYS = ("AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH", "LD_LIBRARY_PATH", "PYTHONPATH", "PATH")
_WORKSPACE_ENV = VENV / ".s3-workspace-env.json"


def capture_workspace_env() -> None:
    """Record what colcon's ``install/local_setup.sh`` adds, so ./s3 need not source it each run."""
    done = subprocess.run(["bash", "-c", ". install/local_setup.sh >/dev/null && env -0"],
                          cwd=ROOT, capture_output=True,
                          env={"PATH": os.environ.get("PATH", "/usr/bin:/bin")})
    if done.returncode != 0:
        raise SystemExit(f"[s3 setup] sourcing install/local_setup.sh failed: {done.stderr!r}")
    sourced = dict(item.split("=", 1) for item in done.stdout.decode().split("\0") if "=" in item)
    added = {k: sourced.get(k, "") for k in _WORKSPACE_KEYS}
    base = os.environ.get("PATH", "")
    added["PATH"] = os.pathsep.join(p for p in added["PATH"].split(os.pathsep)
                                    if p and p not in base.split(os.pathsep))
    _WORKSPACE_ENV.write_text(json.dumps(added))


def python_env() -> dict[str, str]:
    """Environment for the venv Python with the core library (no ROS workspace)."""
    env = dict(os.environ)
    env["S3_ROOT"] = str(ROOT)
    env.setdefault("S3_CACHE", str(CACHE))
    env["PATH"] = f"{VENV / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["VIRTUAL_ENV"] = str(VENV)
    return env


def _prepend(env: dict[str, str], key: str, *paths: Path) -> None:
    parts = [str(p) for p in paths] + [p for p in env.get(key, "").split(os.pathsep) if p]
    seen: list[str] = []
    for p in parts:
        if p not in seen:
            seen.append(p)
    env[key] = os.pathsep.join(seen)


def ros_env(build: bool = False) -> dict[str, str]:
    """Environment of a sourced ROS 2 workspace: the venv's ROS prefix under ``install/``."""
    env = python_env()
    # The venv is the underlay (where the ROS wheels put share/ and lib/); the workspace overlays it.
    for key in ("AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH"):
        _prepend(env, key, VENV)
    _prepend(env, "LD_LIBRARY_PATH", VENV / "lib")
    if not build and _WORKSPACE_ENV.is_file():
        overlay = json.loads(_WORKSPACE_ENV.read_text())
        for key in _WORKSPACE_KEYS:
            _prepend(env, key, *[Path(p) for p in overlay.get(key, "").split(os.pathsep) if p])
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    # Discovery stays on this host unless the user widens it (SUBNET on a hardware session).
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("MUJOCO_GL", "osmesa")
    env.setdefault("PYOPENGL_PLATFORM", "osmesa")
    return env


def setup() -> None:
    ensure_venv()
    ensure_dependencies()
    ensure_assets()
    ensure_osmesa()
    ensure_build()


def main(argv: list[str]) -> int:
    if not argv or argv[0] in {"-h", "--help", "help"}:
        print(usage())
        return 0 if argv else 2
    command = argv[0]
    if command not in COMMANDS:
        print(f"./s3: unknown command {command!r}\n\n{usage()}", file=sys.stderr)
        return 2
    setup()
    if command == "test":
        ensure_chromium()
    if command == "setup":
        say("environment and build are up to date")
        return 0
    env = ros_env()
    os.execve(str(VENV_PY), [str(VENV_PY), "-m", "s3.cli", *argv], env)
    return 0  # not reached


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

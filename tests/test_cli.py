"""./s3 itself: help, unknown commands, and the up-to-date fast path."""

import subprocess
import time

from conftest import ROOT


def run_s3(*args):
    return subprocess.run([str(ROOT / "s3"), *args], capture_output=True, text=True, timeout=120)


def test_help_lists_the_commands():
    done = run_s3("--help")
    assert done.returncode == 0
    for name in ("demo", "test", "launch", "bench", "setup"):
        assert f"  {name} " in done.stdout


def test_unknown_command_fails_with_the_list():
    done = run_s3("nonsense")
    assert done.returncode != 0
    assert "unknown command 'nonsense'" in done.stderr
    assert "demo" in done.stderr and "test" in done.stderr


def test_up_to_date_setup_takes_seconds():
    run_s3("setup")
    t0 = time.monotonic()
    done = run_s3("setup")
    assert done.returncode == 0, done.stderr
    assert "installing" not in done.stderr and "building" not in done.stderr
    assert time.monotonic() - t0 < 5.0


def test_missing_package_names_the_fix():
    import sys
    code = ("import sys; sys.modules['mujoco'] = None; from s3.cli import main; "
            "sys.exit(main(['demo']))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 1
    assert "the package 'mujoco' is missing" in done.stderr and "./s3 setup" in done.stderr


def test_bench_passes_its_arguments_to_the_script(tmp_path, monkeypatch):
    from s3 import cli
    calls = []
    monkeypatch.setattr(cli.subprocess, "call", lambda argv, cwd: calls.append(argv) or 0)
    assert cli.cmd_bench(["verdict", "walk", "--x"]) == 0
    assert calls[0][1].endswith("benchmarks/verdict_bench.py") and calls[0][2:] == ["walk", "--x"]
    assert cli.cmd_bench(["no_such_bench"]) == 2 and len(calls) == 1

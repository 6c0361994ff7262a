"""``./s3 eval`` (s3_eval.cli): bad input gets a clear error and exit status 1, before any work."""

import subprocess
import sys

import pytest

from s3_eval.cli import main


def test_the_s3_cli_runs_the_eval_tool_in_a_subprocess():
    done = subprocess.run([sys.executable, "-m", "s3.cli", "eval", "--help"], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0 and "usage: ./s3 eval" in done.stdout


@pytest.fixture
def prompts(tmp_path):
    path = tmp_path / "p.txt"
    path.write_text("a person waves\n")
    return path


@pytest.mark.parametrize("args, message", [
    (["{missing}"], "prompts not found"),
    (["{prompts}", "--n", "0"], "--n is 0"),
    (["{prompts}", "--retargeters", "direction,nope"], "unknown retargeters ['nope']"),
    (["{prompts}", "--policy", "nope"], "unknown policy 'nope'"),
    (["{prompts}", "--generator", "momask"], "needs S3_MOMASK_CHECKPOINTS"),
    (["{prompts}", "--motions", "{missing}"], "not a folder"),
    (["{prompts}", "--sample-counts", "dancing=2"], "CATEGORY=COUNT"),
    (["{prompts}", "--sample-counts", "upper-body=2"], "upper-body: 2 prompts asked, 1 available"),
    (["{prompts}", "--workers", "-1"], "--workers is -1"),
])
def test_bad_input_is_refused_with_the_reason(tmp_path, prompts, capsys, monkeypatch, args,
                                              message):
    for name in ("S3_MOMASK_CHECKPOINTS", "S3_MOMASK_CLIP"):
        monkeypatch.delenv(name, raising=False)
    argv = [a.format(prompts=prompts, missing=tmp_path / "missing") for a in args]
    assert main([*argv, "--out", str(tmp_path / "out")]) == 1
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out" / "cache").exists()

"""./s3 prompt: arguments become the execute client's parameters; bad ones are named."""

import pytest

from s3.cli import _prompt_parameters


def test_arguments_become_parameters():
    p = _prompt_parameters(["a", "person", "waves", "--n", "4", "--dry-run", "--wait",
                            "--option", "generator=procedural", "--seed", "7"])
    assert p["text"] == "a person waves" and p["num_candidates"] == 4 and p["seed"] == 7
    assert p["execute"] is False and p["wait"] is True and p["arm"] is False
    assert p["options"] == ["generator=procedural"]
    assert _prompt_parameters(["wave"])["execute"] is True
    assert _prompt_parameters(["wave", "--choose", "3:position"])["options"] == [
        "choose=3:position"]


@pytest.mark.parametrize("args, words", [
    ([], "prompt text is missing"), (["x", "--n"], "--n needs a value"),
    (["x", "--n", "many"], "--n needs a whole number"), (["x", "--bogus"], "unknown option '--bogus'"),
    (["x", "--option", "novalue"], "--option needs KEY=VALUE"),
    (["x", "--choose"], "--choose: malformed choose option"),
    (["x", "--choose", "position"], "--choose: malformed choose option 'position'"),
])
def test_bad_arguments_are_named(args, words):
    assert words in _prompt_parameters(args)

"""The verifier pool's action names: what a verifier serves is what the dispatcher finds."""

import pytest

from s3_ros.verifier_actions import VERIFIER_ID, action_name, verifier_id_of


@pytest.mark.parametrize("verifier_id", ["verifier_1", "gpu_host_A", "v"])
def test_a_served_name_gives_back_its_id(verifier_id):
    assert VERIFIER_ID.fullmatch(verifier_id)
    assert action_name(verifier_id) == f"/s3/verifiers/{verifier_id}/verify"
    assert verifier_id_of(action_name(verifier_id)) == verifier_id


@pytest.mark.parametrize("name", [
    "/s3/verifiers/1st/verify",          # an id must start with a letter
    "/s3/verifiers/a-b/verify",          # one name segment of letters, digits and _
    "/s3/verifiers/a/b/verify",
    "/s3/verifiers/verifier_1/verify/_action/status",
    "/s3/execute",
    "/s3/verifiers//verify",
])
def test_other_names_are_not_verifiers(name):
    assert verifier_id_of(name) is None

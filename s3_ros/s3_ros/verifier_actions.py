"""Names of the verifier pool's actions: each verifier serves ``/s3/verifiers/<id>/verify``.

The verifier node serves it; the dispatcher and ``./s3 eval --graph`` find verifiers by it.
"""

from __future__ import annotations

import re

ACTION_TYPE = "s3_msgs/action/VerifyReference"
"""The action's type as the ROS graph lists it."""
VERIFIER_ID = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
"""What a verifier id may be: it is one segment of the action's name."""
_ACTION = re.compile(rf"^/s3/verifiers/({VERIFIER_ID.pattern})/verify$")


def action_name(verifier_id: str) -> str:
    """The action a verifier serves: /s3/verifiers/<verifier_id>/verify."""
    return f"/s3/verifiers/{verifier_id}/verify"


def verifier_id_of(action: str) -> str | None:
    """The verifier id in a verifier action's name, or None for any other name."""
    match = _ACTION.match(action)
    return match.group(1) if match else None

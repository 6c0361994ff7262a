"""The trained holosoma locomotion policy through the bridge on the simulated G1 over DDS: the
real-weight path through LowState and LowCmd. The bridge (policy ``holosoma_loco``) arms, walks
a short verified clip whose pelvis moves forward at 0.5 m/s, and the simulated robot ends
standing, ahead of where it started."""

import pytest

from conftest import ROOT  # noqa: F401  (sets the ROS domain)
from s3.assets import HOLOSOMA_G1_FILES, holosoma_asset_dir

rclpy = pytest.importorskip("rclpy")
if any(not (holosoma_asset_dir() / f).is_file() for f in HOLOSOMA_G1_FILES):
    pytest.skip(f"holosoma policies not in the cache ({holosoma_asset_dir()}); run ./s3 setup "
                "to fetch them", allow_module_level=True)

from s3_msgs.msg import BridgeState, RequestStatus  # noqa: E402

from test_bridge_graph import bridge_graph  # noqa: E402

WALK_SECONDS = 4.0
SPEED = 0.5


@pytest.fixture(scope="module")
def graph():
    yield from bridge_graph("holosoma_loco")


def test_trained_locomotion_walks_a_clip_through_the_bridge(graph):
    from s3.g1_model import load_g1
    from s3.policies.holosoma_loco import velocity_reference
    assert graph.states[-1].policy == "holosoma_loco", graph.explain()
    graph.arm()
    assert graph.standing(), graph.explain("not standing after arming")
    start = graph.base[-1].pose.pose.position
    ref = velocity_reference(SPEED, 0.0, 0.0, WALK_SECONDS, load_g1().nominal_pelvis_height)
    # The clip starts where the robot stands: the bridge anchors it there.
    graph.send_clip(ref, "walk-1", policy="holosoma_loco", prompt="walk forward")
    graph.wait_execution("walk-1", RequestStatus.EXECUTING, timeout=20)
    done = graph.wait_execution("walk-1", RequestStatus.DONE,
                                timeout=3.0 + WALK_SECONDS + 2.0 + 30.0)
    assert "standing" in done.message, graph.explain()
    graph.spin(0.5)
    assert graph.states[-1].state == BridgeState.ARMED, graph.explain("not ARMED after DONE")
    assert graph.standing(), graph.explain("not standing after the walk")
    end = graph.base[-1].pose.pose.position
    # The reference walks 2 m; the policy makes about 0.4 m/s in S3's sim (benchmark).
    travel = ((end.x - start.x) ** 2 + (end.y - start.y) ** 2) ** 0.5
    print(f"walked {travel:.2f} m through the bridge ({SPEED * WALK_SECONDS:.1f} m asked)")
    assert travel > 1.0, graph.explain(f"walked only {travel:.2f} m")

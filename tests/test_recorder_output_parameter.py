"""The recorder names the folder it records to in its ``output`` parameter, also when it chose
the folder itself: the console reads it there to show the recording and replay it."""

import pytest

from s3.launcher import NodeSpec

rclpy = pytest.importorskip("rclpy")
from rcl_interfaces.srv import GetParameters  # noqa: E402
from ros_graph import running  # noqa: E402


def test_a_chosen_folder_is_in_the_output_parameter(tmp_path):
    spec = NodeSpec(name="recorder", command=["recorder"], package="s3_recorder",
                    env={"S3_ROOT": str(tmp_path)})
    with running([spec], "recorder_output_client") as (node, out):
        client = node.create_client(GetParameters, "/recorder/get_parameters")
        assert client.wait_for_service(timeout_sec=30)
        future = client.call_async(GetParameters.Request(names=["output"]))
        rclpy.spin_until_future_complete(node, future, timeout_sec=30)
        output = future.result().values[0].string_value
    assert output.startswith(str(tmp_path / "out" / "recordings" / "s3_")), out.getvalue()
    assert (tmp_path / "out" / "recordings").is_dir()

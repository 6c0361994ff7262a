"""Echo process for interface tests: republishes /s3test/in/<Type> on /s3test/out/<Type>.

Argument: message type names (``pkg/msg/Name``). Also serves the s3_msgs SetArmed service
(echoes ``arm`` into ``armed``) and the ExecutePrompt action (one feedback, then a result
carrying the goal's request id and text). Prints S3_READY once everything is created.
"""

import sys

import rclpy
from rclpy.action import ActionServer
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from ros_fill import message_class  # noqa: E402

from s3_msgs.action import ExecutePrompt  # noqa: E402
from s3_msgs.msg import RequestStatus  # noqa: E402
from s3_msgs.srv import SetArmed  # noqa: E402


def topic(kind, type_name):
    return f"/s3test/{kind}/" + type_name.replace("/", "_")


def main():
    rclpy.init()
    node = rclpy.create_node("s3_echo")
    qos = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
    keep = []
    for type_name in sys.argv[1:]:
        cls = message_class(type_name)
        pub = node.create_publisher(cls, topic("out", type_name), qos)
        keep.append(node.create_subscription(cls, topic("in", type_name),
                                             lambda m, p=pub: p.publish(m), qos))
        keep.append(pub)

    def on_arm(req, resp):
        resp.success, resp.armed, resp.message = True, req.arm, f"armed={req.arm}"
        return resp

    node.create_service(SetArmed, "/s3test/set_armed", on_arm)

    def execute(goal_handle):
        fb = ExecutePrompt.Feedback()
        fb.status.request_id = goal_handle.request.request.request_id
        fb.status.state = RequestStatus.GENERATING
        goal_handle.publish_feedback(fb)
        goal_handle.succeed()
        result = ExecutePrompt.Result()
        result.request_id = goal_handle.request.request.request_id
        result.state = RequestStatus.DONE
        result.message = goal_handle.request.request.text
        return result

    ActionServer(node, ExecutePrompt, "/s3test/execute", execute)
    print("S3_READY echo", flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()

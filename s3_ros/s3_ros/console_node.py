"""console: the operator console's process: a ROS node that talks to the graph through its
public interfaces only, and the web page (``s3.console_server``) that shows it.

    python -m s3_ros.console_node [--host 127.0.0.1] [--port 8080] [--token T]

Interfaces used: the ``/s3/execute`` action (goals, feedback, results), ``/s3/bridge/state``,
the services ``/s3/bridge/arm`` and ``/s3/bridge/estop``, ``/s3/references`` and
``/s3/outcomes`` (for the 3D view), and the parameter services of the recorder and the selector
(the MCAP folder and the session folder) and of the dispatcher (``publish_trajectory`` is set,
so outcomes carry the simulated trajectory the 3D view plays). So it works against a graph on
another host of the same ROS domain. Bound to an address other than loopback it asks for a
token on every request (``s3.console_access``); it prints the page's address.

The 3D view (``s3.console_view``, a viser server on ``--view-port``) listens on loopback only,
whatever the console's address: the page reaches it through the console's server (``/view``,
``s3.console_server``), behind the same token check.
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import sys
import threading
import time
from collections import OrderedDict, deque
from pathlib import Path

import rclpy
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.action import ActionClient
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from s3_msgs.action import ExecutePrompt
from s3_msgs.msg import BridgeState, Option, PromptRequest, RobotReference, RolloutOutcome
from s3_msgs.srv import SetArmed
from std_srvs.srv import Trigger

from s3.console_access import Access
from s3.console_queue import BRIDGE_STATES, ConsoleInputError, ConsoleQueue, RequestView
from s3.console_replay import ReplayWatch, replay_summary
from s3.console_server import page_url, run_server
from s3.launcher import READY_MARKER

from s3_ros.convert import outcome_from_message, reference_from_message
from s3_ros.node_runner import LATCHED, RELIABLE

SERVICE_WAIT_S = 2.0
"""How long an operator command waits for its service to appear before it is reported absent."""
SELECTOR_WAIT_S = 30.0
"""How long a request waits for the /s3/execute server to be discovered before it is refused:
right after ./s3 up starts, discovery on a loaded host takes seconds."""
OUTBOX_PERIOD_S = 0.1
"""How often requests waiting for the selector are looked at."""
PARAMETER_SOURCES = {"mcap": ("recorder", "output"), "session_dir": ("selector", "session_dir")}
"""What the page shows of the session, read from these nodes' parameters."""
KEPT_REQUESTS = 20
"""Requests whose references and rollouts the 3D view keeps (older ones are dropped)."""
REPLAY_PERIOD_S = 2.0
"""How often the recording is read again while an ended execution is not in the report (the
recorder flushes every second)."""


class ConsoleNode(Node):
    def __init__(self, queue: ConsoleQueue, view=None) -> None:
        super().__init__("console")
        self.queue = queue
        self.view = view
        # request id -> {(candidate, retargeter): RobotReference / Trajectory of its
        # rollout}, for the 3D view
        self.references: OrderedDict[str, dict] = OrderedDict()
        self.rollouts: OrderedDict[str, dict] = OrderedDict()
        self.trajectories_asked = False
        self.dispatcher_params = self.create_client(SetParameters, "/dispatcher/set_parameters")
        if view is not None:
            self.create_subscription(RobotReference, "/s3/references", self.on_reference,
                                     RELIABLE)
            self.create_subscription(RolloutOutcome, "/s3/outcomes", self.on_outcome, RELIABLE)
        self.action = ActionClient(self, ExecutePrompt, "/s3/execute")
        self.arm_client = self.create_client(SetArmed, "/s3/bridge/arm")
        self.estop_client = self.create_client(Trigger, "/s3/bridge/estop")
        self.create_subscription(BridgeState, "/s3/bridge/state", self.on_bridge_state, LATCHED)
        self.info: dict[str, str] = {}
        self.param_clients = {key: self.create_client(GetParameters, f"/{node}/get_parameters")
                              for key, (node, _) in PARAMETER_SOURCES.items()}
        self.create_timer(1.0, self.ask_session_info)
        self.replay_watch = ReplayWatch()
        self.replay_lock = threading.Lock()
        self.replaying = False
        self.create_timer(REPLAY_PERIOD_S, self.replay_if_due)
        # (request, when it was handed over): sent from the executor's thread, which owns the
        # action client, once the server is discovered
        self.outbox: deque[tuple[RequestView, float]] = deque()
        self.outbox_lock = threading.Lock()
        self.create_timer(OUTBOX_PERIOD_S, self.flush_outbox)

    # --- what the graph tells ------------------------------------------------------------

    def on_bridge_state(self, msg: BridgeState) -> None:
        self.queue.on_bridge(state=BRIDGE_STATES.get(msg.state, str(msg.state)),
                             reason=msg.reason, estop_latched=msg.estop_latched,
                             robot=msg.robot, policy=msg.policy, request_id=msg.request_id,
                             lowstate_age=float(msg.lowstate_age),
                             max_motor_temperature=float(msg.max_motor_temperature),
                             supply_voltage=float(msg.supply_voltage),
                             commands_sent=int(msg.commands_sent),
                             clips_refused=int(msg.clips_refused))

    def on_reference(self, msg: RobotReference) -> None:
        self._keep(self.references, msg.request_id, (int(msg.candidate_index), msg.retargeter),
                   reference_from_message(msg))

    def on_outcome(self, msg: RolloutOutcome) -> None:
        from s3.console_view import Trajectory
        o = outcome_from_message(msg)
        if o.achieved_q is not None:
            self._keep(self.rollouts, o.request_id, o.key,
                       Trajectory(o.achieved_q, o.achieved_base_pos, o.achieved_base_quat, o.fps))

    @staticmethod
    def _keep(store: OrderedDict, request_id: str, key: tuple[int, str], traj) -> None:
        store.setdefault(request_id, {})[key] = traj
        store.move_to_end(request_id)
        while len(store) > KEPT_REQUESTS:
            store.popitem(last=False)

    def show(self, request_id: str, candidate: int, retargeter: str) -> str:
        """Put one candidate in the 3D view; ConsoleInputError when it cannot be shown."""
        if self.view is None:
            raise ConsoleInputError("this console runs without a 3D view")
        key = (candidate, retargeter)
        ref = self.references.get(request_id, {}).get(key)
        if ref is None:
            raise ConsoleInputError(f"no reference of candidate {candidate} / {retargeter} of "
                                    f"request {request_id[:40]} was received")
        sim = self.rollouts.get(request_id, {}).get(key)
        from s3.console_view import executed_reference
        self.view.show(f"{request_id} candidate {candidate} / {retargeter}",
                       executed_reference(ref, self.view.g1), sim)
        return (f"showing candidate {candidate} / {retargeter}"
                + ("" if sim is not None else " (no simulated trajectory was carried)"))

    def ask_trajectories(self) -> None:
        """Ask the dispatcher to have outcomes carry the simulated trajectory (once)."""
        if self.trajectories_asked or self.view is None or not self.dispatcher_params.service_is_ready():
            return
        self.trajectories_asked = True
        value = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=True)
        self.dispatcher_params.call_async(SetParameters.Request(
            parameters=[Parameter(name="publish_trajectory", value=value)]))

    def ask_session_info(self) -> None:
        self.ask_trajectories()
        for key, client in self.param_clients.items():
            if key in self.info or not client.service_is_ready():
                continue
            name = PARAMETER_SOURCES[key][1]
            future = client.call_async(GetParameters.Request(names=[name]))
            future.add_done_callback(lambda f, key=key: self._got_parameter(key, f))

    def replay_if_due(self) -> None:
        """Read the recording again (off this thread) while an ended execution is missing
        from the page's replay report."""
        log = self.info.get("mcap")
        with self.replay_lock:
            if self.replaying or not self.replay_watch.due or not log:
                return
            self.replaying = True

        def work() -> None:
            try:
                summary = replay_summary(Path(log))
            except Exception as exc:  # the report must not take the console down
                summary = {"log": log, "rows": [], "error": f"replay failed: {exc!r}"}
            with self.replay_lock:
                self.replay_watch.update(summary)
                self.replaying = False
            self.queue.set_replay(summary)

        threading.Thread(target=work, daemon=True).start()

    def _got_parameter(self, key: str, future) -> None:
        values = future.result().values if future.result() else []
        if values and values[0].string_value:
            self.info[key] = values[0].string_value
            self.queue.touch()

    def session_info(self) -> dict:
        info = dict(self.info)
        info["view"] = self.view is not None
        return info

    def view_port(self) -> int | None:
        return None if self.view is None else self.view.port

    # --- what the operator asks ------------------------------------------------------------

    def send(self, view: RequestView) -> None:
        """Hand ``view`` over to be sent as an /s3/execute goal (any thread, never blocks);
        progress and result go to the queue."""
        with self.outbox_lock:
            self.outbox.append((view, time.monotonic()))

    def flush_outbox(self) -> None:
        """Send the requests handed over, in order, once a selector serves /s3/execute; refuse
        those that waited :data:`SELECTOR_WAIT_S` for one."""
        with self.outbox_lock:
            if not self.outbox:
                return
            ready = self.action.server_is_ready()
            due = []
            # In arrival order: all of them once a server is there, else the expired head.
            while self.outbox and (ready or time.monotonic() - self.outbox[0][1] >= SELECTOR_WAIT_S):
                due.append(self.outbox.popleft()[0])
        for view in due:
            if ready:
                self._send_goal(view)
            else:
                self.queue.on_refused(view.request_id, f"no selector serves /s3/execute after "
                                      f"{SELECTOR_WAIT_S:g} s: is the graph running (./s3 up)?")

    def _send_goal(self, view: RequestView) -> None:
        goal = ExecutePrompt.Goal(request=PromptRequest(
            request_id=view.request_id, text=view.text, num_candidates=view.n, seed=view.seed,
            execute=view.execute, options=[Option(key=k, value=v) for k, v in view.options.items()]))

        def feedback(fb) -> None:
            s = fb.feedback.status
            self.queue.on_status(view.request_id, s.node, s.state, s.candidate_index, s.message)

        def accepted(future) -> None:
            handle = future.result()
            if not handle.accepted:
                self.queue.on_refused(view.request_id, "the selector refused the goal")
                return
            handle.get_result_async().add_done_callback(done)

        def done(future) -> None:
            r = future.result().result
            sel = r.selection
            chosen = (int(sel.chosen_index), sel.chosen_retargeter) if sel.has_choice else None
            self.queue.on_result(view.request_id, r.state, r.message,
                                 [outcome_from_message(m) for m in sel.outcomes], chosen,
                                 sel.reason, sel.criterion or "paper")
            if view.execute:
                with self.replay_lock:
                    self.replay_watch.ended(view.request_id)

        self.action.send_goal_async(goal, feedback_callback=feedback).add_done_callback(accepted)

    def set_armed(self, arm: bool) -> None:
        self._call(self.arm_client, SetArmed.Request(arm=arm), "arm" if arm else "disarm")

    def estop(self) -> None:
        self._call(self.estop_client, Trigger.Request(), "e-stop")

    def _call(self, client, request, action: str) -> None:
        if not client.wait_for_service(timeout_sec=SERVICE_WAIT_S):
            self.queue.note_operator(action, False, f"no bridge serves {client.srv_name}")
            return
        client.call_async(request).add_done_callback(
            lambda f: self.queue.note_operator(action, bool(f.result().success),
                                               f.result().message))


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="./s3 console", description="the operator console")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1; "
                   "any other asks for a token)")
    p.add_argument("--port", type=int, default=8080)
    p.add_argument("--view-port", type=int, default=8081, help="the 3D view's loopback port "
                   "(viser; the page reaches it through the console's port)")
    p.add_argument("--token", default=None, help="the token to ask for (default: a random one "
                   "when bound to another address than loopback)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args_all = sys.argv[1:] if argv is None else argv
    ros_args = rclpy.utilities.remove_ros_args(["console", *args_all])[1:]
    args = parse_args(ros_args)
    access = Access(args.host, args.token)
    # Ctrl-C and SIGTERM end the page's server (below), whatever this process inherited; the
    # node is destroyed after it, so rclpy's own handler (which would shut its context down
    # under the running server) is off.
    rclpy.init(args=["console", *args_all], signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.default_int_handler)
    queue = ConsoleQueue()
    from s3.console_view import CandidateView
    from s3.g1_model import load_g1
    view = CandidateView(load_g1(), host="127.0.0.1", port=args.view_port)
    node = ConsoleNode(queue, view)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    print(f"{READY_MARKER} console: {page_url(access, args.port)}", flush=True)
    try:
        asyncio.run(run_server(node, access, args.port))
    except KeyboardInterrupt:
        pass
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):  # a second Ctrl-C must not cut this short
            signal.signal(sig, signal.SIG_IGN)
        executor.shutdown()
        if view is not None:
            view.stop()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""bridge: the G1 low-level bridge, a ROS 2 managed (lifecycle) node.

Runs the deployment policy against live robot state on the verifier's timeline and turns it
into unitree_hg LowCmd at 500 Hz (``s3_bridge_g1.bridge_core`` does the work; this file converts
messages). Topics and services: /lowstate in, /lowcmd out (BEST_EFFORT depth 1, as the robot);
/s3/sim/base_state (nav_msgs/Odometry, sim only, BEST_EFFORT depth 1 as sim_g1 publishes it)
in for policies that read the floating base;
/s3/selection and /s3/clip in; /s3/bridge/state (BridgeState, latched, on every change and at
2 Hz) and /s3/execution (RequestStatus) out; services /s3/bridge/arm (s3_msgs/SetArmed),
/s3/bridge/estop (std_srvs/Trigger), /s3/bridge/cancel_clip (s3_msgs/CancelClip); it calls
/s3/sim/set_band (std_srvs/SetBool) to drop the sim's band once ARMED.

Lifecycle states -> bridge:
- unconfigured: no robot I/O, no policy loaded; BridgeState says DISARMED "unconfigured".
- configure: loads the G1 model and the policy (two instances: the live one and the one the
  preparation thread resets, see below), refuses a policy that needs the floating base against
  robot:=real (the transition fails with the reason), subscribes /lowstate,
  /s3/sim/base_state and /s3/clip, creates the /lowcmd publisher and the preparation thread.
  Safety state DISARMED.
- activate: the 500 Hz command loop starts (DISARMED: zero-torque commands once a LowState gave
  the mode_machine to copy); /s3/bridge/arm is accepted from now on.
- deactivate: disarm (a streaming clip ends FAILED), one zero-torque command, the loop stops.
  Like disarm, do it only with the robot supported.
- cleanup: releases the policy, model, subscriptions and publisher (back to unconfigured).
- shutdown: deactivate if active, then finalized.
Arming stays the explicit /s3/bridge/arm service (DISARMED -> ARMING blend -> ARMED), e-stop
latches damping until disarmed, in every lifecycle state that has the bridge configured.
BridgeState.state is the safety state's code (DISARMED 0, DAMPING 1, ARMED 2, STREAMING 3,
ARMING 4).

Nothing slow runs on the executor, so the 500 Hz LowCmd stream never pauses: decoding and
hashing a ClipStream, and every policy reset (a clip start, a cancel's blend back, the standing
reference after arming and after a clip; 10-100 ms each) run on one preparation thread, and
``BridgeCore`` swaps the prepared player in at a policy tick. The interpreter's thread switch
interval is lowered to 1 ms (``GIL_SWITCH_INTERVAL``) so that thread cannot hold the command
timer off for Python's default 5 ms.

Parameters: robot ("sim" | "real"), clock ("wall" | "robot"; default "" = "robot" with
robot:=sim, "wall" with robot:=real), policy (default "wbc"), sonic_model_dir, mjcf,
lowstate_timeout (s, 0.02), policy_timeout (s, 0.04), stream_timeout (s, 0.1),
base_state_timeout (s, 0.1: how old the sim's base state may be at a tick of wbc), arm_duration
(s, 2.0), allow_policy_mismatch_in_sim (false), release_sim_band (true), autostart (true:
configure and activate at start-up, for the launcher).

``clock`` says what paces the 50 Hz policy ticks (and the arming blend): "robot" ticks when
LowState.tick (ms of the robot's time) has advanced 20 ms, so the clip plays on the robot's
time exactly as the verifier simulated it even when the simulated G1 falls behind real time
under load; "wall" ticks every 20 ms of this machine's monotonic clock. The default for the
real G1 is "wall" because the unit of its LowState.tick is not documented (Unitree's
LowState.msg and /work/shared/research/g1.md give none); sim_g1's tick is ms of simulated time.
The watchdogs run on the wall clock with either.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.signals import SignalHandlerOptions
from s3_msgs.msg import BridgeState, ClipStream, RequestStatus, Selection
from s3_msgs.srv import CancelClip, SetArmed
from std_srvs.srv import SetBool, Trigger
from unitree_hg.msg import LowCmd, LowState

from s3.errors import S3Error
from s3.g1_model import G1ModelConfig, load_g1
from s3.launcher import READY_MARKER
from s3.policies.registry import make_policy
from s3.robot_reference import reference_hash
from s3.safety.inputs import ClipClaim, SelectionChoice
from s3.safety.limits import COMMAND_DT, damping_commands, zero_torque_commands
from s3.safety.state_machine import State
from s3.safety.watchdog import WatchdogConfig

from s3_ros.convert import (clip_stream_from_message, commands_to_lowcmd,
                            lowstate_expected_crc, lowstate_to_state, odometry_to_base_state,
                            selection_from_message, sign_lowcmd)
from s3_ros.node_runner import LATCHED, RELIABLE
from s3_ros.node_runner import ROBOT as ROBOT_QOS
from s3_ros.node_runner import SELECTION as SELECTION_QOS
from s3_bridge_g1.bridge_core import (BridgeConfig, BridgeCore, clock_refusal, default_clock,
                                      policy_refusal)

_STATUS = {"EXECUTING": RequestStatus.EXECUTING, "DONE": RequestStatus.DONE,
           "FAILED": RequestStatus.FAILED, "CANCELLED": RequestStatus.CANCELLED}
_STATE_CODE = {State.DISARMED: BridgeState.DISARMED, State.DAMPING: BridgeState.DAMPING,
               State.ARMING: BridgeState.ARMING,
               State.ARMED: BridgeState.ARMED, State.STREAMING: BridgeState.STREAMING}
GIL_SWITCH_INTERVAL = 0.001
"""s, how long the preparation thread may hold the GIL before the command timer gets it."""
CLIP_SELECTION_WAIT = 1.0
"""s a clip waits for its request's Selection (published before it, on another topic)."""
SELECTIONS_KEPT = 100


class BridgeNode(LifecycleNode):
    def __init__(self) -> None:
        super().__init__("bridge")
        p = self.declare_parameter
        self.robot = str(p("robot", "sim").value)
        self.clock_param = str(p("clock", "").value)
        self.policy_name = str(p("policy", "wbc").value)
        self.sonic_model_dir = str(p("sonic_model_dir", "").value)
        self.mjcf = str(p("mjcf", "").value)
        self.watchdog = WatchdogConfig(
            lowstate_timeout=float(p("lowstate_timeout", 0.02).value),
            policy_timeout=float(p("policy_timeout", 0.04).value),
            stream_timeout=float(p("stream_timeout", 0.1).value))
        self.base_state_timeout = float(p("base_state_timeout", 0.1).value)
        self.arm_duration = float(p("arm_duration", 2.0).value)
        self.allow_mismatch = bool(p("allow_policy_mismatch_in_sim", False).value)
        self.release_band = bool(p("release_sim_band", True).value)
        self.autostart = bool(p("autostart", True).value)
        self.core: BridgeCore | None = None
        self.active = False
        self.unconfigured_reason = "unconfigured"
        self.selections: dict[str, SelectionChoice] = {}
        self.pending_clips: list[tuple[float, ClipStream]] = []
        self.decoding: list[tuple[Future, ClipStream]] = []  # clips decoded off the executor
        self.worker: ThreadPoolExecutor | None = None
        self.mode_machine: int | None = None
        self.mode_pr = 0
        self.lowstates_bad_crc = 0
        self._last_warning: dict[str, float] = {}
        self._timer = None
        self._robot_io: list = []
        self.lowcmd_pub = None
        # Always served: state, execution, operator services (e-stop works in every state).
        self.state_pub = self.create_publisher(BridgeState, "/s3/bridge/state", LATCHED)
        self.exec_pub = self.create_publisher(RequestStatus, "/s3/execution", RELIABLE)
        self.create_subscription(Selection, "/s3/selection", self.on_selection, SELECTION_QOS)
        self.create_service(SetArmed, "/s3/bridge/arm", self.on_arm)
        self.create_service(Trigger, "/s3/bridge/estop", self.on_estop)
        self.create_service(CancelClip, "/s3/bridge/cancel_clip", self.on_cancel)
        self.band_client = self.create_client(SetBool, "/s3/sim/set_band")
        self.create_timer(0.5, self.publish_state)
        self.publish_state()

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        refusal = policy_refusal(None, self.robot) or clock_refusal(self.clock_param)
        try:
            if not refusal:
                g1 = load_g1(G1ModelConfig(mjcf=self.mjcf or None))
                policy = make_policy(self.policy_name, self.sonic_model_dir, g1=g1)
                refusal = policy_refusal(policy, self.robot)
                # Policies keep per-robot state: the preparation thread resets its own.
                spare = None if refusal else make_policy(self.policy_name,
                                                         self.sonic_model_dir, g1=g1)
        except S3Error as exc:
            refusal = f"policy {self.policy_name!r} unavailable: {exc}"
        if refusal:
            self.unconfigured_reason = f"configure refused: {refusal}"
            self.get_logger().error(self.unconfigured_reason)
            self.publish_state()
            return TransitionCallbackReturn.FAILURE
        clock = self.clock_param or default_clock(self.robot)
        config = BridgeConfig(robot=self.robot, clock=clock, arm_duration=self.arm_duration,
                              watchdog=self.watchdog,
                              base_state_timeout=self.base_state_timeout,
                              allow_policy_mismatch=self.allow_mismatch)
        self.worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="bridge-prepare")
        self.core = BridgeCore(policy, g1, config, spare_policy=spare,
                               prepare=self.worker.submit)
        self.lowcmd_pub = self.create_publisher(LowCmd, "lowcmd", ROBOT_QOS)
        self._robot_io = [
            self.create_subscription(LowState, "lowstate", self.on_lowstate, ROBOT_QOS),
            self.create_subscription(Odometry, "/s3/sim/base_state", self.on_base_state,
                                     ROBOT_QOS),
            self.create_subscription(ClipStream, "/s3/clip", self.on_clip, RELIABLE)]
        mismatch = ", POLICY MISMATCH ALLOWED IN SIM" if self.allow_mismatch else ""
        self.get_logger().info(f"configured: robot {self.robot}, policy {self.policy_name}, "
                               f"policy paced by the {clock} clock, "
                               f"LowState timeout {self.watchdog.lowstate_timeout * 1e3:.0f} ms"
                               f"{mismatch}")
        self.publish_state()
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._timer = self.create_timer(COMMAND_DT, self.on_command_tick)
        self.active = True
        self.get_logger().info("active: sending LowCmd at 500 Hz (DISARMED, zero torque); "
                               "arm with /s3/bridge/arm")
        self.publish_state()
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_loop("deactivated")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        for sub in self._robot_io:
            self.destroy_subscription(sub)
        self._robot_io = []
        self.pending_clips = []
        if self.lowcmd_pub is not None:
            self.destroy_publisher(self.lowcmd_pub)
            self.lowcmd_pub = None
        self.core = None
        self._stop_worker()
        self.unconfigured_reason = "cleaned up (unconfigured)"
        self.publish_state()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_loop("shutdown")
        self._stop_worker()
        return TransitionCallbackReturn.SUCCESS

    def _stop_worker(self) -> None:
        if self.worker is not None:
            self.worker.shutdown(wait=False, cancel_futures=True)
            self.worker = None
        self.decoding = []

    def _stop_loop(self, why: str) -> None:
        if self.core is not None and self.core.state != State.DISARMED:
            self.core.disarm()
        if self._timer is not None:
            self._send(zero_torque_commands(None if self.core is None or self.core.lowstate is None
                                            else self.core.lowstate.q))
            self.destroy_timer(self._timer)
            self._timer = None
        self.active = False
        self.drain()
        self.get_logger().info(f"{why}: disarmed, command loop stopped")

    def stop(self) -> None:
        """Process exit: the last command the robot holds is damping if it was powered."""
        if self.core is not None and self._timer is not None and self.core.state != State.DISARMED:
            q = None if self.core.lowstate is None else self.core.lowstate.q
            try:
                self._send(damping_commands(q))
                self.get_logger().warning("exiting while powered: sent a damping command")
            except Exception as exc:  # the context may already be gone
                print(f"bridge: could not send the final damping command: {exc}",
                      file=sys.stderr, flush=True)

    # ------------------------------------------------------------------ robot side
    def on_lowstate(self, msg: LowState) -> None:
        now = time.monotonic()
        expected = lowstate_expected_crc(msg)
        if msg.crc != expected:
            self.lowstates_bad_crc += 1
            self.core.lowstates_refused += 1
            why = f"LowState CRC 0x{msg.crc:08x} != 0x{expected:08x}"
            self._warn("crc", f"refused LowState #{self.core.lowstates_refused}: {why}")
            self.core.bad_lowstate(why)
            self.drain()
            return
        problem = self.core.on_lowstate(lowstate_to_state(msg), now)
        if problem:
            self._warn("lowstate", f"refused LowState #{self.core.lowstates_refused}: {problem}")
        else:
            self.mode_machine, self.mode_pr = int(msg.mode_machine), int(msg.mode_pr)
        self.drain()

    def on_base_state(self, msg: Odometry) -> None:
        problem = self.core.on_base_state(odometry_to_base_state(msg), time.monotonic())
        if problem:
            self._warn("base_state", f"refused base state: {problem}")

    def on_command_tick(self) -> None:
        now = time.monotonic()
        self._send(self.core.command_tick(now))  # first: nothing delays the command
        self._expire_pending(now)
        self._offer_decoded()
        self.drain()

    def _send(self, commands) -> None:
        if self.lowcmd_pub is None or self.mode_machine is None:
            return  # no LowState yet: no mode_machine to copy, nobody to command
        msg = commands_to_lowcmd(commands, self.mode_machine)
        if msg.mode_pr != self.mode_pr:
            msg.mode_pr = self.mode_pr
            sign_lowcmd(msg)
        self.lowcmd_pub.publish(msg)

    # ------------------------------------------------------------------ clips
    def on_selection(self, msg: Selection) -> None:
        try:
            result = selection_from_message(msg)
            chosen, reason = result.chosen, result.reason
        except (ValueError, TypeError) as exc:  # kept: a clip of it is refused with this reason
            self._warn("selection", f"malformed Selection for {msg.request_id!r}: {exc}")
            chosen, reason = None, f"{msg.reason}; malformed: {exc}"
        self.selections[msg.request_id] = SelectionChoice(
            request_id=msg.request_id, has_choice=bool(msg.has_choice),
            chosen_index=int(msg.chosen_index), chosen_retargeter=msg.chosen_retargeter,
            chosen_reference_hash=msg.chosen_reference_hash, reason=reason, outcome=chosen)
        while len(self.selections) > SELECTIONS_KEPT:
            self.selections.pop(next(iter(self.selections)))
        waiting = [c for c in self.pending_clips if c[1].request_id == msg.request_id]
        for item in waiting:
            self.pending_clips.remove(item)
            self.offer(item[1])

    def on_clip(self, msg: ClipStream) -> None:
        if self.core is None:
            return
        if msg.request_id not in self.selections:
            self.pending_clips.append((time.monotonic() + CLIP_SELECTION_WAIT, msg))
            return
        self.offer(msg)

    def _expire_pending(self, now: float) -> None:
        for item in [c for c in self.pending_clips if c[0] < now]:
            self.pending_clips.remove(item)
            self.offer(item[1])

    def offer(self, msg: ClipStream) -> None:
        """Decode and hash the clip on the preparation thread; ``_offer_decoded`` offers it."""
        if self.core is None or self.worker is None:
            return
        self.decoding.append((self.worker.submit(_decode_clip, msg), msg))

    def _offer_decoded(self) -> None:
        while self.decoding and self.decoding[0][0].done():  # in arrival order
            future, msg = self.decoding.pop(0)
            try:
                ref, content_hash, malformed = future.result()
            except Exception as exc:  # a converter bug refuses the clip, never kills the loop
                ref, content_hash, malformed = None, "", f"{exc.__class__.__name__}: {exc}"
            self._offer_to_core(msg, ref, content_hash, malformed)

    def _offer_to_core(self, msg: ClipStream, ref, content_hash: str, malformed: str) -> None:
        claim = ClipClaim(request_id=msg.request_id, candidate_index=int(msg.candidate_index),
                          retargeter=msg.retargeter, policy=msg.policy,
                          verified=bool(msg.verified), reference_hash=msg.reference_hash,
                          gate=int(msg.gate))
        self.core.offer_clip(claim, ref, content_hash, self.selections.get(msg.request_id),
                             float(msg.blend_in_duration), float(msg.blend_out_duration),
                             time.monotonic(), malformed)
        self.drain()

    # ------------------------------------------------------------------ services
    def on_arm(self, request: SetArmed.Request, response: SetArmed.Response) -> SetArmed.Response:
        if self.core is None or not self.active:
            response.success, response.armed = False, False
            response.message = f"the bridge is not active ({self.unconfigured_reason})" \
                if self.core is None else "the bridge is configured but not active"
            return response
        if request.arm:
            ok, message = self.core.arm(time.monotonic())
        else:
            ok, message = self.core.disarm()
        self.drain()
        response.success, response.message = ok, message
        response.armed = self.core.state in (State.ARMING, State.ARMED, State.STREAMING)
        return response

    def on_estop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.core is None:
            response.success, response.message = False, "the bridge is not configured"
            return response
        t = self.core.estop("e-stop service")
        if self._timer is not None:
            self.on_command_tick()  # the damping command goes out now, not at the next tick
        response.success = self.core.state == State.DAMPING
        response.message = t.reason
        return response

    def on_cancel(self, request: CancelClip.Request,
                  response: CancelClip.Response) -> CancelClip.Response:
        if self.core is None:
            response.success, response.message = False, "the bridge is not configured"
            return response
        response.success, response.message = self.core.cancel(request.request_id)
        self.drain()
        return response

    # ------------------------------------------------------------------ publishing
    def drain(self) -> None:
        if self.core is None:
            return
        notices, self.core.notices = self.core.notices, []
        for n in notices:
            if n.kind == "state":
                self.get_logger().info(f"{n.transition.before.name} -> "
                                       f"{n.transition.after.name}: {n.message}")
                self.publish_state()
            elif n.kind == "execution":
                self.publish_execution(n.request_id, n.status, n.message)
            elif n.kind == "armed":
                self.release_sim_band()
            else:
                self._log(n.level, n.message)

    def publish_execution(self, request_id: str, status: str, message: str) -> None:
        msg = RequestStatus(request_id=request_id, state=_STATUS[status], node=self.get_name(),
                            candidate_index=-1, message=message[:500],
                            progress=1.0 if status != "EXECUTING" else 0.0)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.exec_pub.publish(msg)
        self._log("warning" if status == "FAILED" else "info",
                  f"execution {request_id!r} {status}: {message}")

    def publish_state(self) -> None:
        msg = BridgeState(robot=self.robot, policy=self.policy_name)
        msg.header.stamp = self.get_clock().now().to_msg()
        core = self.core
        if core is None:
            msg.state, msg.reason, msg.lowstate_age = BridgeState.DISARMED, \
                self.unconfigured_reason, -1.0
            msg.max_motor_temperature = msg.supply_voltage = float("nan")
        else:
            msg.state = _STATE_CODE[core.state]
            msg.reason = core.sm.reason[:500] if self.active else \
                f"configured, not active; {core.sm.reason}"[:500]
            msg.estop_latched = core.sm.latched
            msg.request_id = core.request_id
            msg.lowstate_age = float(core.lowstate_age(time.monotonic()))
            msg.max_motor_temperature, msg.supply_voltage = core.motor_health()
            msg.commands_sent = core.commands_sent
            msg.clips_refused = core.clips_refused
        self.state_pub.publish(msg)

    def release_sim_band(self) -> None:
        if self.robot != "sim" or not self.release_band:
            return
        if not self.band_client.service_is_ready():
            self.get_logger().warning("no /s3/sim/set_band service: the sim's band stays as it "
                                      "is (the policy holds the stance either way)")
            return
        self.band_client.call_async(SetBool.Request(data=False))
        self.get_logger().info("ARMED at the stance: released the sim's elastic band")

    def _log(self, level: str, message: str) -> None:
        # rclpy fixes a call site's severity on first use: one call site per level.
        if level == "error":
            self.get_logger().error(message)
        elif level == "warning":
            self.get_logger().warning(message)
        else:
            self.get_logger().info(message)

    def _warn(self, kind: str, message: str) -> None:
        now = time.monotonic()  # throttled per kind, so one flood does not hide another fault
        if now - self._last_warning.get(kind, -1e9) >= 1.0:
            self._last_warning[kind] = now
            self.get_logger().warning(message)


def _decode_clip(msg: ClipStream) -> tuple:
    """(reference or None, content hash, why malformed or ''); runs on the preparation thread."""
    try:
        ref = clip_stream_from_message(msg)
        return ref, reference_hash(ref), ""
    except ValueError as exc:
        return None, "", str(exc)


_STOP_REQUESTED = threading.Event()
"""Set by ``_interrupt``: Ctrl-C or SIGTERM asked the process to stop."""


def _interrupt(signum, frame) -> None:
    _STOP_REQUESTED.set()
    raise KeyboardInterrupt


def _spin(executor: SingleThreadedExecutor) -> None:
    """Spin until Ctrl-C / SIGTERM or an external shutdown. ``_interrupt`` raises in whatever
    Python code runs when the signal lands; inside rclpy's C++ message conversion (a
    subscription's ``take_message``) pybind11 turns that into a RuntimeError, which after a
    stop request is the same stop (it left a traceback at the demo's shutdown)."""
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        if not _STOP_REQUESTED.is_set():
            raise


def main(args: list[str] | None = None) -> int:
    """Build the node, bring it to active when ``autostart`` (configure failing is logged and
    the node serves on unconfigured), print the launcher's ready line, spin."""
    # rclpy's own SIGINT handler would invalidate the context before ``stop`` can send the last
    # (damping) command; Ctrl-C and SIGTERM end the spin as KeyboardInterrupt instead.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    sys.setswitchinterval(GIL_SWITCH_INTERVAL)
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGINT, _interrupt)
    node = BridgeNode()
    if node.autostart:
        if node.trigger_configure() == TransitionCallbackReturn.SUCCESS:
            node.trigger_activate()
    print(f"{READY_MARKER} bridge", flush=True)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        _spin(executor)
    finally:
        node.stop()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

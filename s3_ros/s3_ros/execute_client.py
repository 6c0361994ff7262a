"""execute: send one prompt through the /s3/execute action and report how it ended.

    execute --ros-args -p text:="a person waves" -p num_candidates:=4 -p execute:=true -p arm:=true

With ``arm`` it first arms the G1 bridge (/s3/bridge/arm) and waits until it holds the stance.
With ``wait`` (default) it shows the request's progress (a bar on a terminal, every status
otherwise; ``progress: lines`` forces the latter), then the candidate table and the selection,
writes them as JSON to ``out_json`` when given, and exits 0 when the request ended DONE, 1
otherwise (FAILED, CANCELLED, or nothing within ``timeout`` seconds). Without ``wait`` it exits
0 once the selector accepted the goal (the request goes on), printing its id.
"""

from __future__ import annotations

import json
import math
import sys
import time
import uuid
from dataclasses import asdict
from pathlib import Path

import rclpy
from rclpy.action import ActionClient
from rclpy.node import Node
from s3_msgs.action import ExecutePrompt
from s3_msgs.msg import BridgeState, Option, PromptRequest, RequestStatus
from s3_msgs.srv import SetArmed

from s3.bounds import PROMPT_INT32, text_problem
from s3.launcher import READY_MARKER
from s3.outcome_table import format_choices, format_outcome_table
from s3.request_progress import RequestProgress

from s3_ros.convert import outcome_from_message
from s3_ros.node_runner import LATCHED

STATE_NAMES = {v: k for k, v in vars(RequestStatus).items()
               if k.isupper() and isinstance(v, int)}
BRIDGE_STATE_NAMES = {v: k for k, v in vars(BridgeState).items()
                      if k.isupper() and isinstance(v, int)}


class ExecuteClient(Node):
    def __init__(self) -> None:
        super().__init__("execute")
        self.text = str(self.declare_parameter("text", "a person waves").value)
        self.n = int(self.declare_parameter("num_candidates", 4).value)
        self.seed = int(self.declare_parameter("seed", 0).value)
        self.execute = bool(self.declare_parameter("execute", True).value)
        self.arm = bool(self.declare_parameter("arm", False).value)
        self.wait = bool(self.declare_parameter("wait", True).value)
        self.arm_retries = int(self.declare_parameter("arm_retries", 0).value)
        self.bar = (str(self.declare_parameter("progress", "auto").value) == "auto"
                    and sys.stdout.isatty())
        self.timeout = float(self.declare_parameter("timeout", 300.0).value)
        self.request_id = str(self.declare_parameter("request_id", "").value) or uuid.uuid4().hex[:12]
        out = str(self.declare_parameter("out_json", "").value)
        self.out_json = Path(out) if out else None
        self.options = [Option(key=k, value=v) for k, v in
                        (kv.split("=", 1) for kv in self.declare_parameter(
                            "options", [""]).value if "=" in kv)]
        self.action = ActionClient(self, ExecutePrompt, "/s3/execute")
        self.arm_client = self.create_client(SetArmed, "/s3/bridge/arm")
        self.bridge_state: BridgeState | None = None
        self.create_subscription(BridgeState, "/s3/bridge/state", self.on_bridge_state, LATCHED)

    def on_bridge_state(self, msg: BridgeState) -> None:
        self.bridge_state = msg

    def spin_until(self, predicate, deadline: float) -> bool:
        while not predicate():
            if time.monotonic() > deadline:
                return False
            rclpy.spin_once(self, timeout_sec=0.05)
        return True

    def arm_bridge(self, deadline: float) -> str:
        """'' once the bridge is ARMED, else why not. Up to ``arm_retries`` more times, a
        fault latched while arming is cleared (disarm) and arming tried again, each reason
        printed: for a simulated session on a shared host, where a start-up hiccup of the
        simulated robot can trip the watchdog. On a real robot leave it at 0."""
        if not self.arm_client.wait_for_service(timeout_sec=max(0.0, deadline - time.monotonic())):
            return "no G1 bridge serves /s3/bridge/arm"
        for attempt in range(self.arm_retries + 1):
            if attempt:
                print(f"bridge: {self.bridge_state.reason}; disarming and arming again "
                      f"({attempt} of {self.arm_retries})", flush=True)
                problem = self.call_arm(False, deadline)
                if problem:
                    return problem
            # Arm on a fresh LowState only: the bridge refuses otherwise.
            self.spin_until(lambda: self.bridge_state is not None
                            and 0.0 <= self.bridge_state.lowstate_age < 0.05, deadline)
            problem = self.call_arm(True, deadline)
            if problem:
                return problem
            print("bridge: arming", flush=True)
            self.spin_until(lambda: self.bridge_state is not None and self.bridge_state.state in (
                BridgeState.ARMED, BridgeState.STREAMING, BridgeState.DAMPING), deadline)
            state = self.bridge_state
            if state is not None and state.state in (BridgeState.ARMED, BridgeState.STREAMING):
                print(f"bridge: ARMED ({state.reason})", flush=True)
                return ""
        return (f"the bridge did not reach ARMED (state "
                f"{BRIDGE_STATE_NAMES.get(state.state, '?') if state else 'unknown'}"
                f"{': ' + state.reason if state else ''})")

    def call_arm(self, arm: bool, deadline: float) -> str:
        future = self.arm_client.call_async(SetArmed.Request(arm=arm))
        if not self.spin_until(future.done, deadline):
            return "the bridge did not answer the arm request"
        if not future.result().success:
            return f"the bridge refused to {'arm' if arm else 'disarm'}: {future.result().message}"
        return ""

    def request_problem(self) -> str:
        """'' if the request can be sent intact, else why not: a NUL would cut the text in
        serialization and an N outside int32 would wrap, so both are refused here."""
        low, high = PROMPT_INT32
        if not low <= self.n <= high:
            return f"num_candidates {self.n} does not fit the message's int32"
        return text_problem(self.text)

    def run(self) -> int:
        problem = self.request_problem()
        if problem:
            print(f"execute: {problem}; nothing sent", flush=True)
            return 2
        deadline = time.monotonic() + self.timeout
        if self.arm:
            problem = self.arm_bridge(deadline)
            if problem:
                print(f"execute: {problem}", flush=True)
                return 1
        if not self.action.wait_for_server(timeout_sec=min(10.0, max(0.0, deadline - time.monotonic()))):
            print("execute: no selector serves the /s3/execute action: is the graph running? "
                  "(./s3 up)", flush=True)
            return 1
        goal = ExecutePrompt.Goal(request=PromptRequest(
            request_id=self.request_id, text=self.text, num_candidates=self.n, seed=self.seed,
            execute=self.execute, options=self.options))
        t0 = time.monotonic()
        progress = RequestProgress(num_candidates=self.n)

        def feedback(fb) -> None:
            s = fb.feedback.status
            progress.update(s.node, s.state, s.candidate_index, s.message)
            if self.bar:
                print(f"\r{progress.line()}  {time.monotonic() - t0:5.1f} s", end="", flush=True)
                return
            cand = f" candidate {s.candidate_index}" if s.candidate_index >= 0 else ""
            print(f"[{time.monotonic() - t0:6.2f} s] {s.node:>11} {STATE_NAMES.get(s.state, s.state):>16}"
                  f"{cand}: {s.message}", flush=True)

        sent = self.action.send_goal_async(goal, feedback_callback=feedback)
        if not self.spin_until(sent.done, deadline) or not sent.result().accepted:
            print(f"execute: the selector refused the goal (is the id {self.request_id!r} "
                  "already live?)", flush=True)
            return 1
        if not self.wait:
            print(f"request {self.request_id} accepted: {self.text!r}, N = {self.n}, "
                  f"{'execute' if self.execute else 'dry run'}", flush=True)
            return 0
        result_future = sent.result().get_result_async()
        if not self.spin_until(result_future.done, deadline):
            print(f"execute: no result within {self.timeout:.0f} s", flush=True)
            return 1
        result = result_future.result().result
        if self.bar:
            print(flush=True)
        return self.report(result, time.monotonic() - t0)

    def report(self, result, seconds: float) -> int:
        sel = result.selection
        outcomes = [outcome_from_message(m) for m in sel.outcomes]
        chosen = (int(sel.chosen_index), sel.chosen_retargeter) if sel.has_choice else None
        print(f"\nrequest {result.request_id}: {STATE_NAMES.get(result.state, result.state)} "
              f"after {seconds:.1f} s: {result.message}", flush=True)
        if outcomes:
            print(format_outcome_table(outcomes, chosen), flush=True)
            print(f"selection ({sel.criterion or 'paper'}): "
                  + (f"candidate {sel.chosen_index} / {sel.chosen_retargeter}" if chosen
                     else "none") + f"; {sel.reason}", flush=True)
            print(format_choices(outcomes), flush=True)
            print(f"arms: first sample {sel.first_sample_index}/{sel.first_sample_retargeter} "
                  f"(gate {sel.first_sample_gate}), kinematic best {sel.kinematic_best_index}/"
                  f"{sel.kinematic_best_retargeter} (gate {sel.kinematic_best_gate}), oracle "
                  f"any PASS {sel.oracle_any_pass}; {sel.num_missing} of {sel.num_expected} "
                  "outcomes missing at selection", flush=True)
        if self.out_json:
            self.out_json.parent.mkdir(parents=True, exist_ok=True)
            rows = []
            for o in outcomes:
                row = {k: v for k, v in asdict(o).items()
                       if not k.startswith("achieved") and k != "risk_features"}
                rows.append({k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                             for k, v in row.items()})
            self.out_json.write_text(json.dumps({
                "request_id": result.request_id, "prompt": self.text,
                "state": STATE_NAMES.get(result.state, str(result.state)),
                "message": result.message, "seconds": seconds,
                "chosen": list(chosen) if chosen else None, "reason": sel.reason,
                "outcomes": rows}, indent=1))
        return 0 if result.state == RequestStatus.DONE else 1


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    node = ExecuteClient()
    print(f"{READY_MARKER} execute", flush=True)
    try:
        code = node.run()
    except KeyboardInterrupt:
        code = 130
    node.destroy_node()
    rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())

"""The operator console's state: the requests it sent, their live status and candidate tables,
the bridge as last reported, and a log of everything sent and executed.

Plain Python, no ROS: the console's ROS node (``s3_ros.console_node``) feeds it what the graph
publishes and asks it to check and record what the operator sends. Every operator input is
checked here before anything reaches the graph; a refusal is a :class:`ConsoleInputError` whose
message the page shows.

Execution: a request is sent as a dry run (sample, simulate, select) unless the operator asks
for execution at once; a finished dry run with a choice can then be executed once, as a new
request with the same text, N, seed and options (the pipeline is deterministic for a seed, so
the selector makes the same choice). The operator may execute another non-REJECT row of the
dry run instead: the new request then carries the option ``choose`` with that row's candidate,
retargeter and reference hash (``s3.selection.forced_choice``: the selector executes exactly
that reference or fails the request), and the log says it was the operator's choice.
"""

from __future__ import annotations

import json
import math
import re
import threading
import time
import uuid
from dataclasses import dataclass, field

from s3.bounds import PROMPT_INT32, text_problem
from s3.errors import S3Error
from s3.outcome import Outcome
from s3.outcome_table import COLUMNS, outcome_row
from s3.request_progress import (CANCELLED, DONE, FAILED, STAGE_NAMES, RequestProgress)
from s3.criteria import REJECT
from s3.selection import CHOOSE_OPTION, Choice, rank_function

MAX_PROMPT_CHARS = 500
"""The generator's default ``max_prompt_chars``: longer prompts are refused on the page."""
MAX_CANDIDATES = 32
"""The generator's default ``max_num_candidates``."""
OPTION_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_.-]{0,63}$")
BRIDGE_STATES = {0: "DISARMED", 1: "DAMPING", 2: "ARMED", 3: "STREAMING", 4: "ARMING"}
"""s3_msgs/BridgeState constants."""
TERMINAL = {DONE: "done", FAILED: "failed", CANCELLED: "cancelled"}


class ConsoleInputError(S3Error):
    """Operator input the console refuses; the message says what is wrong."""


def parse_options(text: str) -> dict[str, str]:
    """The ``KEY=VALUE`` lines of the options field (blank lines ignored).

    >>> parse_options("generator=procedural\\nretargeters=direction_matching")
    {'generator': 'procedural', 'retargeters': 'direction_matching'}
    """
    options: dict[str, str] = {}
    for line in text.splitlines():
        line = line.strip()
        if not line:
            continue
        key, sep, value = line.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not OPTION_KEY.match(key) or not value:
            raise ConsoleInputError(f"option {line[:40]!r} is not KEY=VALUE (a key of letters, "
                                    "digits, '_', '.', '-' and a non-empty value)")
        if text_problem(value):
            raise ConsoleInputError(f"option {key}: {text_problem(value)}")
        options[key] = value
    return options


def check_prompt(text: str, n: object, seed: object) -> tuple[str, int, int]:
    """(text, N, seed) as they will be sent, or :class:`ConsoleInputError` naming the problem."""
    if not isinstance(text, str) or not text.strip():
        raise ConsoleInputError("the prompt is empty; type what the robot should do")
    text = text.strip()
    if len(text) > MAX_PROMPT_CHARS:
        raise ConsoleInputError(f"the prompt has {len(text)} characters; at most "
                                f"{MAX_PROMPT_CHARS} are accepted")
    problem = text_problem(text)
    if problem:
        raise ConsoleInputError(problem)
    n_int = _whole(n, "N")
    if not 1 <= n_int <= MAX_CANDIDATES:
        raise ConsoleInputError(f"N = {n_int}: the number of candidates must be 1 to "
                                f"{MAX_CANDIDATES}")
    seed_int = _whole(seed, "the seed")
    if not PROMPT_INT32[0] <= seed_int <= PROMPT_INT32[1]:
        raise ConsoleInputError(f"the seed {seed_int} does not fit 32 bits")
    return text, n_int, seed_int


def _whole(value: object, what: str) -> int:
    if isinstance(value, bool):
        raise ConsoleInputError(f"{what} must be a whole number")
    if isinstance(value, int):
        return value
    if isinstance(value, str) and re.fullmatch(r"\s*-?\d{1,12}\s*", value):
        return int(value)
    raise ConsoleInputError(f"{what} must be a whole number, got {str(value)[:20]!r}")


def _finite(x: float) -> float | None:
    return x if isinstance(x, (int, float)) and math.isfinite(x) else None


def _rounded(x: float, digits: int) -> float | None:
    """``x`` rounded for the page; None (JSON null: "not reported") for NaN or inf."""
    return None if _finite(x) is None else round(x, digits)


def table_rows(outcomes: list[Outcome], chosen: tuple[int, str] | None,
               criterion: str = "paper") -> list[dict]:
    """One row per outcome, sorted by (candidate, retargeter): ``cells`` in
    ``outcome_table.COLUMNS`` order, ``chosen``, and ``executable`` (not REJECT under the
    selector's ``criterion``, a criterion this console does not know: the paper's; no error)."""
    try:
        rank = rank_function(criterion)
    except ValueError:
        rank = rank_function("paper")
    rows = []
    for o in sorted(outcomes, key=lambda o: o.key):
        rows.append({"key": [o.candidate_index, o.retargeter], "cells": list(outcome_row(o)),
                     "chosen": chosen == o.key, "reference_hash": o.reference_hash,
                     "executable": not o.error and rank(o)[0] < REJECT})
    return rows


@dataclass
class RequestView:
    """One request the console sent, as the page shows it."""

    request_id: str
    text: str
    n: int
    seed: int
    execute: bool
    options: dict[str, str]
    sent_at: float
    progress: RequestProgress
    state: str = "sent"
    message: str = ""
    rows: list[dict] = field(default_factory=list)
    chosen: tuple[int, str] | None = None
    reason: str = ""
    executed_as: str = ""
    """The id of the execution request sent from this dry run ('' if none)."""
    operator_choice: tuple[int, str] | None = None
    """(candidate, retargeter) the operator chose for this execution instead of the selector's."""

    @property
    def finished(self) -> bool:
        return self.state in ("done", "failed", "cancelled", "refused")

    def to_json(self) -> dict:
        p = self.progress
        return {"request_id": self.request_id, "text": self.text, "n": self.n, "seed": self.seed,
                "execute": self.execute, "options": self.options, "state": self.state,
                "message": self.message, "progress": p.line() if not self.finished else "",
                "fraction": p.fraction(), "verified": p.verified,
                "expected": p.expected_outcomes, "rows": self.rows,
                "chosen": list(self.chosen) if self.chosen else None, "reason": self.reason,
                "executed_as": self.executed_as,
                "operator_choice": list(self.operator_choice) if self.operator_choice else None,
                "can_execute": (not self.execute and self.state == "done"
                                and self.chosen is not None and not self.executed_as)}


def _operator_row(dry: RequestView, key: object) -> tuple[tuple[int, str], str] | None:
    """((candidate, retargeter), reference hash) of the row ``key`` the operator chose in
    ``dry``; None for the selector's own choice (or no key); ConsoleInputError when ``key`` is
    malformed, not in the table or REJECT."""
    if key is None:
        return None
    if (not isinstance(key, (list, tuple)) or len(key) != 2 or isinstance(key[0], bool)
            or not isinstance(key[0], int) or not isinstance(key[1], str)):
        raise ConsoleInputError("a candidate to execute is [candidate index, retargeter]; "
                                "nothing was sent")
    wanted = (key[0], key[1])
    if wanted == dry.chosen:
        return None
    row = next((r for r in dry.rows if tuple(r["key"]) == wanted), None)
    if row is None:
        raise ConsoleInputError(f"request {dry.request_id} has no candidate {wanted[0]} / "
                                f"{wanted[1][:40]}; nothing was sent")
    if not row["executable"]:
        raise ConsoleInputError(f"candidate {wanted[0]} / {wanted[1]} of request "
                                f"{dry.request_id} is REJECT (or its rollout failed): it may "
                                "not be executed; nothing was sent")
    return wanted, row["reference_hash"]


@dataclass
class BridgeView:
    state: str = "unknown"
    reason: str = "no /s3/bridge/state received yet"
    estop_latched: bool = False
    robot: str = ""
    policy: str = ""
    request_id: str = ""
    lowstate_age: float = -1.0
    max_motor_temperature: float = math.nan
    """[deg C] hottest motor as the robot reports it; NaN: not reported."""
    supply_voltage: float = math.nan
    """[V] the motors' supply as the robot reports it; NaN: not reported."""
    commands_sent: int = 0
    clips_refused: int = 0
    received_at: float = 0.0


class ConsoleQueue:
    """Thread-safe: the ROS thread feeds statuses and results, the web thread submits and reads."""

    def __init__(self, clock=time.monotonic, wall=time.time) -> None:
        self._lock = threading.Lock()
        self._clock, self._wall = clock, wall
        self.requests: dict[str, RequestView] = {}
        self.bridge = BridgeView()
        self.log: list[dict] = []
        self.notices: list[str] = []
        self.replay: dict | None = None
        """The replay report of the session's executed clips (``s3.console_replay``)."""
        self.version = 0

    def _changed(self) -> None:
        self.version += 1

    def _log(self, kind: str, **detail) -> None:
        self.log.append({"time": self._wall(), "event": kind, **detail})

    # --- operator input -----------------------------------------------------------------

    def submit(self, text: object, n: object, seed: object = 0, options: object = "",
               execute: bool = False) -> RequestView:
        """Check and record a new request; the caller sends it. Raises ConsoleInputError."""
        text, n_int, seed_int = check_prompt(text, n, seed)  # type: ignore[arg-type]
        opts = parse_options(options if isinstance(options, str) else "")
        with self._lock:
            view = self._add(uuid.uuid4().hex[:12], text, n_int, seed_int, bool(execute), opts)
        return view

    def _add(self, request_id: str, text: str, n: int, seed: int, execute: bool,
             options: dict[str, str],
             operator_choice: tuple[int, str] | None = None) -> RequestView:
        view = RequestView(request_id, text, n, seed, execute, options, self._wall(),
                           RequestProgress(num_candidates=n), operator_choice=operator_choice)
        self.requests[request_id] = view
        self._log("sent", request_id=request_id, text=text, n=n, seed=seed, execute=execute,
                  options=options, operator_choice=list(operator_choice) if operator_choice
                  else None)
        self._changed()
        return view

    def execution_of(self, request_id: object, key: object = None) -> RequestView:
        """Record the execution request of finished dry run ``request_id`` (once only): of the
        selector's choice, or of the row ``key`` = [candidate, retargeter] the operator chose."""
        with self._lock:
            dry = self.requests.get(request_id) if isinstance(request_id, str) else None
            if dry is None:
                raise ConsoleInputError(f"no request {str(request_id)[:40]!r} in this session "
                                        "(a stale id?); nothing was sent")
            if dry.execute:
                raise ConsoleInputError(f"request {dry.request_id} was sent for execution "
                                        "already; nothing was sent")
            if dry.executed_as:
                raise ConsoleInputError(f"request {dry.request_id} was executed already as "
                                        f"{dry.executed_as}; nothing was sent")
            if dry.state != "done" or dry.chosen is None:
                raise ConsoleInputError(f"request {dry.request_id} has no choice to execute "
                                        f"(state {dry.state}); nothing was sent")
            options, chosen = dict(dry.options), _operator_row(dry, key)
            if chosen is not None:
                (index, retargeter), ref_hash = chosen
                options[CHOOSE_OPTION] = Choice(index, retargeter, ref_hash).text()
            view = self._add(f"{dry.request_id}-x", dry.text, dry.n, dry.seed, True, options,
                             operator_choice=None if chosen is None else chosen[0])
            dry.executed_as = view.request_id
            return view

    def note_operator(self, action: str, ok: bool, message: str) -> None:
        """An arm / disarm / e-stop and the bridge's answer, for the log and the page."""
        with self._lock:
            self._log(action, ok=ok, message=message)
            self.notices.append(f"{action}: {'ok' if ok else 'refused'}: {message}")
            self._changed()

    # --- what the graph reports ---------------------------------------------------------

    def on_refused(self, request_id: str, why: str) -> None:
        with self._lock:
            view = self.requests.get(request_id)
            if view:
                view.state, view.message = "refused", why
                self._log("refused", request_id=request_id, why=why)
                self._changed()

    def on_status(self, request_id: str, node: str, state: int, candidate: int,
                  message: str) -> None:
        with self._lock:
            view = self.requests.get(request_id)
            if view is None or view.finished:
                return
            view.progress.update(node, state, candidate, message)
            stage = STAGE_NAMES.get(view.progress.stage, view.state)
            # Only the action's result ends a request: it carries the table and the choice. A
            # terminal status on /s3/status can arrive first, and "done" without its rows
            # could not be executed.
            if stage not in TERMINAL.values():
                view.state = stage
            if candidate < 0 and message:
                view.message = message
            self._changed()

    def on_result(self, request_id: str, state: int, message: str, outcomes: list[Outcome],
                  chosen: tuple[int, str] | None, reason: str, criterion: str = "paper") -> None:
        with self._lock:
            view = self.requests.get(request_id)
            if view is None:
                return
            view.state = TERMINAL.get(state, "failed")
            view.message, view.chosen, view.reason = message, chosen, reason
            view.rows = table_rows(outcomes, chosen, criterion)
            self._log("executed" if view.execute and state == DONE else "ended",
                      request_id=request_id, state=view.state, message=message,
                      chosen=list(chosen) if chosen else None, reason=reason,
                      operator_choice=view.operator_choice is not None)
            self._changed()

    def set_replay(self, summary: dict) -> None:
        with self._lock:
            if summary != self.replay:
                self.replay = summary
                self._changed()

    def touch(self) -> None:
        """Something the page shows beside the queue changed (the session's paths)."""
        with self._lock:
            self._changed()

    def on_bridge(self, **fields) -> None:
        with self._lock:
            for k, v in fields.items():
                setattr(self.bridge, k, v)
            self.bridge.received_at = self._clock()
            self._changed()

    # --- what the page reads ------------------------------------------------------------

    def snapshot(self, extra: dict | None = None) -> dict:
        with self._lock:
            b = self.bridge
            # The LowState age is the bridge's as of its last message; how old that message is
            # is shown beside it (a silent bridge is itself a fault to see).
            since = self._clock() - b.received_at if b.received_at else -1.0
            return {"version": self.version, "columns": list(COLUMNS),
                    "requests": [v.to_json() for v in reversed(self.requests.values())],
                    "bridge": {"state": b.state, "reason": b.reason,
                               "estop_latched": b.estop_latched, "robot": b.robot,
                               "policy": b.policy, "request_id": b.request_id,
                               "lowstate_age": round(b.lowstate_age, 4),
                               "bridge_message_age": round(since, 2),
                               "max_motor_temperature": _rounded(b.max_motor_temperature, 1),
                               "supply_voltage": _rounded(b.supply_voltage, 2),
                               "commands_sent": b.commands_sent,
                               "clips_refused": b.clips_refused},
                    "notices": self.notices[-5:], "replay": self.replay, **(extra or {})}

    def log_text(self) -> str:
        """The session log as JSON lines (what was sent and executed, in order)."""
        with self._lock:
            return "".join(json.dumps(e, default=_finite) + "\n" for e in self.log)

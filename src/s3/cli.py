"""The commands behind ``./s3`` once the environment is set up (see :mod:`s3.bootstrap`).

No rclpy here: ROS work happens in the node processes this starts.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from s3.assets import repo_root
from s3.bootstrap import COMMANDS, usage
from s3.errors import S3Error

NOT_YET = (
    ("real captures at human walking speed with the base within 0.3 m under the whole-body "
     "controller (it walks CMU 07_01 upright but 1.1 m behind, 16_27 under position matching "
     "1.6 m behind; runs and jumps fall; ./s3 bench verdict)", "issue 13"),
    ("rollout CPU at most 0.3 s (the median is 0.31-0.33 s on a 2-core machine; "
     "./s3 bench wbc_cpu)", "issue 13"),
)


MOMASK_ENV = ("S3_MOMASK_CHECKPOINTS", "S3_MOMASK_CLIP")
"""Environment variables that make the demo sample from MoMask (both must be set)."""


def _momask_files() -> tuple[str, str] | None:
    values = tuple(os.environ.get(name, "").strip() for name in MOMASK_ENV)
    return values if all(values) else None  # type: ignore[return-value]


def cmd_test(args: list[str]) -> int:
    root = repo_root()
    cmd = [sys.executable, "-m", "pytest", *(args or [])]
    return subprocess.call(cmd, cwd=root)


def cmd_bench(args: list[str]) -> int:
    root = repo_root()
    names = sorted(p.stem.removesuffix("_bench") for p in (root / "benchmarks").glob("*_bench.py"))
    if not args or args[0] not in names:
        print(f"usage: ./s3 bench NAME [ARGS...], NAME one of: {', '.join(names)}",
              file=sys.stderr)
        return 2
    return subprocess.call([sys.executable, str(root / "benchmarks" / f"{args[0]}_bench.py"),
                            *args[1:]], cwd=root)


def cmd_launch(args: list[str]) -> int:
    from s3.launcher import Launcher, load_launch_file
    if len(args) != 1:
        print("usage: ./s3 launch FILE.yaml", file=sys.stderr)
        return 2
    try:
        specs = load_launch_file(args[0])
    except S3Error as exc:
        print(f"./s3 launch: {exc}", file=sys.stderr)
        return 2
    return Launcher(specs).run().exit_code


UP_USAGE = "usage: ./s3 up [PARAMS.yaml]   (format: the doc of src/s3/graph.py)"
STATUS_USAGE = "usage: ./s3 status [PARAMS.yaml]"


def _health_file() -> Path:
    """Where a running ``./s3 up`` keeps its nodes' health for ``./s3 status``."""
    return repo_root() / "out" / "up" / "health.json"


def _write_health(path: Path, params: str | None, health: list) -> None:
    import json
    from dataclasses import asdict
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"up_pid": os.getpid(), "params": params,
                               "nodes": [asdict(h) for h in health]}, indent=1))
    tmp.replace(path)  # a reader never sees half a file


def cmd_up(args: list[str]) -> int:
    """Start the whole graph supervised (s3.graph, s3.launcher); Ctrl-C stops it."""
    from s3.graph import graph_nodes, load_config, node_specs, restart_spec
    from s3.launcher import Launcher
    if args in (["-h"], ["--help"]) or len(args) > 1:
        print(f"{UP_USAGE}\n{COMMANDS['up']}", file=sys.stderr if len(args) > 1 else sys.stdout)
        return 0 if len(args) == 1 else 2
    params = args[0] if args else None
    config = load_config(params)
    root = repo_root()
    specs = node_specs(config, root)
    names = ", ".join(n.name for n in graph_nodes(config, root))
    r = config.restart
    print(f"./s3 up: {len(specs)} nodes ({names}); robot {config.robot}, K = {config.verifiers} "
          f"verifiers, recording {'on' if config.record else 'off'}; a node that dies is "
          f"restarted (backoff {r.backoff_s:g} s doubling to {r.backoff_max_s:g} s, at most "
          f"{r.max_restarts} times within {r.window_s:g} s). Ctrl-C stops everything.",
          flush=True)
    health = _health_file()
    launcher = Launcher(specs, supervise=config.restart, restart_spec=restart_spec,
                        on_health=lambda h: _write_health(health, params, h))
    try:
        return launcher.run().exit_code
    finally:
        health.unlink(missing_ok=True)


def _up_health() -> dict | None:
    """The health a live ``./s3 up`` wrote, or None (none running, or the file is stale)."""
    import json
    try:
        doc = json.loads(_health_file().read_text())
        # The pid alone may have been reused by another process since that ./s3 up ended.
        cmdline = Path(f"/proc/{int(doc['up_pid'])}/cmdline").read_bytes().split(b"\0")
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return doc if b"up" in cmdline and any(b"s3" in part for part in cmdline) else None


def cmd_status(args: list[str]) -> int:
    """List the running graph's nodes and requests (the s3_ros ``status`` client)."""
    from s3.graph import graph_nodes, load_config
    from s3.launcher import find_executable
    if args in (["-h"], ["--help"]) or len(args) > 1:
        print(f"{STATUS_USAGE}\n{COMMANDS['status']}",
              file=sys.stderr if len(args) > 1 else sys.stdout)
        return 0 if len(args) == 1 else 2
    up = _up_health()
    if up is not None and not args:
        names = [n["name"] for n in up["nodes"]]
        print(f"./s3 up is running (pid {up['up_pid']}, parameters "
              f"{up.get('params') or 'the defaults'})")
    else:
        names = [n.name for n in graph_nodes(load_config(args[0] if args else None))]
        print("no ./s3 up of this checkout is running; looking for the graph on the ROS domain"
              if up is None else f"./s3 up is running (pid {up['up_pid']})")
    argv = [find_executable("s3_ros", "status"), "--ros-args",
            "-p", f"nodes:=[{', '.join(names)}]"]
    if up is not None:
        argv += ["-p", f"health_file:={_health_file()}"]
    return subprocess.call(argv)


DEMO_PROMPT = "a person waves with the right hand then squats down"


def _demo_specs(out: Path, momask: tuple[str, str] | None) -> tuple[list, Path, Path]:
    """The graph of ``./s3 up`` on the embedded defaults (s3.graph), recording into
    ``out/log``, plus the execute client sending the demo prompt; (specs, log, session)."""
    import shutil

    from s3.graph import GraphConfig, node_specs
    from s3.launcher import NodeSpec
    log, session = out / "log", out / "session"
    for old in (log, session, out / "replay"):
        shutil.rmtree(old, ignore_errors=True)  # the recorder refuses an existing folder
    overrides = {"generator": {"backend": "momask", "momask_checkpoints": momask[0],
                               "momask_clip": momask[1]}} if momask else {}
    config = GraphConfig(record_output=str(log), session_dir=str(session), parameters=overrides)
    specs = node_specs(config, repo_root())
    specs.append(NodeSpec(name="execute", command=["execute"], package="s3_ros", ready=None,
                          parameters={"text": DEMO_PROMPT, "num_candidates": 8, "arm": True,
                                      "arm_retries": 2,
                                      "execute": True, "timeout": 600.0, "progress": "lines",
                                      "out_json": str(out / "request.json")}))
    return specs, log, session


def _picture_of_execution(g1, log: Path, out: Path) -> str:
    """The executed clip: its reference above what the simulated robot did (recorded LowState)
    at the same six instants; the pelvis of both rows placed on the reference's."""
    from s3.render import render_pose_rows
    from s3.replay.executions import read_executions
    clips = [c for c in read_executions(log) if c.executed is not None and c.reference is not None]
    if not clips:
        return "no executed clip with recorded LowState in the log"
    c = clips[-1]
    pick = np.linspace(0, c.frames.size - 1, 6).astype(int)
    frames = c.frames[pick]
    ref = c.reference
    rows = [(f"reference {c.request_id} candidate {c.candidate_index} ({c.retargeter})",
             ref.joint_pos[frames], ref.base_pos[frames], ref.base_quat[frames]),
            ("executed on the simulated G1 (LowState)", c.executed_q[pick],
             ref.base_pos[frames], c.executed_quat[pick])]
    try:
        path = render_pose_rows(g1, rows, out / "executed_clip.png")
    except S3Error as exc:
        return f"no picture: {exc}"
    return (f"picture of the executed clip (reference above, robot below, frames "
            f"{', '.join(str(int(f)) for f in frames)} at 50 Hz): {path}")


def cmd_demo(args: list[str]) -> int:
    from s3 import sonic_export
    from s3.g1_model import load_g1
    from s3.launcher import Launcher
    from s3.replay import command as replay_command

    root = repo_root()
    out = root / "out" / "demo"
    out.mkdir(parents=True, exist_ok=True)
    print("S3 demo: prompt to motor commands on the simulated G1, with the embedded defaults.\n")
    t0 = time.perf_counter()
    g1 = load_g1()
    print(f"1. G1 model: {g1.source}, {g1.model.body_subtreemass[1]:.2f} kg, physics "
          f"{1.0 / g1.dt:.0f} Hz, standing pelvis height {g1.nominal_pelvis_height:.3f} m "
          f"(loaded in {time.perf_counter() - t0:.2f} s)")
    momask = _momask_files()
    specs, log, session = _demo_specs(out, momask)
    print(f"\n2. The graph of ./s3 up on the embedded defaults ({', '.join(s.name for s in specs[:-1])}): "
          "the simulated G1 behind /lowcmd and /lowstate at 500 Hz, the G1 bridge, the MCAP "
          "recorder, the generator ("
          + (f"momask, {momask[0]}" if momask else "procedural; set "
             f"{MOMASK_ENV[0]} and {MOMASK_ENV[1]} for MoMask") + "), both retargeters, the "
          "verifier pool under 'wbc' and the selector. The execute client arms the bridge and "
          f"sends one prompt through the /s3/execute action with N = 8: {DEMO_PROMPT!r}.")
    print("   'wbc' is the weight-free whole-body controller: the bridge runs it too, against the "
          "simulated G1 only. On a real G1 the deployment policy is SONIC (its weights are not "
          "here), and the bridge refuses 'wbc' there.\n")
    result = Launcher(specs).run()
    ok = result.failed_node == "execute" and result.node_exit_code == 0
    print(f"\n   graph {'ran' if ok else 'FAILED'}: {result.reason}")
    print(f"   candidate table and selection as JSON: {out / 'request.json'}")
    print(f"\n3. Replay of the MCAP log {log} (simulated against executed):")
    replayed = replay_command.run([str(log), "--out", str(out / "replay")]) == 0
    print(f"\n4. {_picture_of_execution(g1, log, out) if replayed else 'no picture: no replay'}")
    print(f"\n5. Export for SONIC's deployment (./s3 export), session log {session}:")
    try:
        exported = sonic_export.export_session(session, out / "sonic_export")
        for ex in exported.exported:
            print(f"   {ex.folder}: gate {ex.clip.outcome.gate_name}, {ex.frames} frames at 50 Hz "
                  "(blends included), IsaacLab joint order")
        for r in exported.refused:
            print(f"   refused {r.clip_dir.name}: {r.reason}")
    except S3Error as exc:
        print(f"   nothing exported: {exc}")
    print("\nNot there yet:")
    for what, where in NOT_YET:
        print(f"   - {what}: {where}")
    return 0 if ok and replayed else 1


PROMPT_USAGE = ("usage: ./s3 prompt TEXT [--n N] [--dry-run] [--wait] [--arm] [--seed S] "
                "[--id ID] [--option KEY=VALUE] [--choose INDEX:RETARGETER] [--json FILE] "
                "[--timeout S]\n  --choose: execute that candidate instead of the selector's "
                "choice (the request fails if it is REJECT or absent)")


def _prompt_parameters(args: list[str]) -> dict | str:
    """The execute client's ROS parameters for ``./s3 prompt`` ARGS, or the error message."""
    params: dict = {"num_candidates": 8, "execute": True, "wait": False, "arm": False,
                    "options": [""]}
    words, rest = [], list(args)
    valued = {"--n": ("num_candidates", int), "--seed": ("seed", int), "--id": ("request_id", str),
              "--json": ("out_json", str), "--timeout": ("timeout", float)}
    while rest:
        arg = rest.pop(0)
        if arg in valued:
            if not rest:
                return f"{arg} needs a value"
            key, kind = valued[arg]
            try:
                params[key] = kind(rest.pop(0))
            except ValueError:
                return f"{arg} needs {dict(int='a whole number', float='a number').get(kind.__name__, 'a value')}"
        elif arg == "--option":
            if not rest or "=" not in rest[0]:
                return "--option needs KEY=VALUE"
            params["options"] = [o for o in params["options"] if o] + [rest.pop(0)]
        elif arg == "--choose":
            from s3.selection import CHOOSE_OPTION, parse_choice
            try:
                choice = parse_choice(rest.pop(0) if rest else "")
            except ValueError as exc:
                return f"--choose: {exc}"
            params["options"] = [o for o in params["options"] if o] + [
                f"{CHOOSE_OPTION}={choice.text()}"]
        elif arg in ("--dry-run", "--wait", "--arm"):
            params[{"--dry-run": "execute", "--wait": "wait", "--arm": "arm"}[arg]] = (
                arg != "--dry-run")
        elif arg.startswith("--"):
            return f"unknown option {arg!r}"
        else:
            words.append(arg)
    if not words:
        return "the prompt text is missing"
    params["text"] = " ".join(words)
    return params


def cmd_prompt(args: list[str]) -> int:
    """Send one prompt to the running graph through the /s3/execute action (the execute
    client of s3_ros does the ROS part); with --wait, show its progress and the table."""
    from s3.launcher import NodeSpec
    if args in (["-h"], ["--help"]):
        print(f"{PROMPT_USAGE}\n{COMMANDS['prompt']}")
        return 0
    params = _prompt_parameters(args)
    if isinstance(params, str):
        print(f"./s3 prompt: {params}\n{PROMPT_USAGE}", file=sys.stderr)
        return 2
    spec = NodeSpec(name="prompt", command=["execute"], package="s3_ros", parameters=params)
    return subprocess.call(spec.argv())


EXPORT_USAGE = "usage: ./s3 export [SESSION_DIR] [--out DIR] [--max N]"


def _parse_export_args(args: list[str]) -> tuple[str | None, str | None, int | None] | str:
    """(session, out, max; None = not given) from ``args``, or the error message."""
    session, out, max_clips, rest = None, None, None, list(args)
    while rest:
        arg = rest.pop(0)
        if arg in ("--out", "--max"):
            if not rest:
                return f"{arg} needs a value"
            value = rest.pop(0)
            if arg == "--out":
                out = value
            else:
                try:
                    max_clips = int(value)
                except ValueError:
                    return f"--max needs a whole number, got {value!r}"
        elif arg.startswith("-"):
            return f"unknown option {arg!r}"
        elif session is None:
            session = arg
        else:
            return f"one session folder only, got {session!r} and {arg!r}"
    return session, out, max_clips


def cmd_export(args: list[str]) -> int:
    """Export a session's clips as SONIC reference motions (logic in s3.sonic_export)."""
    from s3 import sonic_export
    if args in (["-h"], ["--help"]):
        print(f"{EXPORT_USAGE}\n{COMMANDS['export']}")
        return 0
    parsed = _parse_export_args(args)
    if isinstance(parsed, str):
        print(f"./s3 export: {parsed}\n{EXPORT_USAGE}", file=sys.stderr)
        return 2
    session, out, max_clips = parsed
    max_clips = sonic_export.MAX_CLIPS if max_clips is None else max_clips
    root = repo_root()
    session_dir = (Path(session) if session
                   else sonic_export.newest_session(root / "out" / "sessions"))
    out_dir = Path(out) if out else root / "out" / "sonic_export" / session_dir.name
    result = sonic_export.export_session(session_dir, out_dir, max_clips=max_clips)
    print(f"exported {len(result.exported)} clip(s) of {session_dir} to {out_dir} "
          f"(SONIC reference CSV, 50 Hz, IsaacLab joint order, stance blends included)")
    for ex in result.exported:
        o = ex.clip.outcome
        print(f"  {ex.folder}: gate {o.gate_name}, e = {o.tracking_error:.4f} rad, "
              f"{ex.frames} frames")
    for r in result.refused:
        print(f"  refused {r.clip_dir.name}: {r.reason}")
    if result.left_out:
        print(f"  left out {len(result.left_out)} clip(s) beyond --max {max_clips}")
    print(f"manifest: {out_dir / sonic_export.MANIFEST_MD}")
    return 0


def cmd_replay(args: list[str]) -> int:
    """The replay report of a recorded log (logic in s3.replay.command)."""
    from s3.replay import command
    return command.run(args)


def cmd_console(args: list[str]) -> int:
    """The operator console (s3_ros.console_node); starts ``./s3 up [PARAMS]`` first when no
    graph of this checkout runs (--params PARAMS: its parameters file; --no-graph: use a graph
    elsewhere on the ROS domain)."""
    if args in (["-h"], ["--help"]):
        print(COMMANDS["console"])
        return 0
    graph, up_args = None, []
    if "--params" in args:
        i = args.index("--params")
        if i + 1 >= len(args):
            print("./s3 console: --params needs a PARAMS.yaml", file=sys.stderr)
            return 2
        up_args, args = [args[i + 1]], args[:i] + args[i + 2:]
    if "--no-graph" in args:
        args = [a for a in args if a != "--no-graph"]
    elif _up_health() is None:
        print("./s3 console: no graph runs here; starting ./s3 up", flush=True)
        graph = subprocess.Popen([sys.executable, "-m", "s3.cli", "up", *up_args])
    # Ctrl-C or SIGTERM stop the console and the graph it started, also when this process was
    # started with SIGINT ignored (nohup ... &, a background job of a script).
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.default_int_handler)
    console = subprocess.Popen([sys.executable, "-m", "s3_ros.console_node", *args])
    try:
        return console.wait()
    except KeyboardInterrupt:
        return 130
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):  # a second Ctrl-C must not cut the stop short
            signal.signal(sig, signal.SIG_IGN)
        _stop_child(console, CONSOLE_STOP_S)
        if graph is not None:
            _stop_child(graph, GRAPH_STOP_S)


CONSOLE_STOP_S = 20.0
"""How long the console may take to stop after SIGINT before it is killed."""
GRAPH_STOP_S = 60.0
"""How long ./s3 up may take to stop its nodes (SIGINT, SIGTERM, SIGKILL, 5 s each) after SIGINT."""
SIGNAL_REACH_S = 2.0
"""How long a child has to stop on a Ctrl-C that reached its whole process group before it is
sent SIGINT itself (a SIGTERM to this process alone reached no child)."""


def _stop_child(proc: subprocess.Popen, wait_s: float) -> int:
    """Stop ``proc``: SIGINT unless it stops by itself within :data:`SIGNAL_REACH_S`, SIGKILL
    after ``wait_s``; its exit code."""
    try:
        return proc.wait(SIGNAL_REACH_S)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(wait_s)
    except subprocess.TimeoutExpired:
        print(f"./s3 console: {proc.args[2]} did not stop within {wait_s:g} s of SIGINT; killed",
              file=sys.stderr, flush=True)
        proc.kill()
        return proc.wait()


def cmd_eval(args: list[str]) -> int:
    """The evaluation tool (package s3_eval) in its own process: the core never imports it."""
    return subprocess.call([sys.executable, "-m", "s3_eval", *args])


def main(argv: list[str]) -> int:
    handlers = {"eval": cmd_eval, "console": cmd_console, "test": cmd_test, "demo": cmd_demo, "launch": cmd_launch, "bench": cmd_bench,
                "prompt": cmd_prompt, "export": cmd_export, "up": cmd_up, "status": cmd_status,
                "replay": cmd_replay}
    if not argv or argv[0] not in COMMANDS or argv[0] not in handlers:
        print(usage(), file=sys.stderr)
        return 2
    os.environ.setdefault("S3_ROOT", str(repo_root()))
    try:
        return handlers[argv[0]](argv[1:])
    except S3Error as exc:
        print(f"./s3 {argv[0]}: {exc}", file=sys.stderr)
        return 1
    except ModuleNotFoundError as exc:
        print(f"./s3 {argv[0]}: the package {exc.name!r} is missing from the environment; "
              "run './s3 setup' (it installs requirements.txt and builds the workspace)",
              file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""A stand-in process for launcher tests: prints its arguments, a ready line, then waits.

Options: --ready-after S, --no-ready, --exit-after S, --exit-code N, --ignore-sigint,
--pidfile PATH. It is a test double of a node process, not a node.
"""

import argparse
import os
import signal
import sys
import time

p = argparse.ArgumentParser()
p.add_argument("--ready-after", type=float, default=0.0)
p.add_argument("--no-ready", action="store_true")
p.add_argument("--exit-after", type=float, default=None)
p.add_argument("--exit-code", type=int, default=0)
p.add_argument("--ignore-sigint", action="store_true")
p.add_argument("--pidfile", default=None)
args, rest = p.parse_known_args()

if args.pidfile:
    with open(args.pidfile, "w") as f:
        f.write(str(os.getpid()))
if args.ignore_sigint:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
print("args:", " ".join(rest), flush=True)
time.sleep(args.ready_after)
if not args.no_ready:
    print("S3_READY fake", flush=True)
start = time.monotonic()
try:
    while True:
        if args.exit_after is not None and time.monotonic() - start > args.exit_after:
            print("bye", flush=True)
            sys.exit(args.exit_code)
        time.sleep(0.02)
except KeyboardInterrupt:
    print("interrupted", flush=True)
    sys.exit(0)

"""Watch a run's estimates as they come: python watch.py RUN_ID

Start it before the run (it waits for the run's services to appear): a run's services keep no
history, so a watcher started later misses the steps before it came (it then warns, NoHistory).
Ctrl-C or SIGTERM stops it (exit code 1)."""
import sys

from fimrh.client import FimrhError, Run

if len(sys.argv) != 2:
    print("usage: python watch.py RUN_ID", file=sys.stderr)
    sys.exit(2)
print(f"watch: watching run {sys.argv[1]}", file=sys.stderr, flush=True)
try:
    with Run(sys.argv[1]) as run:
        for e in run.watch("estimates"):
            params = e.view("params").round(2).tolist()  # (sensors, 5)
            print(e.step, e.trace, params, flush=True)
except FimrhError as e:
    print(f"watch: {e}", file=sys.stderr)
    sys.exit(1)

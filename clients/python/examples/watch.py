"""Watch a run's estimates as they come: python watch.py RUN_ID"""
import sys

from fimrh_client import Run

with Run(sys.argv[1]) as run:
    for e in run.watch("estimates"):
        print(e.step, e.trace, [tuple(round(v, 2) for v in e.params[j]) for j in range(e.sensors)])

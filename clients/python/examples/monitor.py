"""A live monitor of a fimrh run: the estimated sensor positions, the agents, and tr F⁻¹ as the
run goes, drawn with matplotlib to PNG frames (headless) or a window.

    python monitor.py --run-id demo --frames frames/      # frames/estimate-00000.png, …
    python monitor.py --run-id demo --show                # a window

It is an observer: it never slows the run, and a run never waits for it.
"""

import argparse
import os
import sys

from fimrh.client import FimrhError, Run


def main() -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--run-id", required=True)
    p.add_argument("--frames", help="write a PNG frame per drawn estimate into this folder")
    p.add_argument("--show", action="store_true", help="draw into a window instead")
    p.add_argument("--every", type=int, default=1, help="draw every n-th estimate")
    p.add_argument("--timeout", type=float, default=60.0)
    a = p.parse_args()
    if not a.show and not a.frames:
        p.error("give --frames DIR or --show")
    import matplotlib

    if not a.show:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if a.frames:
        os.makedirs(a.frames, exist_ok=True)
    print(f"monitor: watching run {a.run_id}", flush=True)
    fig, (ax_map, ax_cost) = plt.subplots(1, 2, figsize=(11, 5))
    steps: list[int] = []
    traces: list[float] = []
    path: list[tuple[float, float]] = []
    try:
        with Run(a.run_id, timeout=a.timeout) as run:
            for e in run.watch("estimates"):
                steps.append(e.step)
                traces.append(e.trace)
                path.extend((float(x), float(y)) for x, y, _ in e.view("positions"))
                if e.step % a.every:
                    continue
                ax_map.clear()
                ax_cost.clear()
                params = e.view("params")  # (sensors, 5): γ, K, s_x, s_y, s_z
                xs, ys = params[:, 2], params[:, 3]
                ax_map.plot([q[0] for q in path], [q[1] for q in path], ".-", lw=0.8, ms=2,
                            label="agents")
                ax_map.scatter(xs, ys, marker="o", facecolors="none", edgecolors="tab:red",
                               label="estimated sensors")
                ax_map.set(title=f"step {e.step}", xlabel="x (m)", ylabel="y (m)")
                ax_map.legend(loc="upper right")
                ax_cost.semilogy(steps, traces)
                ax_cost.set(title="tr F⁻¹ at the estimate", xlabel="step")
                if a.frames:
                    fig.savefig(os.path.join(a.frames, f"estimate-{e.step:05d}.png"), dpi=60)
                else:
                    plt.pause(0.001)
    except FimrhError as e:
        print(f"monitor: {e}", file=sys.stderr)
        return 1
    print(f"monitor: {len(steps)} estimates, last tr F⁻¹ {traces[-1] if traces else float('nan')}",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""A large assembly end to end on this machine: tiled set-up, steps, frames, a checkpoint above
2 GiB, and restarts on other rank counts that end in the uninterrupted run's state.

    python -m scaling.large --blocks 5000000 --ranks 4 --restart-ranks 2 3 [--steps 20] [--out FILE]

Four kinds of `pdem run` of the compression prism (1 x 2, lubricated platens,
``specimen.generator = "tiled"``, a frame every 10 steps), into --dir (default a
temporary folder, removed at the end):

- ``first``: --ranks ranks, --steps steps; its final checkpoint.h5 is the restart point (its
  results.h5 is removed once measured);
- ``whole``: --ranks ranks, 2 x --steps steps without a stop;
- ``restart-P``: from ``first``'s checkpoint on each of --restart-ranks, to 2 x --steps.

For each: the wall time of the process and of the set-up (or restart) per rank, the peak
RSS per rank per phase (summary.json, `pdem.memory`), the checkpoint's size, and
``state_sha256``; the study holds when every restart's digest is ``whole``'s. Written as
JSON (scaling/results/large-<N>.json by default) and printed.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

from .memory import prism_job
from .study import RESULTS, launcher, machine

def commit() -> str:
    """This checkout's commit (with "+changes" when the tree differs from it), or ""."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""
    return head + ("+changes" if dirty else "")


def pdem_run(ranks: int, job: str, out: str, restart: str | None = None, steps: int | None = None) -> dict:
    cmd = launcher() + (["--oversubscribe"] if ranks > (os.cpu_count() or 1) else []) + [
        "-n", str(ranks), sys.executable, "-m", "pdem.cli", "run", job, "--out", out, "--quiet", "--overwrite"]
    if restart:
        cmd += ["--restart", restart]
    if steps:
        cmd += ["--set", f"solver.max_steps={steps}"]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"scaling.large: {' '.join(cmd)} failed ({p.returncode}):\n{p.stderr[-3000:]}")
    with open(os.path.join(out, "summary.json")) as fh:
        s = json.load(fh)
    m = s["memory"]
    ck = os.path.join(out, "checkpoint.h5")
    return {"ranks": ranks, "restart": bool(restart), "steps": s["steps"], "process_wall_s": round(wall, 1),
            "setup_or_restart_s_per_rank": [round(r["setup"], 1) for r in s["time_per_phase_per_rank_s"]],
            "loop_wall_s": round(s["wall_s"], 1), "blocks_per_rank": s["blocks_per_rank"],
            "peak_rss_GiB_per_rank_by_phase": {k: [round(v / 2 ** 30, 3) for v in vs]
                                               for k, vs in m["peak_rss_bytes_per_rank_by_phase"].items()},
            "start_rss_GiB_per_rank": [round(v / 2 ** 30, 3) for v in m["start_rss_bytes_per_rank"]],
            "checkpoint_GiB": round(os.path.getsize(ck) / 2 ** 30, 3) if os.path.exists(ck) else 0.0,
            "frames": s["output"]["frames"], "writer": s["output"]["writer"], "state_sha256": s["state_sha256"]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, default=5_000_000)
    ap.add_argument("--ranks", type=int, default=4)
    ap.add_argument("--restart-ranks", type=int, nargs="*", default=[2, 3])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--dir", default="")
    ap.add_argument("--out", default="")
    a = ap.parse_args(argv)
    work = a.dir or tempfile.mkdtemp(prefix="pdem-large-")
    os.makedirs(work, exist_ok=True)
    job = os.path.join(work, "job.toml")
    with open(job, "w") as fh:
        fh.write(prism_job(a.blocks, "tiled", a.steps))
    out = {"blocks": a.blocks, "machine": machine(), "code": commit(), "runs": {}}
    try:
        first = os.path.join(work, "first")
        for name, kw in [("first", {}), ("whole", {"steps": 2 * a.steps})]:
            r = pdem_run(a.ranks, job, os.path.join(work, name), **kw)
            out["runs"][name] = r
            print(name, json.dumps(r), flush=True)
            if name == "whole":
                shutil.rmtree(os.path.join(work, name), ignore_errors=True)
            else:  # only the checkpoint is needed: the frames (7 GB each at 10^7 blocks) go
                os.remove(os.path.join(first, "results.h5"))
        for p in a.restart_ranks:
            name = f"restart-{p}"
            r = pdem_run(p, job, os.path.join(work, name), restart=os.path.join(first, "checkpoint.h5"),
                         steps=2 * a.steps)
            out["runs"][name] = r
            print(name, json.dumps(r), flush=True)
            shutil.rmtree(os.path.join(work, name), ignore_errors=True)
        want = out["runs"]["whole"]["state_sha256"]
        out["restarts_match_whole"] = all(out["runs"][f"restart-{p}"]["state_sha256"] == want
                                          for p in a.restart_ranks)
    finally:
        if not a.dir:
            shutil.rmtree(work, ignore_errors=True)
    path = a.out or os.path.join(RESULTS, f"large-{a.blocks}.json")
    with open(path, "w") as fh:
        json.dump(out, fh, indent=1)
    print("restarts match the uninterrupted run:", out.get("restarts_match_whole"), "->", path)


if __name__ == "__main__":
    main()

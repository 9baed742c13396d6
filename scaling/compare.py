"""Time per step of this checkout against another one, in one paired run.

    python -m scaling.compare --base ../pdem-old [--rounds 3] [--blocks 100000] [--steps 200]

Runs this checkout's `scaling.bench` alternately on the other checkout's pdem (``--base``,
its folder as ``PYTHONPATH``) and on this one's, ``--rounds`` times each, in alternating
order, so that the machine's drift falls on both alike. Reports, for the bonded specimen
of --blocks blocks and for the paper job (to complete failure), the median time per step
of each checkout and their ratio (this / base), in wall time and in CPU time (which other
jobs on a shared machine disturb less; the paper job's is that of its whole process, set-up
included). Results go to scaling/results/compare.json.

On a machine shared with other jobs, separate processes a minute apart see different loads
(the ratio of two such runs has moved by 10-30 % here); ``--paired`` also runs `scaling.paired`,
both checkouts' pdem in one process stepped in turn, whose per-turn ratios share the load.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def bench(tree: str, blocks: int, steps: int, repeats: int) -> dict:
    """One run of this checkout's `scaling.bench` on the pdem of ``tree``: bonded and paper
    time per step, in wall and CPU time."""
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "bench.json")
        env = dict(os.environ, PYTHONPATH=tree)
        subprocess.run([sys.executable, os.path.join(ROOT, "scaling", "bench.py"), "--blocks", str(blocks),
                        "--steps", str(steps), "--repeats", str(repeats), "--paper-repeats", "1", "--out", out],
                       cwd=tree, env=env, check=True, stdout=subprocess.DEVNULL)
        with open(out) as fh:
            r = json.load(fh)
    b, q = r["bonded"], r["paper"]
    return {"bonded_s_per_step": blocks / b["block_steps_per_s_median"],
            "bonded_cpu_s_per_step": blocks / b["block_steps_per_cpu_s_median"],
            "paper_s_per_step": q["run_wall_s_median"] / q["steps"],
            "paper_cpu_s_per_step": q["process_cpu_s_median"] / q["steps"], "paper_steps": q["steps"]}


def _commit(tree: str) -> str:
    r = subprocess.run(["git", "-C", tree, "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    dirty = subprocess.run(["git", "-C", tree, "status", "--porcelain", "--untracked-files=no", "pdem"],
                           capture_output=True, text=True).stdout.strip()
    return r.stdout.strip() + ("+changes" if dirty else "")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--base", required=True, help="the other checkout (its root folder)")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--blocks", type=int, default=100000)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--paired", action="store_true", help="also run scaling.paired (both in one process, in turn)")
    p.add_argument("--out", default=os.path.join(ROOT, "scaling", "results", "compare.json"))
    a = p.parse_args(argv)
    base = os.path.abspath(a.base)
    runs = {"base": [], "this": []}
    load0 = os.getloadavg()
    for r in range(a.rounds):
        order = (("base", base), ("this", ROOT)) if r % 2 == 0 else (("this", ROOT), ("base", base))
        for name, tree in order:
            runs[name].append(bench(tree, a.blocks, a.steps, a.repeats))
            x = runs[name][-1]
            print(f"round {r + 1} {name}: bonded {x['bonded_s_per_step'] * 1e3:.2f} ms/step "
                  f"(CPU {x['bonded_cpu_s_per_step'] * 1e3:.2f}), paper {x['paper_s_per_step'] * 1e6:.1f} us/step "
                  f"(process CPU {x['paper_cpu_s_per_step'] * 1e6:.1f})", flush=True)
    res = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "base": base, "blocks": a.blocks, "rounds": a.rounds,
           "commit": _commit(ROOT), "base_commit": _commit(base),
           "load_average": {"before": load0, "after": os.getloadavg()}, "runs": runs}
    for key in ("bonded_s_per_step", "paper_s_per_step", "bonded_cpu_s_per_step", "paper_cpu_s_per_step"):
        med = {name: statistics.median(x[key] for x in runs[name]) for name in runs}
        res[key] = {**med, "ratio": med["this"] / med["base"]}
        print(f"{key}: base {med['base']:.4g}, this {med['this']:.4g}, this/base {med['this'] / med['base']:.3f}")
    if a.paired:
        with tempfile.TemporaryDirectory() as tmp:
            out = os.path.join(tmp, "paired.json")
            subprocess.run([sys.executable, "-m", "scaling.paired", "--base", base, "--blocks", str(a.blocks),
                            "--out", out], cwd=ROOT, check=True)
            with open(out) as fh:
                res["paired"] = json.load(fh)
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as fh:
        json.dump(res, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())

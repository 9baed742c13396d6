"""Digests of the reference jobs: state_sha256, history and crack events, on several rank counts.

A change that is meant to leave the physics alone (a reorganisation, a faster kernel) must
leave every digest as it was::

    python scripts/digests.py --ranks 1 2 3 --out /tmp/before.json      # on the old commit
    python scripts/digests.py --ranks 1 2 3 --check /tmp/before.json    # on the new one

Each job runs through ``pdem run`` (under ``--mpirun`` for more than one rank) into a
temporary folder; the history digest is the SHA-256 of every ``history/*`` dataset of
results.h5 in name order, the events digest that of every ``events/*`` dataset. A restart
case runs the job to a checkpoint, resumes it, and digests the result (state, history and
events: they must equal the uninterrupted run's). Exit status 1 when ``--check`` finds a
difference.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time

import h5py
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

# name: (job file, overrides); small enough to run in a minute, each reaching cracks and contacts.
# The paper jobs use the `yield` law; the reference digests are those of `brittle` (BRITTLE), the law
# whose results every change since 83b80bc has kept bitwise.
BRITTLE = "material.interface_law='brittle'"
JOBS = {
    "lubricated-full": ("jobs/paper-compression-lubricated.toml", [BRITTLE]),
    "frictional": ("jobs/paper-compression-frictional.toml",
                   [BRITTLE, "specimen.n_blocks=300", "loading.max_strain=0.004", "output.frame_strain=0.001"]),
    "fixed": ("jobs/paper-compression-fixed.toml",
              [BRITTLE, "specimen.n_blocks=300", "loading.max_strain=0.004", "output.frame_strain=0.001"]),
    "tension": ("jobs/paper-tension.toml", [BRITTLE, "specimen.n_blocks=300", "output.frame_strain=0.0001"]),
    "adaptive": ("jobs/paper-compression-lubricated-adaptive.toml",
                 [BRITTLE, "specimen.n_blocks=300", "loading.max_strain=0.003", "output.frame_strain=0.001"]),
    "brazilian": ("jobs/brazilian-disc.toml", ["solver.max_steps=6000"]),
    "bending": ("jobs/three-point-bending.toml", ["solver.max_steps=6000"]),
    # the other interface laws (softening with a strength spread), and sticking friction
    "softening": ("jobs/paper-compression-lubricated.toml",
                  ["material.interface_law='softening'", "material.fracture_energy=100",
                   "material.shear_fracture_energy=1000", "material.strength_spread=0.2", "specimen.n_blocks=300",
                   "loading.strain_rate=2", "solver.max_steps=8000"]),
    "yield": ("jobs/paper-compression-lubricated.toml",
              ["material.interface_law='yield'", "specimen.n_blocks=300", "loading.strain_rate=2",
               "solver.max_steps=8000"]),
    "spring-friction": ("jobs/paper-compression-frictional.toml",
                        ["contact.friction_model='spring'", "solver.damping='local'", "specimen.n_blocks=300",
                         "loading.max_strain=0.004", "output.frame_strain=0.001"]),
}
RESTART = ("frictional", ["solver.max_steps=3000"])  # stop early, then resume to the end


def digest_file(path: str) -> dict:
    out = {}
    with h5py.File(path, "r") as h5:
        for group in ("history", "events"):
            h = hashlib.sha256()
            for name in sorted(h5[group]):
                h.update(name.encode())
                h.update(np.ascontiguousarray(h5[group][name][()]).tobytes())
            out[group] = h.hexdigest()
    return out


def run(cmd: list[str]):
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"failed ({r.returncode}): {shlex.join(cmd)}\n{r.stderr[-2000:]}")


def pdem_cmd(ranks: int, mpirun: str) -> list[str]:
    """The pdem command on ``ranks`` ranks; --oversubscribe only when they outnumber the cores."""
    exe = os.path.join(os.path.dirname(sys.executable), "pdem")
    launcher = shlex.split(mpirun)
    if ranks > (os.cpu_count() or 1) and "--oversubscribe" not in launcher:
        launcher.append("--oversubscribe")
    return ([exe] if ranks == 1 else launcher + ["-n", str(ranks), exe])


def one(name: str, ranks: int, mpirun: str, tmp: str) -> dict:
    job, sets = JOBS[name]
    out = os.path.join(tmp, f"{name}-{ranks}")
    args = [a for s in sets for a in ("--set", s)]
    run(pdem_cmd(ranks, mpirun) + ["run", job, "--out", out, "--overwrite", "--quiet"] + args)
    with open(os.path.join(out, "summary.json")) as fh:
        s = json.load(fh)
    return {"state_sha256": s["state_sha256"], "steps": s["steps"], **digest_file(os.path.join(out, "results.h5"))}


def restart(ranks: int, mpirun: str, tmp: str) -> dict:
    name, stop = RESTART
    job, sets = JOBS[name]
    out = os.path.join(tmp, f"restart-{ranks}")
    args = [a for s in sets for a in ("--set", s)]
    run(pdem_cmd(ranks, mpirun) + ["run", job, "--out", out, "--overwrite", "--quiet",
                                   "--set", "output.checkpoint_every=1000"] + args + [a for s in stop for a in ("--set", s)])
    run(pdem_cmd(ranks, mpirun) + ["resume", out, "--quiet", "--set", "solver.max_steps=2000000"])
    with open(os.path.join(out, "summary.json")) as fh:
        s = json.load(fh)
    return {"state_sha256": s["state_sha256"], "steps": s["steps"], **digest_file(os.path.join(out, "results.h5"))}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    p.add_argument("--jobs", nargs="+", default=list(JOBS), choices=list(JOBS))
    p.add_argument("--mpirun", default=os.environ.get("MPIRUN", "mpirun" + (" --allow-run-as-root" if os.geteuid() == 0
                                                                            else "")),
                   help="the launcher (--oversubscribe is added for more ranks than cores)")
    p.add_argument("--out", help="write the digests to this JSON file")
    p.add_argument("--check", help="compare with the digests in this JSON file")
    a = p.parse_args(argv)
    res = {}
    with tempfile.TemporaryDirectory(prefix="pdem-digests-") as tmp:
        for ranks in a.ranks:
            for name in a.jobs:
                t0 = time.perf_counter()
                res[f"{name}@{ranks}"] = one(name, ranks, a.mpirun, tmp)
                print(f"{name}@{ranks}: {res[f'{name}@{ranks}']['state_sha256'][:16]} "
                      f"({time.perf_counter() - t0:.0f} s)", flush=True)
            if RESTART[0] in a.jobs:
                res[f"restart@{ranks}"] = restart(ranks, a.mpirun, tmp)
                print(f"restart@{ranks}: {res[f'restart@{ranks}']['state_sha256'][:16]}", flush=True)
    for name in a.jobs:  # every rank count gives the same digests
        seen = {json.dumps(res[f"{name}@{r}"], sort_keys=True) for r in a.ranks}
        if len(seen) > 1:
            print(f"{name}: the digests differ between rank counts {a.ranks}")
            return 1
    for r in a.ranks:  # the restarted run ends as the uninterrupted one, history and events included
        key = f"restart@{r}"
        if key in res and res[key] != res[f"{RESTART[0]}@{r}"]:
            print(f"{key}: differs from the uninterrupted {RESTART[0]}@{r}")
            return 1
    if a.out:
        with open(a.out, "w") as fh:
            json.dump(res, fh, indent=1, sort_keys=True)
    if a.check:
        with open(a.check) as fh:
            ref = json.load(fh)
        # what both have (an older file may lack a digest this script now takes)
        bad = [k for k in res if k in ref and any(ref[k][d] != res[k][d] for d in ref[k] if d in res[k])]
        for k in bad:
            print(f"{k}: {ref[k]} -> {res[k]}")
        print(f"{len(res) - len(bad)} of {len(res)} digests unchanged")
        return 1 if bad else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())

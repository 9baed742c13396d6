"""YADE's CPM concrete law in uniaxial tension and compression: rerun and tabulate.

    python docs/scripts/yade_cpm.py                  # rerun YADE, rewrite docs/data/yade-cpm-*.csv
    python docs/scripts/yade_cpm.py --from-csv       # no YADE: the numbers from the committed csv files
    python docs/scripts/yade_cpm.py --from-data DIR  # the numbers (and csv) from an earlier run's DIR

Runs YADE's shipped example examples/concrete/uniax.py (Debian package ``yade``; the
hyperboloid specimen of CpmMat spheres, strained along its axis by UniaxialStrainer) under
``yade-batch -j1`` with a two-line parameter table, one job in tension (doModes=1) and one
in compression (doModes=2). The script's own sequence, tension and then compression in one
process, aborts at the switch (boost bad_weak_ptr after O.loadTmp in a second thread), and
``yade -n -x`` aborts as well; two separate jobs avoid both. The two jobs share the sphere
packing, which the example caches in /tmp/triaxPackCache.sqlite. The packing of the
committed data is docs/data/yade-cpm-packing.sqlite: it is copied there first (replacing
that cache), so a rerun gives the committed curves again. --fresh-packing removes the
cache instead: the example then makes a new random packing (about 30 s), which changes
the numbers by up to some 15 % (docs/data/README.md), and it is kept as the new
docs/data/yade-cpm-packing.sqlite unless --no-write.

One change to a copy of the example, unless --tension-stop 0.5: the example ends the
tension run once the stress has fallen below 0.5 of its peak; the copy ends it below
--tension-stop (default 0.1) of the peak, to show the softening further. Nothing else is
changed; the compression run is the example's as shipped.

The data the example saves (plot.saveGnuplot: <id>.data.bz2, columns eps, sigma, ...) are
written, decimated to at most --rows rows, to docs/data/yade-cpm-compression.csv and
docs/data/yade-cpm-tension.csv: columns strain and stress [Pa], both positive in the
loading sense (YADE's sign: negative in compression). Then the numbers are printed: fc,
ft, fc/ft, the strains at the peaks, the initial modulus, and the softening branches as
the strains where the stress has fallen to given fractions of the peak.

Standard library and numpy only; YADE is needed only for a rerun.
"""
from __future__ import annotations

import argparse
import bz2
import datetime
import glob
import gzip
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.normpath(os.path.join(HERE, "..", "data"))
MODES = ("compression", "tension")
FRACTIONS = (0.9, 0.75, 0.5, 0.25, 0.1)
STOP_LINE = "minMaxRatio = 0.5 if mode == 'tension' else 0.5"
PACK_CACHE = "/tmp/triaxPackCache.sqlite"
PACKING = os.path.join(DATA, "yade-cpm-packing.sqlite")


def find_example() -> str | None:
    for pattern in ("/usr/share/doc/yade*/examples/concrete/uniax.py",
                    "/usr/share/doc/yade*/examples/concrete/uniax.py.gz"):
        hits = sorted(glob.glob(pattern))
        if hits:
            return hits[0]
    return None


def read_text(path: str) -> str:
    opener = gzip.open if path.endswith(".gz") else open
    with opener(path, "rt", encoding="utf-8") as fh:
        return fh.read()


def example_parameters(source: str) -> dict:
    """The defaults of the example's readParamsFromTable(...) block, as written there."""
    m = re.search(r"readParamsFromTable\((.*?)\n\)", source, re.DOTALL)
    out = {}
    for line in (m.group(1).splitlines() if m else []):
        line = line.split("#", 1)[0].strip().rstrip(",")
        if "=" in line and not line.startswith(("noTableOk", "doModes")):
            k, v = line.split("=", 1)
            out[k.strip()] = v.strip()
    cpm = re.search(r"CpmMat\((.*?)\)\n", source, re.DOTALL)
    if cpm:
        d = re.search(r"density\s*=\s*([0-9.eE+-]+)", cpm.group(1))
        if d:
            out["density"] = d.group(1)
    return out


def yade_version(batch: str) -> str:
    try:
        out = subprocess.run([batch, "--version"], capture_output=True, text=True, timeout=120).stdout
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    m = re.search(r"Yade version:\s*([^,\s]+)", out)
    return m.group(1) if m else "unknown"


def run_yade(args, workdir: str) -> dict:
    """Run the two jobs in workdir; return the facts for the csv headers."""
    example = args.example or find_example()
    if example is None or not os.path.exists(example):
        sys.exit("yade_cpm: examples/concrete/uniax.py not found (apt-get install yade), or give --example")
    batch = shutil.which(args.yade_batch)
    if batch is None:
        sys.exit(f"yade_cpm: {args.yade_batch} not found (apt-get install yade)")
    source = read_text(example)
    script = source
    if args.tension_stop != 0.5:
        if STOP_LINE not in source:
            sys.exit("yade_cpm: the example's tension stop line was not found; use --tension-stop 0.5")
        script = source.replace(STOP_LINE, f"minMaxRatio = {args.tension_stop!r} if mode == 'tension' else 0.5")
    with open(os.path.join(workdir, "uniax.py"), "w", encoding="utf-8") as fh:
        fh.write(script)
    with open(os.path.join(workdir, "uniax-modes.table"), "w") as fh:
        fh.write("description doModes\ntension 1\ncompression 2\n")
    if args.fresh_packing:
        if os.path.exists(PACK_CACHE):
            os.remove(PACK_CACHE)
    elif os.path.exists(args.packing):
        shutil.copyfile(args.packing, PACK_CACHE)
        print(f"yade_cpm: packing {args.packing} -> {PACK_CACHE}", flush=True)
    command = [batch, "-j1", "uniax-modes.table", "uniax.py"]
    print("yade_cpm: running", " ".join(command), "in", workdir, flush=True)
    t0 = time.time()
    proc = subprocess.run(command, cwd=workdir, capture_output=True, text=True)
    wall = time.time() - t0
    with open(os.path.join(workdir, "batch.out"), "w") as fh:
        fh.write(proc.stdout + proc.stderr)
    if proc.returncode != 0:
        sys.exit(f"yade_cpm: yade-batch exited {proc.returncode}; see {workdir}/batch.out and the job logs")
    return {"version": yade_version(batch), "example": example, "params": example_parameters(source),
            "command": "yade-batch -j1 uniax-modes.table uniax.py (table: description doModes / "
                       "tension 1 / compression 2)",
            "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "wall_s": wall, "tension_stop": args.tension_stop}


def job_facts(workdir: str, mode: str) -> dict:
    """Duration and the packing line of a job's log."""
    facts = {}
    log = os.path.join(workdir, f"uniax.py.{mode}.log")
    if os.path.exists(log):
        with open(log, errors="replace") as fh:
            text = fh.read()
        m = re.search(r"duration:\s*(\S+)", text)
        facts["duration"] = m.group(1) if m else "?"
        m = re.search(r"(Found suitable packing[^\n]*|No suitable packing[^\n]*)", text)
        facts["packing"] = m.group(1) if m else "?"
        m = re.search(r"Yade (\d{4}\.\d+\w*)", text)
        if m:
            facts["version"] = m.group(1)
    return facts


def load_yade_data(workdir: str, mode: str):
    hits = sorted(glob.glob(os.path.join(workdir, f"*{mode}.data.bz2")))
    if not hits:
        sys.exit(f"yade_cpm: no *{mode}.data.bz2 in {workdir}")
    with bz2.open(hits[-1], "rt") as fh:
        names = fh.readline().lstrip("#").split()
        rows = np.loadtxt(fh, ndmin=2)
    col = {n: rows[:, i] for i, n in enumerate(names)}
    sign = -1.0 if mode == "compression" else 1.0
    return sign * col["eps"], sign * col["sigma"], hits[-1]


def decimate(strain, stress, rows: int):
    """At most ``rows`` rows, evenly by index, keeping the first, the peak and the last."""
    n = len(strain)
    if n <= rows:
        return strain, stress
    keep = set(np.linspace(0, n - 1, rows - 1).round().astype(int).tolist())
    keep.add(int(np.argmax(stress)))
    idx = np.array(sorted(keep))
    return strain[idx], stress[idx]


def write_csv(path: str, mode: str, strain, stress, info: dict, facts: dict, n_raw: int):
    p = info.get("params", {})
    params = ", ".join(f"{k}={v}" for k, v in p.items())
    stop = ("ends once below 0.5 of the peak (as shipped)" if mode == "compression" or info["tension_stop"] == 0.5
            else f"ends once below {info['tension_stop']} of the peak (example: 0.5; the one change to the copy)")
    stop += ", a check made every 4 s of wall time, so the record ends somewhat lower (and varies with the machine)"
    lines = [
        f"YADE {facts.get('version', info['version'])}, CPM concrete law (CpmMat, Law2_ScGeom_CpmPhys_Cpm): "
        f"uniaxial {mode}, examples/concrete/uniax.py ({info['example']})",
        f"command: {info['command']}; job {mode} (doModes={1 if mode == 'tension' else 2}), "
        f"duration {facts.get('duration', '?')}",
        f"date: {info['date']}",
        f"parameters (the example's defaults): {params}",
        f"specimen: hyperboloid of length L = specimenLength, end radius 0.25 L, waist radius 0.17 L, "
        f"spheres of sphereRadius; {facts.get('packing', '')}",
        f"stress = strainer.avgStress (end force / smallest cross-section), strain = strainer.strain; "
        f"both positive in the loading sense; run {stop}",
        f"{len(strain)} of {n_raw} rows{' (decimated)' if len(strain) < n_raw else ''}; "
        f"rerun: python docs/scripts/yade_cpm.py",
    ]
    with open(path, "w") as fh:
        for line in lines:
            fh.write("# " + line + "\n")
        fh.write("strain,stress_Pa\n")
        for e, s in zip(strain, stress):
            fh.write(f"{e + 0.0:.6e},{s + 0.0:.6e}\n")


def read_csv(path: str):
    """strain, stress of one of the csv files written here (comment lines, then a header)."""
    with open(path) as fh:
        rows = [ln for ln in fh if ln.strip() and not ln.startswith("#")][1:]
    d = np.array([[float(x) for x in ln.split(",")[:2]] for ln in rows])
    return d[:, 0], d[:, 1]


def branch(strain, stress, fractions=FRACTIONS):
    """Post-peak strains where the stress first falls to each fraction of the peak (None
    where the record ends before), by linear interpolation."""
    i = int(np.argmax(stress))
    peak = stress[i]
    out = {}
    for f in fractions:
        below = np.nonzero(stress[i:] <= f * peak)[0]
        if len(below) == 0:
            out[f] = None
            continue
        j = i + int(below[0])
        e0, e1, s0, s1 = strain[j - 1], strain[j], stress[j - 1], stress[j]
        out[f] = float(e0 + (f * peak - s0) * (e1 - e0) / (s1 - s0)) if s1 != s0 else float(e1)
    return out


def numbers(curves: dict) -> dict:
    out = {}
    for mode, (e, s) in curves.items():
        i = int(np.argmax(s))
        pre = (s[:i + 1] > 0) & (s[:i + 1] <= 0.3 * s[i]) & (e[:i + 1] > 0)
        modulus = float(np.polyfit(e[:i + 1][pre], s[:i + 1][pre], 1)[0]) if pre.sum() >= 2 else float("nan")
        work = float(np.sum(0.5 * (s[1:] + s[:-1]) * np.diff(e)))
        out[mode] = {"peak_Pa": float(s[i]), "strain_at_peak": float(e[i]), "modulus_Pa": modulus,
                     "branch": branch(e, s), "last": (float(e[-1]), float(s[-1] / s[i])), "work_J_m3": work}
    return out


def report(nums: dict):
    c, t = nums["compression"], nums["tension"]
    print(f"compressive strength fc = {c['peak_Pa'] / 1e6:.2f} MPa at strain {c['strain_at_peak']:.3e}")
    print(f"tensile strength     ft = {t['peak_Pa'] / 1e6:.3f} MPa at strain {t['strain_at_peak']:.3e}")
    print(f"fc/ft = {c['peak_Pa'] / t['peak_Pa']:.2f}; initial modulus (to 0.3 of the peak): compression "
          f"{c['modulus_Pa'] / 1e9:.1f} GPa, tension {t['modulus_Pa'] / 1e9:.1f} GPa")
    for mode, n in (("tension", t), ("compression", c)):
        print(f"{mode} softening: stress/peak -> strain (strain/strain_at_peak)")
        for f, e in n["branch"].items():
            print(f"   {f:4.2f}  " + ("beyond the record" if e is None
                                      else f"{e:.3e} ({e / n['strain_at_peak']:.2f})"))
        print(f"   record ends at strain {n['last'][0]:.3e}, stress/peak {n['last'][1]:.3f}; "
              f"work density to there {n['work_J_m3']:.0f} J/m^3")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="Without --from-csv or --from-data: needs yade-batch (Debian: yade).",
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--from-csv", action="store_true",
                    help="no run: read docs/data/yade-cpm-{compression,tension}.csv and print the numbers")
    ap.add_argument("--from-data", metavar="DIR",
                    help="no run: take the *.data.bz2 files and job logs of an earlier run in DIR")
    ap.add_argument("--workdir", help="where YADE runs (default: a new temporary folder, kept)")
    ap.add_argument("--example", help="path of uniax.py (default: /usr/share/doc/yade*/examples/concrete/)")
    ap.add_argument("--yade-batch", default="yade-batch", help="the yade-batch program (default: %(default)s)")
    ap.add_argument("--tension-stop", type=float, default=0.1,
                    help="end tension below this fraction of the peak (default %(default)s; 0.5 = the example)")
    ap.add_argument("--packing", default=PACKING,
                    help=f"the packing to run on, copied to {PACK_CACHE} (default: docs/data/yade-cpm-packing.sqlite)")
    ap.add_argument("--fresh-packing", action="store_true",
                    help=f"remove {PACK_CACHE} first: a new random packing (other numbers), kept as --packing")
    ap.add_argument("--rows", type=int, default=300, help="at most this many csv rows per curve (default %(default)s)")
    ap.add_argument("--data-dir", default=DATA, help="where the csv files go (default: docs/data)")
    ap.add_argument("--no-write", action="store_true", help="print the numbers only")
    args = ap.parse_args(argv)

    paths = {m: os.path.join(args.data_dir, f"yade-cpm-{m}.csv") for m in MODES}
    if args.from_csv:
        report(numbers({m: read_csv(paths[m]) for m in MODES}))
        return 0
    if args.from_data:
        workdir = args.from_data
        example = args.example or find_example()
        info = {"version": "unknown", "example": example or "?",
                "params": example_parameters(read_text(example)) if example else {},
                "command": "yade-batch -j1 uniax-modes.table uniax.py (table: description doModes / "
                           "tension 1 / compression 2)",
                "date": datetime.datetime.fromtimestamp(
                    os.path.getmtime(glob.glob(os.path.join(workdir, "*.data.bz2"))[0]),
                    datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
                "tension_stop": args.tension_stop}
    else:
        workdir = args.workdir or tempfile.mkdtemp(prefix="yade-cpm-")
        os.makedirs(workdir, exist_ok=True)
        info = run_yade(args, workdir)
        print(f"yade_cpm: YADE {info['version']}, {info['wall_s']:.0f} s in all", flush=True)
        if args.fresh_packing and not args.no_write and os.path.exists(PACK_CACHE):
            shutil.copyfile(PACK_CACHE, args.packing)
            print(f"yade_cpm: the new packing -> {args.packing}")
    curves = {}
    for mode in MODES:
        e, s, src = load_yade_data(workdir, mode)
        facts = job_facts(workdir, mode)
        print(f"yade_cpm: {mode}: {src}, {len(e)} rows, job duration {facts.get('duration', '?')}")
        curves[mode] = (e, s)
        if not args.no_write:
            de, ds = decimate(e, s, args.rows)
            os.makedirs(args.data_dir, exist_ok=True)
            write_csv(paths[mode], mode, de, ds, info, facts, len(e))
            print(f"yade_cpm: wrote {paths[mode]} ({len(de)} rows)")
    report(numbers(curves))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Reproduce the paper's experiments (Lee, Rhie & Kim 2003, §4) and the figures of docs/validation.md.

Runs every paper job of jobs/ and the checks around them, into results/paper/<name>/,
a few at a time on the available cores, as one sweep of named points (`pdem.study.sweep`: the
table in results/paper/sweep.csv, interrupted runs resume), then draws the figures into docs/figures/ (PNG)
and writes the numbers to results/paper/summary.json and summary.md::

    python scripts/paper.py                  # everything (make paper)
    python scripts/paper.py --parallel 1 --ranks 2   # one job at a time, each on mpirun -n 2
    python scripts/paper.py --fresh          # run everything again (default: keep the finished runs whose
                                             # effective job has not changed, as `pdem sweep` does)
    python scripts/paper.py --only size,tension --no-figures

The runs (name: job file and --set overrides):

- ``lubricated``, ``frictional``, ``fixed``: jobs/paper-compression-*.toml (Figs. 7-9);
  ``<end>-seed2``, ``<end>-seed3``: the same with specimen.seed 2 and 3 (the scatter);
- ``tension``: jobs/paper-tension.toml (Fig. 11); ``tension-cXX``: the same with
  ``--set material.cohesion=XXe6`` for XX in COHESIONS_MPA (Fig. 12 varies the cohesion);
- ``size-hHHH`` and ``size-w050-hHHH``: jobs/paper-size-*.toml (Fig. 10);
- ``qs-slow`` and ``qs-slow4`` (platen speed / 2 and / 4: loading.strain_rate 0.1 and 0.05), ``qs-damp0.5`` and
  ``qs-damp2`` (solver.damping_ratio 0.25 and 1.0, i.e. the damping alpha x0.5 and x2):
  the lubricated job, for the quasi-static checks;
- ``blocks-NNNN``, ``blocks-NNNN-seed2``: the lubricated job with specimen.n_blocks = NNNN (block-size
  study; 626 blocks is ``lubricated`` and ``lubricated-seed2``);
- ``brittle-*``: the end conditions, tension and the size series again under
  ``material.interface_law = "brittle"`` (the paper jobs use ``yield``, docs/model.md says why);
- ``concrete-*``: the calibrated concrete (jobs/concrete-*.toml, scripts/paper_concrete.py): three
  end conditions and direct tension on three specimens each, the size series, lateral control;
- the elastic constants of the assembly from docs/scripts/elastic.py.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import paper_concrete

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, ROOT)
OUT = os.path.join(ROOT, "results", "paper")
FIGS = os.path.join(ROOT, "docs", "figures")
LUB = "jobs/paper-compression-lubricated.toml"
TEN = "jobs/paper-tension.toml"
# 0.2x to 2x the paper's 13.8 MPa; the lowest allowed is tensile_strength * friction = 2.07 MPa
COHESIONS_MPA = (2.76, 4.14, 6.9, 13.8, 27.6)
SEEDS = (2, 3)  # other specimens (specimen.seed) of the three end conditions: the scatter
BLOCK_COUNTS = (300, 626, 1250, 2500)
HEIGHTS = (50, 100, 200)


def runs() -> dict[str, tuple[str, list[str]]]:
    """name -> (job file relative to ROOT, --set overrides), in the order they are started."""
    r = {}
    # the long ones first, so that two workers finish together
    for n in sorted(BLOCK_COUNTS, reverse=True):
        if n != 626:
            r[f"blocks-{n:04d}"] = (LUB, [f"specimen.n_blocks={n}"])
            r[f"blocks-{n:04d}-seed2"] = (LUB, [f"specimen.n_blocks={n}", "specimen.seed=2"])
    for w in ("", "-w050"):
        for h in HEIGHTS:
            r[f"size{w}-h{h:03d}"] = (f"jobs/paper-size{w}-h{h:03d}.toml", [])
    for end in ("lubricated", "frictional", "fixed"):
        r[end] = (f"jobs/paper-compression-{end}.toml", [])
    for end in ("lubricated", "frictional", "fixed"):
        for s in SEEDS:
            r[f"{end}-seed{s}"] = (f"jobs/paper-compression-{end}.toml", [f"specimen.seed={s}"])
    r["qs-slow"] = (LUB, ["loading.strain_rate=0.1"])
    r["qs-slow4"] = (LUB, ["loading.strain_rate=0.05"])
    r["qs-damp0.5"] = (LUB, ["solver.damping_ratio=0.25"])
    r["qs-damp2"] = (LUB, ["solver.damping_ratio=1.0"])
    r["tension"] = (TEN, [])
    for c in COHESIONS_MPA:
        if c != 13.8:
            r[f"tension-c{c:05.2f}"] = (TEN, [f"material.cohesion={c}e6"])
    brittle = ["material.interface_law='brittle'"]
    for end in ("lubricated", "frictional", "fixed"):
        r[f"brittle-{end}"] = (f"jobs/paper-compression-{end}.toml", brittle)
    r["brittle-tension"] = (TEN, brittle)
    for h in HEIGHTS:
        r[f"brittle-size-h{h:03d}"] = (f"jobs/paper-size-h{h:03d}.toml", brittle)
    r.update(paper_concrete.runs())
    return r


def study(todo: dict):
    """The runs as a sweep of named points (pdem/study/sweep.py): each a `pdem run` into OUT/<name>/."""
    from pdem.config import parse_override
    from pdem.study.sweep import named_points
    points = {}
    for name, (job, sets) in todo.items():
        values = {}
        for text in sets:
            section, key, value = parse_override(text)
            values[f"{section}.{key}"] = value
        points[name] = (os.path.join(ROOT, job), values)
    return named_points(points, path="scripts/paper.py")


def elastic():
    """E and nu of the assembly, from docs/scripts/elastic.py (its printed lines)."""
    p = subprocess.run([sys.executable, "docs/scripts/elastic.py"], cwd=ROOT, capture_output=True, text=True,
                       check=True)
    words = p.stdout.split()
    val = lambda w: float(words[words.index(w) + 1])  # noqa: E731
    return {"E_nominal_GPa": val("E_nominal"), "E_interior_GPa": val("E_interior"), "nu_interior": val("nu"),
            "bond_kn_N_per_m": val("interface"), "contact_stiffness_N_per_m": float(words[-1])}


# ---------------------------------------------------------------- numbers

def gauge(name):
    """Stress [Pa] and interior strains (axial, lateral; loading sense positive) at the frames up to the peak.

    The interior strain is the slope of the block displacements (since frame 0) against position, fitted
    over the blocks whose centroid starts in the middle half of the height (0.25 h < y < 0.75 h): a gauge
    that, like an extensometer, leaves out the platen contacts.
    """
    import numpy as np
    from pdem import plot
    r = plot.Run(os.path.join(OUT, name))
    x0 = r.frame(0, fields=("position",))["position"]
    h = x0[:, 1].max() - x0[:, 1].min()
    y0 = x0[:, 1] - x0[:, 1].min()
    mid = (y0 > 0.25 * h) & (y0 < 0.75 * h)
    rows = []
    for k in range(1, plot.frame_after_peak(r.frame_steps, r.peak_step) + 1):
        fr = r.frame(k, fields=("position",))
        u = fr["position"] - x0
        ey = np.polyfit(x0[mid, 1], u[mid, 1], 1)[0]
        ex = np.polyfit(x0[mid, 0], u[mid, 0], 1)[0]
        sign = 1.0 if fr["stress"] * ey >= 0 else -1.0  # compression: stress > 0 with ey < 0
        rows.append((fr["stress"], sign * ey, sign * ex, fr["step"] <= r.peak_step))
    return np.array(rows)



def numbers(names):
    import numpy as np
    from pdem import api
    out = {}
    for n in names:
        if n == "concrete-beam":
            continue  # a group-loaded test, measured by its load (scripts/paper_concrete.py)
        r = api.read_results(os.path.join(OUT, n))
        h = r.history
        s, e, d = h["stress"], h["strain"], h["platen_displacement"]
        i = int(np.argmax(s))
        row = {"peak_MPa": s[i] / 1e6, "strain_at_peak": float(e[i]), "n_blocks": r.summary["n_blocks"],
               "steps": r.summary["steps"], "wall_s": r.summary["wall_s"], "stop": r.summary["stop_reason"],
               "cracks": r.summary["cracked_interfaces"]}
        # secant modulus at 30 % of the peak, linearity at 60/75/90 % (secant there over the 30 % one)
        pre = slice(0, i + 1)
        for f in (0.3, 0.6, 0.75, 0.9):
            j = int(np.flatnonzero(s[pre] >= f * s[i])[0])
            row[f"secant_{int(f * 100)}_GPa"] = s[j] / e[j] / 1e9 if e[j] > 0 else float("nan")
        # post-peak: displacement and strain beyond the peak where the stress falls to 50 % and 20 %
        for f in (0.5, 0.2):
            j = np.flatnonzero((np.arange(len(s)) > i) & (s < f * s[i]))
            row[f"post_{int(f * 100)}_mm"] = float((d[j[0]] - d[i]) * 1e3) if j.size else None
            row[f"post_{int(f * 100)}_strain"] = float(e[j[0]] - e[i]) if j.size else None
        ev = r.events
        springs = ev["step"][ev["kind"] == 0] if len(ev.get("step", ())) else []
        if len(springs):
            row["onset_fraction"] = float(np.interp(springs.min(), h["step"], s) / s[i])
        g = gauge(n)
        pre = g[g[:, 3] > 0]
        j = int(np.argmin(np.abs(pre[:, 0] - 0.4 * s[i]))) if len(pre) else None
        if j is not None and pre[j, 1] != 0:
            row["gauge_E_GPa"] = float(pre[j, 0] / pre[j, 1] / 1e9)
            row["gauge_nu"] = float(-pre[j, 2] / pre[j, 1])
        out[n] = row
    return out


def markdown(num, el):
    lines = ["| run | blocks | peak [MPa] | strain at peak [1e-3] | secant E at 30 % [GPa] | "
             "E_sec(90 %)/E_sec(30 %) | first spring failure / peak | gauge E at 40 % [GPa] | gauge nu | "
             "post-peak to 50 % [mm] | to 20 % [mm] | cracks | steps | wall [s] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    fmt = lambda v, p: "-" if v is None else f"{v:.{p}f}"  # noqa: E731
    for n, r in num.items():
        lines.append(f"| {n} | {r['n_blocks']} | {r['peak_MPa']:.2f} | {r['strain_at_peak'] * 1e3:.3f} | "
                     f"{r['secant_30_GPa']:.1f} | {r['secant_90_GPa'] / r['secant_30_GPa']:.2f} | "
                     f"{fmt(r.get('onset_fraction'), 2)} | {fmt(r.get('gauge_E_GPa'), 1)} | {fmt(r.get('gauge_nu'), 3)} | "
                     f"{fmt(r['post_50_mm'], 4)} | {fmt(r['post_20_mm'], 4)} | {r['cracks']} | {r['steps']} | "
                     f"{r['wall_s']:.1f} |")
    if "lubricated" in num:
        base = num["lubricated"]["peak_MPa"]
        lines += ["", "Peak change against `lubricated`:", ""]
        for n in ("qs-slow", "qs-slow4", "qs-damp0.5", "qs-damp2") + tuple(
                f"blocks-{b:04d}{s}" for b in BLOCK_COUNTS for s in ("", "-seed2")):
            if n in num:
                lines.append(f"- {n}: {100 * (num[n]['peak_MPa'] / base - 1):+.2f} %")
        for end in ("lubricated", "frictional", "fixed"):
            pk = [num[m]["peak_MPa"] for m in [end] + [f"{end}-seed{s}" for s in SEEDS] if m in num]
            if not pk:
                continue
            lines.append(f"- {end}, seeds 1-{len(pk)}: peaks " + ", ".join(f"{p:.2f}" for p in pk)
                         + f" MPa, mean {sum(pk) / len(pk):.2f} MPa")
        if "tension" in num:
            lines.append(f"- fc/ft (lubricated / tension): {base / num['tension']['peak_MPa']:.2f}")
    if el:
        lines += ["", "Elastic constants: " + ", ".join(f"{k} = {v:.4g}" for k, v in el.items())]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- figures

def figures(have, dpi):
    """The figures of docs/validation.md, as PNG in docs/figures/ (returns the paths)."""
    import numpy as np
    from matplotlib.figure import Figure
    from pdem import plot
    os.makedirs(FIGS, exist_ok=True)
    cache, written = {}, []

    def run(n):
        if n not in cache:
            cache[n] = plot.Run(os.path.join(OUT, n))
        return cache[n]

    def save(fig, stem):
        path = os.path.join(FIGS, f"{stem}.png")
        fig.savefig(path, dpi=dpi, bbox_inches="tight", pad_inches=0.05)
        written.append(path)

    def overlay(names, labels, stem, title, post=False, xmax=None):
        names = [n for n in names if n in have]
        if not names:
            return
        rs = [run(n) for n in names]
        labels = [labels[n] for n in names]
        fig = (plot.figure_post_peak if post else plot.figure_stress_strain)(rs, labels)
        ax = fig.axes[0]
        ax.set_title(title)
        if xmax:
            ax.set_xlim(0, xmax)
        save(fig, stem)

    ends = {"lubricated": "lubricated", "frictional": "frictional (μ = 0.3)", "fixed": "laterally fixed"}
    overlay(list(ends), ends, "ends-stress-strain", "compression, 150 × 300 mm, 626 blocks: end conditions")
    for n in ends:
        if n in have:
            r = run(n)
            k = plot.frame_after_peak(r.frame_steps, r.peak_step)
            for kk, tag in ((k, "post-peak"), (-1, "final")):
                save(plot.figure_cracks(r, ends[n], kk), f"cracks-{n}-{tag}")
    if "lubricated" in have:
        save(plot.figure_events(run("lubricated"), "lubricated"), "events-lubricated")
    for w, wl in (("", "100"), ("-w050", "50")):
        sz = {f"size{w}-h{h:03d}": f"h = {h} mm" for h in HEIGHTS}
        overlay(list(sz), sz, f"size{w}-stress-strain", f"size series, width {wl} mm, lubricated")
        overlay(list(sz), sz, f"size{w}-post-peak", f"size series, width {wl} mm: post-peak", post=True)
        if all(n in have for n in sz):
            fig = Figure(figsize=(6.4, 4.6), layout="constrained")
            ax = fig.add_subplot()
            for n in sz:
                g = gauge(n)
                g = g[g[:, 3] > 0]
                r = run(n)
                (line,) = ax.plot(np.r_[0, g[:, 1]] * 1e3, np.r_[0, g[:, 0]] / 1e6, "o-", ms=3,
                                  label=f"{sz[n]}: interior (gauge) strain")
                i = r.peak
                ax.plot(r.history["strain"][:i + 1] * 1e3, r.history["stress"][:i + 1] / 1e6, "--",
                        color=line.get_color(), lw=1, label=f"{sz[n]}: nominal (platen) strain")
            ax.set_xlabel("strain [10$^{-3}$]")
            ax.set_ylabel("stress [MPa]")
            ax.set_xlim(left=0)
            ax.set_ylim(bottom=0)
            ax.grid(True, color="#dddddd")
            ax.legend(frameon=False, fontsize=8)
            ax.set_title(f"size series, width {wl} mm: pre-peak, gauge against platen strain")
            save(fig, f"size{w}-gauge")
        for n in sz:
            if n in have:
                save(plot.figure_cracks(run(n), f"{sz[n]}, w = {wl} mm", -1), f"cracks-{n}-final")
    ten = {"tension": "C = 13.8 MPa (paper)"}
    ten.update({f"tension-c{c:05.2f}": f"C = {c:g} MPa" for c in COHESIONS_MPA if c != 13.8})
    order = sorted(ten, key=lambda n: float(ten[n].split()[2]))
    overlay(order, ten, "tension-cohesion", "direct tension: cohesion sweep")
    if "tension" in have:
        r = run("tension")
        save(plot.figure_cracks(r, "tension", plot.frame_after_peak(r.frame_steps, r.peak_step)),
             "cracks-tension-post-peak")
        save(plot.figure_cracks(r, "tension", -1), "cracks-tension-final")
    qs = {"lubricated": "paper job", "qs-slow": "platen speed / 2", "qs-slow4": "platen speed / 4", "qs-damp0.5": "damping × 0.5",
          "qs-damp2": "damping × 2"}
    overlay(list(qs), qs, "quasi-static", "lubricated compression: loading rate and damping")
    bl = {f"blocks-{b:04d}" if b != 626 else "lubricated": f"{b} blocks" for b in BLOCK_COUNTS}
    overlay(list(bl), bl, "blocks-stress-strain", "lubricated compression, 150 × 300 mm: block size")
    fig = Figure(figsize=(5.0, 3.6), layout="constrained")
    ax = fig.add_subplot()
    pk_all = []
    for seed, tag, lub in ((1, "", "lubricated"), (2, "-seed2", "lubricated-seed2")):
        pts = [(run(m).summary["n_blocks"], run(m).history["stress"].max() / 1e6)
               for m in (f"blocks-{b:04d}{tag}" if b != 626 else lub for b in BLOCK_COUNTS) if m in have]
        if pts:
            nb, pk = np.array(pts).T
            pk_all += list(pk)
            ax.semilogx(nb, pk, "o-", label=f"specimen seed {seed}")
    if pk_all:
        ax.legend(frameon=False)
        ax.set_xlabel("blocks in the 150 × 300 mm prism")
        ax.set_ylabel("peak stress [MPa]")
        ax.set_ylim(0, 1.15 * max(pk_all))
        ax.grid(True, color="#dddddd")
        ax.set_title("peak stress against block count (lubricated)")
        save(fig, "blocks-peak")
    law = {"lubricated": "yield (the paper jobs)", "brittle-lubricated": "brittle"}
    overlay(list(law), law, "law-compression", "lubricated compression: interface law")
    overlay(list(law), law, "law-compression-post-peak", "lubricated compression: interface law, post-peak",
            post=True)
    law = {"tension": "yield (the paper jobs)", "brittle-tension": "brittle"}
    overlay(list(law), law, "law-tension", "direct tension: interface law")
    sz = {f"brittle-size-h{h:03d}": f"h = {h} mm, brittle" for h in HEIGHTS}
    overlay(list(sz), sz, "brittle-size-post-peak", "size series (brittle), width 100 mm: post-peak", post=True)
    paper_concrete.figures(OUT, FIGS, have, save, run)
    peers = [os.path.join(OUT, n) for n in ("concrete-lubricated", "concrete-tension", "lubricated", "tension")
             if n in have]
    if peers:  # YADE's CPM concrete beside pdem's concrete and the paper jobs (docs/data/README.md)
        path = os.path.join(FIGS, "peer-yade.png")
        subprocess.run([sys.executable, os.path.join(ROOT, "docs", "scripts", "peer_figure.py"), "--x", "strain",
                        "--out", path, "--dpi", str(dpi)] + peers, cwd=ROOT, check=True)
        written.append(path)
    return written


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--parallel", type=int, default=0, help="jobs at once (default: cores / ranks)")
    ap.add_argument("--ranks", type=int, default=1, help="MPI ranks per job (mpirun -n)")
    ap.add_argument("--mpirun", default=os.environ.get("MPIRUN", "mpirun"), help="MPI launcher command")
    ap.add_argument("--only", default="", help="comma-separated name prefixes of the runs to do")
    ap.add_argument("--names", default="", help="comma-separated exact names of the runs to do")
    ap.add_argument("--fresh", action="store_true", help="run every job again (default: keep the finished runs "
                    "whose effective job is unchanged, resume stopped ones)")
    ap.add_argument("--reuse", action="store_true", help=argparse.SUPPRESS)  # the default now
    ap.add_argument("--no-figures", action="store_true")
    ap.add_argument("--dpi", type=int, default=90)
    a = ap.parse_args(argv)
    a.parallel = a.parallel or max(1, (os.cpu_count() or 2) // a.ranks)
    t0 = time.perf_counter()
    todo = runs()
    if a.only:
        pre = tuple(a.only.split(","))
        todo = {n: v for n, v in todo.items() if n.startswith(pre)}
    if a.names:  # in the order given
        todo = {n: todo[n] for n in a.names.split(",") if n in todo}
    from pdem.study.sweep import STAMP, read_json
    from pdem.study.sweep_run import Runner
    sweep = study(todo)
    if a.fresh:
        for n in todo:
            if os.path.exists(os.path.join(OUT, n, STAMP)):
                os.remove(os.path.join(OUT, n, STAMP))
    table = Runner(sweep, OUT, a.parallel, a.ranks, a.mpirun, log=lambda m: print(m, flush=True)).run()
    failed = [r for r in table.rows if r["status"] != "done"]
    for r in failed:
        print(f"[paper] {r['name']}: {r['status']}: {r['error']}", file=sys.stderr)
    if failed:
        return 1
    walls = {n: read_json(os.path.join(OUT, n, STAMP)).get("wall_s", 0.0) for n in todo}
    el = elastic() if not (a.only or a.names) else {}
    have = sorted(n for n in runs() if os.path.exists(os.path.join(OUT, n, "summary.json")))
    num = numbers(have)
    conc = paper_concrete.numbers(OUT, set(have))
    t_runs = time.perf_counter() - t0
    paths = [] if a.no_figures else figures(set(have), a.dpi)
    total = time.perf_counter() - t0
    summary = {"runs": num, "elastic": el, "wall_runs_s": t_runs, "wall_total_s": total,
               "parallel": a.parallel, "ranks": a.ranks, "figures": [os.path.relpath(p, ROOT) for p in paths],
               "run_wall_s": walls, "concrete": conc}
    with open(os.path.join(OUT, "summary.json"), "w") as fh:
        json.dump(summary, fh, indent=1)
    md = markdown(num, el) + "\n## Concrete\n\n" + paper_concrete.markdown(conc)
    with open(os.path.join(OUT, "summary.md"), "w") as fh:
        fh.write(md)
    print(md)
    size = sum(os.path.getsize(p) for p in paths)
    print(f"[paper] {len(todo)} runs, {len(paths)} figures ({size / 1e6:.2f} MB) in docs/figures/; "
          f"wall time {total:.0f} s (runs {t_runs:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

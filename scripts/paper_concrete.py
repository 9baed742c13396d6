"""The calibrated concrete's part of `make paper` (docs/validation.md §A): its runs,
its numbers against the targets of a normal-strength concrete, and its figures.

scripts/paper.py imports it: `runs` adds the concrete points to the paper's sweep,
`numbers` measures them (`pdem.study.measures`), `markdown` writes the targets table and
`figures` draws the figures into docs/figures/.
"""

from __future__ import annotations

import os
import statistics

SEEDS = (1, 2, 3)
ENDS = ("lubricated", "frictional", "fixed")
HEIGHTS = (50, 100, 200)
# direct tension with the notched beam's block size: its 0.32 x 0.08 m in 1,200 blocks, 0.15 x 0.30 m in as
# many blocks of that size
FINE_TENSION_BLOCKS = 2113

# the targets of docs/validation.md: name -> (low, high, what)
TARGETS = {
    "E_GPa": (27.0, 33.0, "interior modulus within 10 % of 30 GPa"),
    "fc_over_ft": (8.0, 12.0, "fc / ft"),
    "strain_at_peak_1e3": (1.5, 3.0, "compressive strain at the peak (interior) [1e-3]"),
    "onset_t": (0.60, 0.80, "tension: onset of non-linearity / peak"),
    "G_F": (75.0, 125.0, "tension: dissipated energy per ligament area within 25 % of G_F = 100 J/m^2"),
    "fric_over_lub": (1.05, float("inf"), "frictional / lubricated mean peak"),
    "size_post50_spread": (0.0, 0.25, "size series: largest deviation of the post-peak displacement to 50 % "
                                      "(median over each height's specimens) from the three heights' mean"),
    "beam_G_F": (75.0, 125.0, "notched beam: work of fracture per ligament area within 25 % of G_F = 100 J/m^2"),
    "lateral_kinetic_ratio_max": (0.0, 0.01, "lateral control: kinetic_ratio after the peak at most 10 x its "
                                             "target (1e-3), a continuous branch to 20 %"),
}


def runs() -> dict[str, tuple[str, list[str]]]:
    """name -> (job file, --set overrides) of the concrete runs."""
    r = {}
    for end in ENDS:
        for s in SEEDS:
            r[f"concrete-{end}" + (f"-seed{s}" if s > 1 else "")] = (
                f"jobs/concrete-compression-{end}.toml", [f"specimen.seed={s}"] if s > 1 else [])
    for s in SEEDS:
        r["concrete-tension" + (f"-seed{s}" if s > 1 else "")] = (
            "jobs/concrete-tension.toml", [f"specimen.seed={s}"] if s > 1 else [])
    for h in HEIGHTS:
        for sd in SEEDS:
            r[_size(h, sd)] = (f"jobs/concrete-size-h{h:03d}.toml", [f"specimen.seed={sd}"] if sd > 1 else [])
    # the notched beam (work of fracture), and direct tension at the beam's block size (4.6 mm)
    r["concrete-beam"] = ("jobs/concrete-three-point-bending.toml", [])
    r["concrete-tension-fine"] = ("jobs/concrete-tension.toml", [f"specimen.n_blocks={FINE_TENSION_BLOCKS}"])
    from pdem.config.schema import SCHEMA
    if "lateral" in next(k for k in SCHEMA["loading"] if k.name == "control").choices:
        r["concrete-lateral"] = ("jobs/concrete-compression-lubricated.toml", ["loading.control='lateral'"])
    return r


def _size(h: int, seed: int = 1) -> str:
    """The run name of the size series' prism of height h [mm] and specimen seed."""
    return f"concrete-size-h{h:03d}" + (f"-seed{seed}" if seed > 1 else "")


def _median(xs):
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else None


def numbers(out: str, have) -> dict:
    """The concrete numbers of the finished runs in ``have`` (folder names under ``out``)."""
    import numpy as np
    from pdem.study import measures as m
    from pdem.io.reader import Results
    res = {n: Results(os.path.join(out, n)) for n in runs() if n in have}
    per = {}
    for n, r in res.items():
        h = r.history
        if n == "concrete-beam":  # a group-loaded test: its load, not a platen stress
            per[n] = {k: r.summary.get(k) for k in ("peak_load_N", "deflection_at_peak_m", "cmod_at_peak_m",
                                                    "work_of_fracture_J", "specific_fracture_energy_J_per_m2",
                                                    "steps", "wall_s", "stop_reason", "cracked_interfaces")}
            continue
        i = m.peak_index(h["stress"])
        row = {"peak_MPa": float(h["stress"][i] / 1e6), "strain_at_peak_nominal": float(h["strain"][i]),
               "steps": r.summary.get("steps"), "wall_s": r.summary.get("wall_s"),
               "stop": r.summary.get("stop_reason"), "cracks": r.summary.get("cracked_interfaces"),
               "lowest_after_peak": m.lowest_after_peak(h["stress"])}
        curve = m.interior_curve(r)
        try:
            e, nu = m.interior_modulus(curve)
            row.update(E_GPa=e / 1e9, nu=nu)
        except ValueError:
            pass
        row["strain_at_peak_1e3"] = 1e3 * m.strain_at_peak(curve, h["step"][i])
        for f in (0.5, 0.2):
            d = m.post_peak_displacement(h["platen_displacement"], h["stress"], f)
            row[f"post_{int(f * 100)}_mm"] = None if d is None else 1e3 * d
        if n.startswith("concrete-tension"):
            from pdem.config import tomllib
            sp = tomllib.loads(str(r.attrs["config"]))["specimen"]
            row["G_F"] = float(h["fracture_energy"][-1] / (sp["width"] * sp["thickness"]))
            row["onset_t"] = m.onset_fraction(h["stress"], h["strain"])
        if "kinetic_ratio" in h:
            row["kinetic_ratio_after_peak_max"] = float(np.max(h["kinetic_ratio"][i:]))
        if n.startswith(("concrete-lubricated", "concrete-frictional", "concrete-fixed")):
            b = r.blocks(("initial_position",)) if "initial_position" in _keys(r, "blocks") else None
            x0 = b["initial_position"] if b else r.frame(0, fields=("position",))["position"]
            ifc = r.interfaces(("block_a", "block_b", "tangent"))
            row["zones"] = m.crack_zones(ifc, x0, r.frame(-1, fields=("interface_mode",))["interface_mode"])
        per[n] = row
    return {"runs": per, "summary": summarize(per)}


def _keys(r, group):
    import h5py
    with h5py.File(r.path, "r") as h5:
        return set(h5[group].keys())


def summarize(per: dict) -> dict:
    """The target quantities (medians over the specimens) from the per-run numbers."""
    s = {}
    get = lambda names, k: [per[n].get(k) for n in names if n in per]  # noqa: E731
    lub = [f"concrete-lubricated" + (f"-seed{x}" if x > 1 else "") for x in SEEDS]
    fric = [f"concrete-frictional" + (f"-seed{x}" if x > 1 else "") for x in SEEDS]
    ten = ["concrete-tension" + (f"-seed{x}" if x > 1 else "") for x in SEEDS]
    s["E_GPa"] = _median(get(lub, "E_GPa"))
    s["nu"] = _median(get(lub, "nu"))
    s["fc_MPa"], s["ft_MPa"] = _median(get(lub, "peak_MPa")), _median(get(ten, "peak_MPa"))
    if s["fc_MPa"] and s["ft_MPa"]:
        s["fc_over_ft"] = s["fc_MPa"] / s["ft_MPa"]
    s["strain_at_peak_1e3"] = _median(get(lub, "strain_at_peak_1e3"))
    s["onset_t"] = _median(get(ten, "onset_t"))
    s["G_F"] = _median(get(ten, "G_F"))
    pl, pf = get(lub, "peak_MPa"), get(fric, "peak_MPa")
    if pl and pf:
        s["fric_over_lub"] = (sum(pf) / len(pf)) / (sum(pl) / len(pl))
    for end in ENDS:
        names = [f"concrete-{end}" + (f"-seed{x}" if x > 1 else "") for x in SEEDS]
        z = [per[n]["zones"] for n in names if n in per and "zones" in per[n]]
        if z:
            s[f"{end}_inclined_ends"] = statistics.mean(q["ends"]["inclined_share"] for q in z)
            s[f"{end}_inclined_middle"] = statistics.mean(q["middle"]["inclined_share"] for q in z)
            s[f"{end}_shear_ends"] = statistics.mean(q["ends"]["shear_share"] for q in z)
            s[f"{end}_shear_middle"] = statistics.mean(q["middle"]["shear_share"] for q in z)
            # cracks per third of the height in the end zones over those of the middle third
            s[f"{end}_ends_over_middle"] = statistics.mean(0.5 * q["ends"]["cracks"] / max(q["middle"]["cracks"], 1)
                                                           for q in z)
    # per height, the median over its specimens of the displacement from the peak to 50 % of it
    post = {h: _median(get([_size(h, sd) for sd in SEEDS], "post_50_mm")) for h in HEIGHTS}
    if all(v is not None for v in post.values()):
        mean = statistics.mean(post.values())
        s["size_post50_mm"] = post
        s["size_post50_spread"] = max(abs(v / mean - 1.0) for v in post.values())
        s["size_specimens"] = {h: sum(_size(h, sd) in per for sd in SEEDS) for h in HEIGHTS}
    beam = per.get("concrete-beam")
    if beam:
        s["beam_G_F"] = beam["specific_fracture_energy_J_per_m2"]
        s["beam_peak_load_kN"] = beam["peak_load_N"] / 1e3
    fine = per.get("concrete-tension-fine")
    if fine:
        s["fine_tension_G_F"], s["fine_tension_ft_MPa"] = fine.get("G_F"), fine["peak_MPa"]
    lat = per.get("concrete-lateral")
    if lat:
        s["lateral_lowest_after_peak"] = lat["lowest_after_peak"]
        s["lateral_kinetic_ratio_max"] = lat.get("kinetic_ratio_after_peak_max")
    return s


def markdown(num: dict) -> str:
    s = num["summary"]
    lines = ["| target | range | pdem (median of 3 specimens) | met |", "|---|---|---|---|"]
    for k, (lo, hi, what) in TARGETS.items():
        v = s.get(k)
        rng = f"≥ {lo:g}" if hi == float("inf") else f"{lo:g}–{hi:g}"
        lines.append(f"| {what} | {rng} | {'-' if v is None else f'{v:.3g}'} | "
                     f"{'-' if v is None else ('yes' if lo <= v <= hi else '**no**')} |")
    lines += ["", "| run | peak [MPa] | E [GPa] | nu | interior strain at peak [1e-3] | to 50 % [mm] | "
              "to 20 % [mm] | lowest / peak | cracks | steps | wall [s] |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    f = lambda v, p=3: "-" if v is None else f"{v:.{p}g}"  # noqa: E731
    for n, r in num["runs"].items():
        if "peak_MPa" not in r:
            continue  # the beam: by its load, in "Also"
        lines.append(f"| {n} | {f(r['peak_MPa'])} | {f(r.get('E_GPa'))} | {f(r.get('nu'))} | "
                     f"{f(r.get('strain_at_peak_1e3'))} | {f(r.get('post_50_mm'))} | {f(r.get('post_20_mm'))} | "
                     f"{f(r['lowest_after_peak'], 2)} | {r['cracks']} | {r['steps']} | {f(r['wall_s'], 4)} |")
    extra = {k: v for k, v in s.items() if k not in TARGETS}
    lines += ["", "Also: " + ", ".join(f"{k} = {v:.3g}" if isinstance(v, float) else f"{k} = {v}"
                                       for k, v in extra.items())]
    return "\n".join(lines) + "\n"


def figures(out: str, figs: str, have, save, run) -> None:
    """The concrete figures: ends, tension, size series (pre-peak interior, post-peak), crack maps, events."""
    import numpy as np
    from matplotlib.figure import Figure
    from pdem.study import measures as m
    from pdem import plot
    ends = {f"concrete-{e}": lab for e, lab in zip(ENDS, ("lubricated", "frictional (μ = 0.3)", "laterally fixed"))}
    names = [n for n in ends if n in have]
    if names:
        fig = plot.figure_stress_strain([run(n) for n in names], [ends[n] for n in names])
        fig.axes[0].set_title("concrete, 150 × 300 mm: end conditions")
        save(fig, "concrete-ends-stress-strain")
        for n in names:
            save(plot.figure_cracks(run(n), ends[n], -1), f"cracks-{n}-final")
    if "concrete-lubricated" in have:
        save(plot.figure_events(run("concrete-lubricated"), "concrete, lubricated"), "events-concrete-lubricated")
    ten = [n for n in ("concrete-tension", "concrete-tension-seed2", "concrete-tension-seed3") if n in have]
    if ten:
        fig = plot.figure_stress_strain([run(n) for n in ten], ten)
        fig.axes[0].set_title("concrete: direct tension to separation")
        save(fig, "concrete-tension")
        save(plot.figure_cracks(run(ten[0]), "concrete, tension", -1), "cracks-concrete-tension-final")
    sz = {_size(h, sd): f"h = {h} mm" + (f", seed {sd}" if sd > 1 else "") for h in HEIGHTS for sd in SEEDS}
    names = [n for n in sz if n in have]
    if names:
        # a colour per height, a line style per specimen
        colour = {h: f"C{i}" for i, h in enumerate(HEIGHTS)}
        dash = {sd: ls for sd, ls in zip(SEEDS, ("-", "--", ":"))}
        styles = [{"color": colour[h], "linestyle": dash[sd]} for h in HEIGHTS for sd in SEEDS if _size(h, sd) in names]
        fig = plot.figure_post_peak([run(n) for n in names], [sz[n] for n in names], styles)
        fig.axes[0].set_title("concrete size series (100 mm wide): post-peak")
        save(fig, "concrete-size-post-peak")
        fig = Figure(figsize=(6.4, 4.6), layout="constrained")
        ax = fig.add_subplot()
        for n in [n for n in names if "-seed" not in n]:  # one specimen per height: readable
            c = m.interior_curve(run(n))
            k = plot.frame_after_peak(c["step"], run(n).peak_step)
            ax.plot(c["axial"][: k + 1] * 1e3, c["stress"][: k + 1] / 1e6, "o-", ms=3, label=sz[n])
        ax.set_xlabel("interior axial strain [10$^{-3}$]")
        ax.set_ylabel("stress [MPa]")
        ax.set_xlim(left=0)
        ax.set_ylim(bottom=0)
        ax.grid(True, color="#dddddd")
        ax.legend(frameon=False)
        ax.set_title("concrete size series: pre-peak, interior strain")
        save(fig, "concrete-size-gauge")
    if "concrete-beam" in have:
        save(plot.figure_load_deflection([run("concrete-beam")], ["concrete, notched beam"]), "concrete-beam-load-deflection")
        save(plot.figure_load_cmod([run("concrete-beam")], ["concrete, notched beam"]), "concrete-beam-load-cmod")
        save(plot.figure_cracks(run("concrete-beam"), "concrete, notched beam", -1), "cracks-concrete-beam-final")
    if "concrete-lateral" in have:
        r = run("concrete-lateral")
        fig = plot.figure_stress_strain([r, run("concrete-lubricated")] if "concrete-lubricated" in have else [r],
                                        ["lateral control", "constant platen speed"])
        fig.axes[0].set_title("concrete, lubricated: lateral-expansion control")
        save(fig, "concrete-lateral")
    _ = np

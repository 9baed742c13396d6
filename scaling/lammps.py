"""pdem beside LAMMPS: single-core particle-steps per second on equivalent bonded specimens.

    python -m scaling.lammps [--blocks 40000] [--steps 300] [--repeats 5] [--bond rotational|spring]
                             [--pdem-commit REV]

pdem side: the bonded-regime prism of `scaling.bench` (the paper's block size and
proportions, scaled to --blocks Voronoi blocks, compressed at the paper job's strain rate).
LAMMPS side: as many discs on a triangular lattice in a prism of the same proportions and
area per particle, each bonded to its 6 nearest neighbours, the top and bottom rows moved
as platens at the same strain rate (``dimension 2``, ``fix enforce2d``):

- ``--bond rotational`` (default): ``atom_style bpm/sphere``, ``bond_style bpm/rotational``
  (normal, shear, bending and twisting springs, the failure criterion evaluated every
  step), ``pair_style bpm/spring`` for non-bonded pairs, ``fix nve/bpm/sphere disc``;
- ``--bond spring``: ``atom_style bond``, ``bond_style bpm/spring`` (central springs only),
  ``pair_style bpm/spring``, ``fix nve``: a lighter model than pdem's, for scale.

The material, time step, damping and Verlet skin come from the pdem job: the same time
step (so the same strain per step), mass-proportional damping (``fix viscous`` and
``fix viscous/sphere`` with gamma = alpha m and alpha I), the same skin (0.1 x the mean
block size). Every run is single core; thermo output is off. Each side is built once and
warmed up (--warmup steps), then the timed runs of --steps steps alternate (pdem, LAMMPS,
pdem, ...) so that machine noise hits both. Throughputs are particle-steps per second of
wall time (one core) and per second of CPU time (what the process was actually given on a
shared machine), medians over --repeats; the ratio pdem / LAMMPS is given for both.

LAMMPS runs in a subprocess with the Python of its own venv (default ``.venv-lammps/``:
``python3 -m venv .venv-lammps && .venv-lammps/bin/pip install 'lammps[mpi]'``), driven
one line at a time over stdin (``--worker``). ``--pdem-commit REV`` times ``pdem/`` as
committed at REV (exported to ``$TMPDIR/pdem-<commit>/``) instead of the working tree.
Results are printed and written to scaling/results/lammps-<N>[-spring].json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VENV_PYTHON = os.path.join(ROOT, ".venv-lammps", "bin", "python")


def peak_rss() -> int:
    """This process's peak resident set size [B] (VmHWM: unlike ru_maxrss, not inherited across exec)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    return 0


# ----------------------------------------------------------------- LAMMPS side (its own venv)
def lattice(n_blocks: int, cell_area: float):
    """Rows of a triangular lattice with pdem's area per block in a prism of height = 2 x width.

    Returns
    -------
    (a, nx, ny) : nearest-neighbour spacing [m], discs per row, rows.
    """
    a = math.sqrt(2.0 * cell_area / math.sqrt(3.0))  # a triangular lattice's cell is a^2 sqrt(3) / 2
    nx = max(2, round(math.sqrt(n_blocks * math.sqrt(3.0) / 4.0)))
    ny = max(2, round(n_blocks / nx))
    return a, nx, ny


def lammps_setup(lmp, spec: dict) -> dict:
    """Build the bonded disc prism in ``lmp`` and return its settings.

    Parameters
    ----------
    lmp : lammps.lammps
        An empty LAMMPS instance.
    spec : dict
        From the pdem side: ``blocks`` (target disc count, rounded to whole rows), ``bond``
        ("rotational" or "spring"), ``cell_area`` [m^2] (pdem's mean block area),
        ``thickness`` [m], ``density`` [kg/m^3], ``young_modulus`` [Pa], ``poisson_ratio``,
        ``tensile_strength`` and ``cohesion`` [Pa], ``strain_rate`` [1/s], ``skin`` [m],
        ``alpha`` (mass-proportional damping [1/s]) and ``dt`` [s] (pdem's time step, so that
        both sides take the same strain per step).
    """
    p, bond, dt, alpha = spec, spec["bond"], spec["dt"], spec["alpha"]
    a, nx, ny = lattice(p["blocks"], p["cell_area"])
    t = p["thickness"]
    mass = p["density"] * p["cell_area"] * t
    inertia = 0.5 * mass * (0.5 * a) ** 2
    # a triangular lattice of normal (kr) and shear (ks) springs: nu = (kr - ks) / (3 kr + ks) and
    # E t = 2 sqrt(3) kr (kr + ks) / (3 kr + ks); nu = 1/4 gives ks = kr / 5 (central springs only: nu = 1/3)
    r = (1.0 - 3.0 * p["poisson_ratio"]) / (1.0 + p["poisson_ratio"]) if bond == "rotational" else 0.0
    kr = p["young_modulus"] * t * (3.0 + r) / (2.0 * math.sqrt(3.0) * (1.0 + r))
    ks = r * kr
    kb = kr * a * a / 12.0
    # the stable limit from a Gershgorin bound of the stiffest mode (6 bonds), for the record
    w2 = max(2.0 * 6.0 * (kr + ks) / mass, 2.0 * 6.0 * (ks * (0.5 * a) ** 2 + kb) / inertia)
    dt_critical = 2.0 / math.sqrt(w2)
    if dt > dt_critical:
        raise ValueError(f"time step {dt:.3g} s above the lattice's stable limit {dt_critical:.3g} s")
    height = (ny - 1) * a * math.sqrt(3.0) / 2.0
    v = 0.5 * p["strain_rate"] * height  # each platen row [m/s]
    skin = p["skin"]
    fr, fs = p["tensile_strength"] * a * t, p["cohesion"] * a * t  # critical bond force [N]
    margin = 2.0 * a
    cmds = ["units si", "dimension 2", "boundary f f p", "newton on off", "comm_modify vel yes",
            f"atom_style {'bpm/sphere' if bond == 'rotational' else 'bond'}",
            f"region box block {-margin} {nx * a + margin} {-margin} {height + margin} {-0.5 * a} {0.5 * a}",
            "create_box 1 box bond/types 1 extra/bond/per/atom 8 extra/special/per/atom 40"]
    lmp.commands_list(cmds)
    script = cmds + [(f"# lammps.create_atoms(): {ny} rows of {nx} discs {a} m apart, rows "
                      f"{a * math.sqrt(3.0) / 2} m apart, every other row shifted by half a spacing")]
    ids, types, xyz = [], [], []
    for j in range(ny):
        for i in range(nx):
            ids.append(j * nx + i + 1)
            types.append(1)
            xyz += [(i + 0.5 * (j % 2)) * a, j * a * math.sqrt(3.0) / 2.0, 0.0]
    lmp.create_atoms(len(ids), ids, types, xyz)
    cmds = []
    if bond == "rotational":
        cmds += [f"set group all diameter {a}", f"set group all mass {mass}"]
    else:
        cmds += [f"mass 1 {mass}"]
    # bonds to the 6 nearest neighbours, made under a placeholder style (create_bonds wants 1-2 weights
    # of 0, the BPM styles want coul 1); bonded pairs stay in the pair list and pair forces skip them (lj 0)
    cmds += ["special_bonds lj 0.0 1.0 1.0 coul 0.0 1.0 1.0",
             f"neighbor {skin} bin", "neigh_modify delay 0 every 1 check yes",
             "pair_style bpm/spring", f"pair_coeff 1 1 {kr} {a} 0.0", "bond_style zero", "bond_coeff 1",
             f"create_bonds many all all 1 {0.99 * a} {1.01 * a}", "special_bonds lj 0.0 1.0 1.0 coul 1.0 1.0 1.0"]
    if bond == "rotational":
        # kr ks kt kb  frc fsc tbc ttc  gamma_n gamma_s gamma_r gamma_t (damping: fix viscous below)
        cmds += ["bond_style bpm/rotational",
                 f"bond_coeff 1 {kr} {ks} {kb} {kb} {fr} {fs} {fs * a / 6} {fs * a / 6} 0 0 0 0"]
    else:
        # k ecrit gamma
        cmds += ["bond_style bpm/spring", f"bond_coeff 1 {kr} {p['tensile_strength'] / p['young_modulus']} 0"]
    y_bot, y_top = 0.25 * a, height - 0.25 * a
    cmds += [f"region lo block INF INF INF {y_bot} INF INF", f"region hi block INF INF {y_top} INF INF INF",
             "group bottom region lo", "group top region hi", "group platens union bottom top",
             "group inner subtract all platens",
             f"fix lo bottom move linear NULL {v} 0", f"fix hi top move linear NULL {-v} 0",
             f"fix nve inner {'nve/bpm/sphere disc' if bond == 'rotational' else 'nve'}",
             f"fix damp inner viscous {alpha * mass}"]
    if bond == "rotational":
        cmds += [f"fix spin inner viscous/sphere {alpha * inertia}"]
    cmds += ["fix 2d all enforce2d", f"timestep {dt}", "compute nb all nbond/atom", "compute bonds all reduce sum c_nb",
             "variable nbuild equal nbuild", "thermo 0", "thermo_style custom step ke c_bonds"]
    lmp.commands_list(cmds)
    script.extend(cmds)
    return {"input": script, "lattice_spacing_m": a, "discs_per_row": nx, "rows": ny, "mass_kg": mass, "kr_N_per_m": kr,
            "ks_N_per_m": ks, "kb_Nm_per_rad": kb if bond == "rotational" else 0.0, "time_step_s": dt,
            "time_step_critical_bound_s": dt_critical, "platen_speed_m_per_s": 2 * v,
            "strain_rate_per_s": p["strain_rate"], "skin_m": skin, "damping_alpha_per_s": alpha}


def lammps_breakdown(path: str) -> dict:
    """The timing table and neighbour statistics of a LAMMPS log [s per step, pairs per atom]."""
    out = {}
    with open(path) as fh:
        lines = fh.readlines()
    for line in lines:
        cols = [c.strip() for c in line.split("|")]
        if len(cols) == 6 and cols[0] in ("Pair", "Bond", "Neigh", "Comm", "Output", "Modify", "Other"):
            out[cols[0].lower() + "_s"] = float(cols[2])
        elif line.startswith("Total # of neighbors"):
            out["pair_list_entries"] = int(line.split("=")[1])
        elif line.startswith("Ave neighs/atom"):
            out["pair_list_per_atom"] = float(line.split("=")[1])
        elif line.startswith("Neighbor list builds"):
            out["neighbor_builds"] = int(line.split("=")[1])
        elif line.startswith("Dangerous builds"):
            out["dangerous_builds"] = int(line.split("=")[1])
    return out


def lammps_worker(cfg: dict):
    """Serve timed runs over stdin: ``run S`` -> JSON {seconds}; ``stats S`` -> breakdown; ``quit``."""
    import ctypes
    lib = os.path.join(sys.prefix, "lib", "libmpi.so.12")  # from the mpich wheel, not on the loader path
    if os.path.exists(lib):
        ctypes.CDLL(lib, ctypes.RTLD_GLOBAL)
    import importlib.metadata as md

    from lammps import lammps
    lmp = lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    info = lammps_setup(lmp, cfg)
    t0 = time.perf_counter()
    lmp.command(f"run {cfg['warmup']}")
    info.update(particles=lmp.get_natoms(), bonds=lmp.extract_global("nbonds"), warmup_s=time.perf_counter() - t0,
                lammps_version=lmp.version(), lammps_wheel=md.version("lammps"),
                mpich_wheel=md.version("mpich"),
                packages=[p for p in lmp.installed_packages if p in ("BPM", "GRANULAR")],
                omp_num_threads=os.environ.get("OMP_NUM_THREADS"))
    print(json.dumps(info), flush=True)
    for line in sys.stdin:
        cmd, *arg = line.split()
        if cmd == "run":
            t, c = time.perf_counter(), time.process_time()
            lmp.command(f"run {arg[0]} pre no post no")
            print(json.dumps({"seconds": time.perf_counter() - t, "cpu_seconds": time.process_time() - c}), flush=True)
        elif cmd == "stats":
            log = arg[1]
            lmp.command(f"log {log}")
            lmp.command(f"run {arg[0]} pre no post yes")
            lmp.command("log none")
            steps = int(arg[0])
            br = {k: (v / steps if k.endswith("_s") else v) for k, v in lammps_breakdown(log).items()}
            # bonded pairs stay in the pair list (coul weight 1) and are skipped there (lj weight 0)
            br["nonbonded_pairs_per_particle"] = (br.get("pair_list_entries", 0) - info["bonds"]) / info["particles"]
            br.update(bonds_intact=int(lmp.extract_compute("bonds", 0, 0)) // 2,  # counted at both ends
                      kinetic_energy_J=lmp.get_thermo("ke"), neighbor_builds_total=int(lmp.extract_variable("nbuild")),
                      peak_rss_bytes=peak_rss())
            print(json.dumps(br), flush=True)
        elif cmd == "quit":
            break
    lmp.close()


class LammpsProcess:
    """A LAMMPS worker in a subprocess, one JSON line per request."""

    def __init__(self, python: str, cfg: dict):
        env = dict(os.environ, OMP_NUM_THREADS="1")
        self.proc = subprocess.Popen([python, "-m", "scaling.lammps", "--worker", json.dumps(cfg)], cwd=ROOT, env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.info = self._read()

    def _read(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the LAMMPS worker stopped (exit status {self.proc.wait()})")
        return json.loads(line)

    def ask(self, request: str) -> dict:
        self.proc.stdin.write(request + "\n")
        self.proc.stdin.flush()
        return self._read()

    def close(self):
        self.proc.stdin.write("quit\n")
        self.proc.stdin.close()
        self.proc.wait(timeout=60)


# ----------------------------------------------------------------- pdem side (system python)
def pdem_setup(n_blocks: int, warmup: int):
    """The bonded-regime Simulation of `scaling.bench`, stepped ``warmup`` times."""
    import numpy as np

    from pdem.run.simulation import Simulation
    from scaling.bench import bonded_job
    t0 = time.perf_counter()
    sim = Simulation(bonded_job(n_blocks))
    for _ in range(warmup):
        sim.step(tally=False)
    m = sim.model
    f = m.ifaces
    deg = np.bincount(f.ia, minlength=m.blocks.n) + np.bincount(f.ib[f.ib >= 0], minlength=m.blocks.n)
    info = {"particles": int(m.blocks.n), "interfaces": int(m.ifaces.n), "springs_per_interface": sim.nsp,
            "interfaces_per_block_mean": float(deg.mean()), "candidate_pairs_per_block": sim.contacts.n / m.blocks.n,
            "time_step_s": m.dt, "damping_alpha_per_s": m.alpha, "skin_m": sim.skin, "mean_size_m": m.mean_size,
            "platen_speed_m_per_s": m.platen_speed, "strain_rate_per_s": sim.job.loading.strain_rate,
            "setup_and_warmup_s": time.perf_counter() - t0}
    return sim, info


def time_pdem(sim, steps: int) -> dict:
    """Wall and CPU time [s] of ``steps`` steps of ``sim``."""
    t, c = time.perf_counter(), time.process_time()
    for _ in range(steps):
        sim.step(tally=False)
    return {"seconds": time.perf_counter() - t, "cpu_seconds": time.process_time() - c}


def machine() -> dict:
    model = ""
    with open("/proc/cpuinfo") as fh:
        for line in fh:
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return {"cpu": model, "cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
            "load_average": os.getloadavg(), "note": "shared virtual machine; every run single core"}


def export_pdem(rev: str) -> tuple[str, str]:
    """Copy ``pdem/`` as committed at ``rev`` into ``$TMPDIR/pdem-<commit>/``; return (folder, commit).

    The folder is kept and reused, so numba's cache (keyed by source path) stays warm.
    """
    git = ["git", "-C", ROOT]
    sha = subprocess.run(git + ["rev-parse", rev], capture_output=True, text=True, check=True).stdout.strip()
    dest = os.path.join(tempfile.gettempdir(), f"pdem-{sha[:12]}")
    if not os.path.isdir(dest):
        part = tempfile.mkdtemp(prefix=f"pdem-{sha[:12]}-", suffix=".part")
        tar = subprocess.Popen(git + ["archive", sha, "pdem"], stdout=subprocess.PIPE)
        subprocess.run(["tar", "-x", "-C", part], stdin=tar.stdout, check=True)
        if tar.wait():
            raise RuntimeError(f"git archive {sha} failed")
        os.rename(part, dest)
    return dest, sha


def pdem_versions(commit: str | None) -> dict:
    import numba
    import numpy

    import pdem
    if commit is None:  # the working tree: say whether it differs from HEAD
        git = ["git", "-C", ROOT]
        commit = subprocess.run(git + ["rev-parse", "HEAD"], capture_output=True, text=True,
                                check=False).stdout.strip() or None
        dirty = subprocess.run(git + ["status", "--porcelain", "pdem"], capture_output=True, text=True,
                               check=False).stdout.strip()
        modified = bool(dirty) if commit else None
    else:
        modified = False
    return {"pdem": pdem.__version__, "pdem_source": os.path.dirname(os.path.dirname(pdem.__file__)),
            "pdem_commit": commit, "pdem_modified_from_commit": modified,
            "numba": numba.__version__, "numpy": numpy.__version__}


def spread(xs) -> dict:
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "all": list(xs)}


def ratios(rp, rl) -> dict:
    """pdem / LAMMPS: the ratio of the medians, and the spread of the ratios of paired runs."""
    return {"of_medians": statistics.median(rp) / statistics.median(rl),
            "paired": spread([x / y for x, y in zip(rp, rl)])}


def compare(a) -> dict:
    """Build both sides, alternate the timed runs, return the results."""
    import numpy as np
    res = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "machine": machine(), "steps_per_run": a.steps,
           "repeats": a.repeats, "warmup_steps": a.warmup, "cores": 1}
    sim, pinfo = pdem_setup(a.blocks, a.warmup)
    res["versions"] = pdem_versions(a.pdem_commit)
    mat = sim.job.material
    cfg = {"blocks": a.blocks, "bond": a.bond, "cell_area": pinfo["mean_size_m"] ** 2,
           "thickness": sim.job.specimen.thickness, "density": mat.density, "young_modulus": mat.young_modulus,
           "poisson_ratio": mat.poisson_ratio, "tensile_strength": mat.tensile_strength, "cohesion": mat.cohesion,
           "strain_rate": pinfo["strain_rate_per_s"], "skin": pinfo["skin_m"], "alpha": pinfo["damping_alpha_per_s"],
           "dt": pinfo["time_step_s"], "warmup": a.warmup}
    lmp = LammpsProcess(a.lammps_python, cfg)
    linfo = lmp.info
    n_p, n_l = pinfo["particles"], linfo["particles"]
    tp, tl = [], []
    for r in range(a.repeats):
        tp.append(time_pdem(sim, a.steps))
        tl.append(lmp.ask(f"run {a.steps}"))
        print(f"  repeat {r + 1}/{a.repeats}: pdem {n_p * a.steps / tp[-1]['seconds'] / 1e6:.2f} M, "
              f"LAMMPS {n_l * a.steps / tl[-1]['seconds'] / 1e6:.2f} M particle-steps/s", flush=True)
    log = os.path.join(ROOT, "scaling", "runs", f"lammps-{a.blocks}-{a.bond}.log")
    os.makedirs(os.path.dirname(log), exist_ok=True)
    linfo["breakdown_per_step"] = lmp.ask(f"stats {a.steps} {log}")
    lmp.close()
    sim.timers.clear()
    time_pdem(sim, a.steps)
    pinfo["breakdown_per_step"] = {k: v / a.steps for k, v in sim.timers.items()}
    pinfo["any_spring_failed"] = bool(np.any(sim.model.ifaces.failed))
    pinfo["rebuilds_total"] = sim.rebuilds
    pinfo["peak_rss_bytes"] = peak_rss()
    for side, info, n, runs in (("pdem", pinfo, n_p, tp), ("lammps", linfo, n_l, tl)):
        res[side] = dict(info, seconds_per_run=[x["seconds"] for x in runs],
                         cpu_seconds_per_run=[x["cpu_seconds"] for x in runs],
                         particle_steps_per_s_per_core=spread([n * a.steps / x["seconds"] for x in runs]),
                         particle_steps_per_cpu_s=spread([n * a.steps / x["cpu_seconds"] for x in runs]))
    res["lammps"]["bond_model"] = a.bond
    res["ratio_pdem_over_lammps"] = ratios(res["pdem"]["particle_steps_per_s_per_core"]["all"],
                                           res["lammps"]["particle_steps_per_s_per_core"]["all"])
    res["ratio_pdem_over_lammps_cpu_time"] = ratios(res["pdem"]["particle_steps_per_cpu_s"]["all"],
                                                    res["lammps"]["particle_steps_per_cpu_s"]["all"])
    res["versions"].update(lammps=linfo["lammps_version"], lammps_wheel=linfo["lammps_wheel"],
                           mpich_wheel=linfo["mpich_wheel"])
    res["machine"]["load_average_end"] = os.getloadavg()
    return res


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--blocks", type=int, default=40000)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--warmup", type=int, default=50, help="steps taken by each side before timing")
    p.add_argument("--bond", choices=("rotational", "spring"), default="rotational")
    p.add_argument("--lammps-python", default=os.environ.get("PDEM_LAMMPS_PYTHON", VENV_PYTHON))
    p.add_argument("--pdem-commit", default=None,
                   help="time pdem/ as committed at this revision (default: the working tree)")
    p.add_argument("--out", default=None, help="default: scaling/results/lammps-<N>[-spring].json")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.worker:
        return lammps_worker(json.loads(a.worker))
    if not os.path.exists(a.lammps_python):
        p.error(f"{a.lammps_python}: no such Python; python3 -m venv .venv-lammps && "
                ".venv-lammps/bin/pip install 'lammps[mpi]'")
    if a.pdem_commit:
        src, a.pdem_commit = export_pdem(a.pdem_commit)
        sys.path.insert(0, src)
    res = compare(a)
    suffix = "" if a.bond == "rotational" else f"-{a.bond}"
    out = a.out or os.path.join(ROOT, "scaling", "results", f"lammps-{a.blocks}{suffix}.json")
    P, L = res["pdem"], res["lammps"]
    mp, ml = P["particle_steps_per_s_per_core"], L["particle_steps_per_s_per_core"]
    print(f"pdem   {P['particles']} blocks, {P['interfaces_per_block_mean']:.2f} interfaces/block: "
          f"{mp['median'] / 1e6:.2f} M particle-steps/s/core (median of {a.repeats}; "
          f"{mp['min'] / 1e6:.2f}-{mp['max'] / 1e6:.2f})")
    print(f"LAMMPS {L['particles']} discs, {2 * L['bonds'] / L['particles']:.2f} bonds/disc ({a.bond}): "
          f"{ml['median'] / 1e6:.2f} M particle-steps/s/core ({ml['min'] / 1e6:.2f}-{ml['max'] / 1e6:.2f})")
    r, rc = res["ratio_pdem_over_lammps"], res["ratio_pdem_over_lammps_cpu_time"]
    print(f"pdem / LAMMPS = {r['of_medians']:.2f} (paired runs {r['paired']['min']:.2f}-{r['paired']['max']:.2f}); "
          f"by CPU time {rc['of_medians']:.2f} ({rc['paired']['min']:.2f}-{rc['paired']['max']:.2f})")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as fh:
        json.dump(res, fh, indent=2)


if __name__ == "__main__":
    main()

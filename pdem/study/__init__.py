"""Studies over many runs: sweep files, their points and table (`sweep`), the points run as
``pdem run`` subprocesses (`sweep_run`) or a SLURM job array (`sweep_slurm`), and the measures
taken of finished runs (`measures`: crack zones, strains at the peak, ...).
"""

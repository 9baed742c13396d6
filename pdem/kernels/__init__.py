"""numba kernels over flat arrays: interface springs, contact detection and forces,
integration, energies and exact reductions. Kernels know nothing of MPI."""

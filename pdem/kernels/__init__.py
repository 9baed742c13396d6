"""numba kernels over flat arrays: interface springs, contact detection and forces, integration, energies, ghost buffers; no MPI."""

"""Everything that talks to other ranks: the communicator wrapper, exact reductions, and
the strip decomposition. Kernels and state never see a communicator."""

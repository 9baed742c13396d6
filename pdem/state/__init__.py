"""The model's state: struct-of-arrays blocks (owned first, ghosts after), interfaces,
contacts and platens with their builders and records (`arrays`), the built model with its
constants (`model`), the job's groups of blocks (`groups`) and the measures of group-loaded
tests (`gauges`). Plain NumPy arrays named as in `pdem.fields`; nothing here knows of MPI.
"""

"""pdem: an MPI-parallel 2D discrete element code for fracture of quasi-brittle materials,
after Lee, Rhie & Kim (2003).

Importing pdem does no work and does not start MPI. The Python API lives in `pdem.api`:

>>> from pdem import api
>>> job = api.load_job("jobs/paper-compression-lubricated.toml", overrides=["loading.max_strain=0.001"])
>>> result = api.run(job, out_dir="results/quick")          # doctest: +SKIP
>>> result.summary["peak_stress_Pa"]                          # doctest: +SKIP
"""

__version__ = "0.1.0"

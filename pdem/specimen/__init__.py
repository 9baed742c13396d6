"""Specimen construction: seeds, tessellation, outlines, tiles, mesh import and repair,
interface geometry, strength fields. `pdem.specimen.generate.make_assembly` is the entry:
the `Assembly` a job describes, generated from its seed or read from its mesh file. Nothing
is imported here, so a module of this package loads only what it needs.
"""

"""bakekit's compiled parts; everything else about the package is in pyproject.toml.

Each is one C file using only the CPython C API and the buffer protocol, built by setuptools at install
(``pip install -e .``, which ``make`` runs) with the system's C compiler:

- ``bakekit._objparse`` (``bakekit/_objparse.c``): the OBJ byte scan (POSIX threads: a large file is
  scanned in chunks on every core).
- ``bakekit._meshkernels`` (``bakekit/_meshkernels.c``): the mesh bake's per-sample kernels.
  ``-ffp-contract=off`` keeps every multiply and add separately rounded, as numpy's reference paths compute
  them, so its results are bit-identical to those paths on any CPU. ``optional``: without it bakekit still
  runs its numpy reference paths (slower; the kernel tests then fail, saying so).
"""
from setuptools import Extension, setup

MESH_KERNEL_FLAGS = ["-O2", "-ffp-contract=off", "-fno-fast-math", "-fno-math-errno"]

setup(ext_modules=[
    Extension("bakekit._objparse", ["bakekit/_objparse.c"], extra_compile_args=["-pthread"],
              extra_link_args=["-pthread"], optional=True),
    Extension("bakekit._meshkernels", ["bakekit/_meshkernels.c"], extra_compile_args=MESH_KERNEL_FLAGS, optional=True),
])

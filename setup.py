"""Build of bakekit's compiled kernels; everything else about the package is in pyproject.toml.

Each kernel is one C file using only the CPython C API and the buffer protocol. ``-ffp-contract=off`` keeps
every multiply and add separately rounded, as numpy's reference paths compute them, so the kernels'
results are bit-identical to those paths on any CPU. ``optional``: without a C compiler bakekit still
installs and runs its numpy reference paths (slower; the kernel tests then fail, saying so).
"""
from setuptools import Extension, setup

FLAGS = ["-O2", "-ffp-contract=off", "-fno-fast-math", "-fno-math-errno"]

setup(ext_modules=[
    Extension("bakekit._meshkernels", ["bakekit/_meshkernels.c"], extra_compile_args=FLAGS, optional=True),
])

"""The one compiled part of bakekit: the OBJ byte scan (bakekit/_objparse.c, CPython C API only).

Everything else about the package is in pyproject.toml; setuptools builds this extension at install
(``pip install -e .``, which ``make`` runs), with the system's C compiler.
"""
from setuptools import Extension, setup

setup(ext_modules=[Extension("bakekit._objparse", ["bakekit/_objparse.c"])])

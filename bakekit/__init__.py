"""bakekit: normal maps, DOT3 light vectors and cube maps for OpenGL, baked from the command line or Python.

Each command of the ``bakekit`` tool is a thin front on one library function; see the README.
Heavy modules (trimesh, OpenImageIO, scipy) are imported by the functions that need them.
"""
__version__ = "0.1.0"

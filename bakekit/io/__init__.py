"""File I/O: images (OpenImageIO), meshes (trimesh), atomic writes. The only modules that touch files."""

"""A cloth from an OBJ over a floor slab from an OBJ, as a user's 3D scene file (imported as ``floor_scenes``:
pytest puts tests/ on the path)."""


def cloth_on_floor_file(tmp_path, name: str, vertices, triangles, frames: int) -> str:
    """Writes ``name``.toml with the cloth (vertices, triangles) and a 2 m floor slab of 8 vertices (its top at y = 0):
    the floor's only vertices are its corners. Returns the scene file's path."""
    with open(tmp_path / "cloth.obj", "w") as fh:
        fh.writelines("v %.6f %.6f %.6f\n" % tuple(p) for p in vertices)
        fh.writelines("f %d %d %d\n" % (t[0] + 1, t[1] + 1, t[2] + 1) for t in triangles)
    corners = [(x, y, z) for x in (-1, 1) for y in (-0.1, 0.0) for z in (-1, 1)]
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    with open(tmp_path / "floor.obj", "w") as fh:
        fh.writelines("v %g %g %g\n" % p for p in corners)
        fh.writelines("f %d %d %d %d\n" % tuple(k + 1 for k in q) for q in quads)
    path = tmp_path / f"{name}.toml"
    path.write_text(f'name = "{name}"\ndimension = 3\n[[cloth]]\nname = "cloth"\nmesh = "cloth.obj"\ndensity = 0.2\n'
                    f'[[collider]]\nname = "floor"\nmesh = "floor.obj"\n[parameters]\nframes = {frames}\n')
    return str(path)

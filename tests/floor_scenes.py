"""A cloth from an OBJ over a floor slab from an OBJ, as a user's 3D scene file (imported as ``floor_scenes``:
pytest puts tests/ on the path)."""


def _obj(path, vertices, faces) -> None:
    with open(path, "w") as fh:
        fh.writelines("v %.6f %.6f %.6f\n" % tuple(p) for p in vertices)
        fh.writelines("f " + " ".join(str(k + 1) for k in f) + "\n" for f in faces)


def grid(n: int, size: float, height: float):
    """A level square of n x n cells, ``size`` [m] wide, centred over the origin at ``height``: (vertices, triangles)."""
    xs = [size * (i / n - 0.5) for i in range(n + 1)]
    v = [(a, height, b) for b in xs for a in xs]
    f = [t for j in range(n) for i in range(n) for a in [j * (n + 1) + i] for t in ((a, a + n + 2, a + 1), (a, a + n + 1, a + n + 2))]
    return v, f


def cloth_on_floor_file(tmp_path, name: str, vertices, triangles, frames: int, floor=None) -> str:
    """Writes ``name``.toml with the cloth (vertices, triangles) and a 2 m floor slab of 8 vertices (its top at y = 0):
    the floor's only vertices are its corners; or ``floor`` (vertices, faces), an open surface say. Returns the
    scene file's path."""
    _obj(tmp_path / "cloth.obj", vertices, triangles)
    if floor is None:
        corners = [(x, y, z) for x in (-1, 1) for y in (-0.1, 0.0) for z in (-1, 1)]
        floor = corners, [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    _obj(tmp_path / "floor.obj", *floor)
    path = tmp_path / f"{name}.toml"
    path.write_text(f'name = "{name}"\ndimension = 3\n[[cloth]]\nname = "cloth"\nmesh = "cloth.obj"\ndensity = 0.2\n'
                    f'[[collider]]\nname = "floor"\nmesh = "floor.obj"\n[parameters]\nframes = {frames}\n')
    return str(path)

"""Writes the closed test meshes with trimesh (an independent writer): a unit icosphere and a
unit cube (side 2, centred at the origin) as .obj, .ply (binary and ASCII) and .stl (binary and
ASCII). Run: python make_meshes.py (trimesh 5.2.5, numpy)."""
import trimesh

sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
cube = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
for name, mesh in (("sphere", sphere), ("cube", cube)):
    assert mesh.is_watertight
    mesh.export(f"{name}.obj")
    mesh.export(f"{name}.ply")  # binary little endian
    mesh.export(f"{name}_ascii.ply", encoding="ascii")
    mesh.export(f"{name}.stl")  # binary
    with open(f"{name}_ascii.stl", "w") as f:
        f.write(trimesh.exchange.stl.export_stl_ascii(mesh))

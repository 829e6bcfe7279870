"""Writes scenes/assets/spoon.obj, the spoon of the `spoon_honey` preset: a bowl (an
ellipsoid shell cut open at the top) joined to a flat handle, one closed, outward-oriented
triangle mesh in metres, y up, the bowl's centre at the origin.

    blender -b --factory-startup -P tools/blender/make_spoon.py -- scenes/assets/spoon.obj

Made with Blender 3.4 (Debian 12): the exact boolean solver keeps the result closed and
manifold, which tide's mesh obstacles require.
"""

import sys

import bmesh
import bpy


def shaped(name, scale, add):
    """A primitive made by `add`, named and scaled (the scale applied to its vertices)."""
    add()
    ob = bpy.context.active_object
    ob.name = name
    ob.scale = scale
    bpy.ops.object.transform_apply(scale=True)
    return ob


def ellipsoid(name, radii):
    return shaped(name, radii, lambda: bpy.ops.mesh.primitive_uv_sphere_add(
        segments=48, ring_count=24, radius=1))


def box(name, center, size):
    return shaped(name, size, lambda: bpy.ops.mesh.primitive_cube_add(size=1, location=center))


def boolean(target, tool, operation):
    mod = target.modifiers.new(name=operation, type="BOOLEAN")
    mod.operation = operation
    mod.solver = "EXACT"
    mod.object = tool
    bpy.context.view_layer.objects.active = target
    bpy.ops.object.modifier_apply(modifier=mod.name)
    bpy.data.objects.remove(tool, do_unlink=True)


def main():
    out = sys.argv[sys.argv.index("--") + 1]
    bpy.ops.object.select_all(action="SELECT")
    bpy.ops.object.delete()
    # The bowl: 7 cm long, 4.4 cm wide, 1.6 cm deep, its walls 3 mm thick (y up).
    bowl = ellipsoid("bowl", (0.022, 0.016, 0.035))
    boolean(bowl, ellipsoid("hollow", (0.019, 0.013, 0.032)), "DIFFERENCE")
    boolean(bowl, box("lid", (0, 0.02, 0), (0.1, 0.04, 0.1)), "DIFFERENCE")
    # The handle: 16 cm long, 1.2 cm wide, 4 mm thick, rising at 20 degrees from the rim.
    handle = box("handle", (0, 0, 0.11), (0.012, 0.004, 0.16))
    handle.rotation_euler = (-0.35, 0, 0)
    bpy.ops.object.transform_apply(rotation=True)
    handle.location.y += 0.026
    bpy.ops.object.transform_apply(location=True)
    boolean(bowl, handle, "UNION")
    mesh = bmesh.new()
    mesh.from_mesh(bowl.data)
    bmesh.ops.triangulate(mesh, faces=mesh.faces[:])
    bmesh.ops.recalc_face_normals(mesh, faces=mesh.faces[:])
    mesh.to_mesh(bowl.data)
    # Canonical order (vertices sorted, each triangle turned to start at its smallest index,
    # triangles sorted), so the file is the same on every run: the exact solver's own order
    # depends on its threads.
    # (rounded first, and + 0.0 makes a -0.0 the 0.0 it equals)
    points = ["%.6f %.6f %.6f" % tuple(round(c, 6) + 0.0 for c in v.co) for v in bowl.data.vertices]
    order = sorted(set(points), key=lambda t: tuple(float(x) for x in t.split()))
    index = {t: i + 1 for i, t in enumerate(order)}
    triangles = []
    for p in bowl.data.polygons:
        t = [index[points[i]] for i in p.vertices]
        k = t.index(min(t))
        triangles.append(tuple(t[k:] + t[:k]))
    with open(out, "w") as f:
        f.write("# spoon of the spoon_honey preset, written by tools/blender/make_spoon.py\n")
        for t in order:
            f.write("v %s\n" % t)
        for t in sorted(triangles):
            f.write("f %d %d %d\n" % t)

main()

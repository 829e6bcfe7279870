"""Prints the vertices of every mesh of an animated glTF 2.0 file at the given clip times, as
Blender evaluates them (armature, shape keys, object animation), in the file's own y-up frame:
a cross-check of the animation tide samples from the same file.

    blender -b --factory-startup -P tools/blender/sample_animation.py -- leg.glb out.json 0.5 1.25

Writes {"times": [...], "positions": [[[x, y, z], ...], ...]}, one list of vertices a time.
"""

import json
import sys

import bpy
import numpy

# Blender 3.4's glTF importer still says np.bool, which Debian 12's NumPy 1.24 has removed.
if not hasattr(numpy, "bool"):
    numpy.bool = bool


def main():
    args = sys.argv[sys.argv.index("--") + 1:]
    file, out, times = args[0], args[1], [float(t) for t in args[2:]]
    bpy.ops.object.select_all(action="SELECT")
    bpy.ops.object.delete()
    bpy.ops.import_scene.gltf(filepath=file)
    scene = bpy.context.scene
    fps = scene.render.fps / scene.render.fps_base  # the importer keys clip time x fps
    meshes = sorted((o for o in scene.objects if o.type == "MESH"), key=lambda o: o.name)
    result = {"times": times, "positions": []}
    for t in times:
        frame = t * fps
        scene.frame_set(int(frame), subframe=frame - int(frame))
        depsgraph = bpy.context.evaluated_depsgraph_get()
        points = []
        for ob in meshes:
            evaluated = ob.evaluated_get(depsgraph)
            mesh = evaluated.to_mesh()
            for v in mesh.vertices:
                x, y, z = evaluated.matrix_world @ v.co
                points.append([x, z, -y])  # Blender's z up back to glTF's y up
            evaluated.to_mesh_clear()
        result["positions"].append(points)
    with open(out, "w") as f:
        json.dump(result, f)


main()

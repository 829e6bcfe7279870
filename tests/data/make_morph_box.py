"""Writes a glTF 2.0 file with morph-target and node animation for the animation tests: a
cube whose shape key "bulge" (the top face raised 0.5 and widened) is keyed from 0 to 1 over
frames 0-24 while the cube moves 1 along x and turns 90 degrees about z, at 24 fps.

    blender -b --factory-startup -P tests/data/make_morph_box.py -- box.glb
"""

import math
import sys

import bpy


def main():
    out = sys.argv[sys.argv.index("--") + 1]
    bpy.ops.object.select_all(action="SELECT")
    bpy.ops.object.delete()
    bpy.ops.mesh.primitive_cube_add(size=1)
    box = bpy.context.active_object
    box.name = "box"
    box.shape_key_add(name="basis")
    bulge = box.shape_key_add(name="bulge")
    for v in bulge.data:
        if v.co.z > 0:
            v.co = (v.co.x * 1.5, v.co.y * 1.5, v.co.z + 0.5)
    scene = bpy.context.scene
    scene.render.fps = 24
    scene.frame_start, scene.frame_end = 0, 24
    for frame, weight, x, turn in ((0, 0.0, 0.0, 0.0), (24, 1.0, 1.0, 90.0)):
        bulge.value = weight
        bulge.keyframe_insert("value", frame=frame)
        box.location = (x, 0, 0)
        box.rotation_euler = (0, 0, math.radians(turn))
        box.keyframe_insert("location", frame=frame)
        box.keyframe_insert("rotation_euler", frame=frame)
    bpy.ops.export_scene.gltf(filepath=out, export_format="GLB", export_animations=True,
                              export_morph=True, export_normals=False,
                              export_texcoords=False, export_materials="NONE",
                              export_force_sampling=True, export_frame_range=True,
                              export_nla_strips=False)


main()

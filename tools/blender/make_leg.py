"""Writes scenes/assets/leg.glb, the walking leg of the `wading` preset: a closed tapered tube
(thigh, knee, shin, rounded hip and ankle ends) skinned to a two-bone armature, and one
animation clip, "walk", in which the hip moves forward at 0.3 m/s while the thigh swings and
the knee bends: two strides in 3 s (one every 1.5 s, 36 frames). Metres, glTF's y up, walking
along +x; the leg hangs straight at x = -0.45 m at the start, its ankle's end 1.5 cm up.

    blender -b --factory-startup -P tools/blender/make_leg.py -- scenes/assets/leg.glb

Two more arguments, rings and sides, make a finer leg (tide-bench mesh_refit makes one of
100k triangles: -- leg.glb 250 200).

Made with Blender 3.4 (Debian 12). The skin weights are set by height, not by Blender's
heat solve, so the file is the same on every run.
"""

import math
import sys

import bmesh
import bpy

HIP = 0.82  # hip joint height [m] (Blender's z up)
KNEE = 0.44
ANKLE = 0.06
RINGS = 40  # rings along the leg
SIDES = 24  # vertices around a ring
FPS = 24
SECONDS = 3.0
SPEED = 0.3  # forward speed of the hip [m/s]
STRIDE = 2  # swings in the clip


def radius_at(z):
    """The tube's radius at height z: a thigh of 7 cm tapering to a 4.5 cm ankle."""
    f = (z - ANKLE) / (HIP - ANKLE)
    return 0.045 + 0.025 * f


def leg_mesh(rings, sides):
    """A closed tube from ankle to hip with a pole at each end (a rounded cap): 2 x rings x
    sides + 2 x sides triangles."""
    bm = bmesh.new()
    loops = []
    for r in range(rings + 1):
        z = ANKLE + (HIP - ANKLE) * r / rings
        ring = []
        for s in range(sides):
            a = 2 * math.pi * s / sides
            rad = radius_at(z)
            ring.append(bm.verts.new((rad * math.cos(a), rad * math.sin(a), z)))
        loops.append(ring)
    bottom = bm.verts.new((0, 0, ANKLE - radius_at(ANKLE)))
    top = bm.verts.new((0, 0, HIP + radius_at(HIP)))
    for r in range(rings):
        for s in range(sides):
            t = (s + 1) % sides
            bm.faces.new((loops[r][s], loops[r][t], loops[r + 1][t], loops[r + 1][s]))
    for s in range(sides):
        t = (s + 1) % sides
        bm.faces.new((bottom, loops[0][t], loops[0][s]))
        bm.faces.new((top, loops[rings][s], loops[rings][t]))
    bmesh.ops.recalc_face_normals(bm, faces=bm.faces)
    bmesh.ops.triangulate(bm, faces=bm.faces)
    mesh = bpy.data.meshes.new("leg")
    bm.to_mesh(mesh)
    bm.free()
    return mesh


def armature():
    data = bpy.data.armatures.new("rig")
    rig = bpy.data.objects.new("rig", data)
    bpy.context.scene.collection.objects.link(rig)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    thigh = data.edit_bones.new("thigh")
    thigh.head, thigh.tail = (0, 0, HIP), (0, 0, KNEE)
    shin = data.edit_bones.new("shin")
    shin.head, shin.tail = (0, 0, KNEE), (0, 0, ANKLE)
    shin.parent = thigh
    shin.use_connect = True
    bpy.ops.object.mode_set(mode="OBJECT")
    return rig


def skin(leg, rig):
    """Weights by height: all thigh above the knee's band, all shin below, smooth between."""
    thigh = leg.vertex_groups.new(name="thigh")
    shin = leg.vertex_groups.new(name="shin")
    band = 0.06
    for v in leg.data.vertices:
        f = min(max((v.co.z - (KNEE - band)) / (2 * band), 0.0), 1.0)
        w = f * f * (3 - 2 * f)  # smoothstep: 1 at the thigh, 0 at the shin
        if w > 0:
            thigh.add([v.index], w, "REPLACE")
        if w < 1:
            shin.add([v.index], 1 - w, "REPLACE")
    leg.parent = rig
    mod = leg.modifiers.new("rig", "ARMATURE")
    mod.object = rig


def animate(rig):
    """The walk: the rig translates along +x; the thigh swings +-20 degrees about the
    sideways axis and the knee bends up to 55 degrees while the leg swings forward."""
    scene = bpy.context.scene
    scene.render.fps = FPS
    scene.frame_start = 0
    scene.frame_end = round(SECONDS * FPS)
    rig.animation_data_create()
    rig.animation_data.action = bpy.data.actions.new("walk")
    thigh = rig.pose.bones["thigh"]
    shin = rig.pose.bones["shin"]
    thigh.rotation_mode = shin.rotation_mode = "XYZ"
    for frame in range(scene.frame_start, scene.frame_end + 1):
        t = frame / FPS
        phase = 2 * math.pi * STRIDE * t / SECONDS
        rig.location = (-0.45 + SPEED * t, 0, 0)
        rig.keyframe_insert("location", frame=frame)
        # bone y runs down the leg; its local z is the sideways (Blender y) axis
        thigh.rotation_euler = (0, 0, 0)
        thigh.rotation_euler[2] = math.radians(20) * math.sin(phase)
        shin.rotation_euler = (0, 0, 0)
        shin.rotation_euler[2] = math.radians(55) * max(0.0, -math.cos(phase)) ** 2
        thigh.keyframe_insert("rotation_euler", frame=frame)
        shin.keyframe_insert("rotation_euler", frame=frame)


def main():
    args = sys.argv[sys.argv.index("--") + 1:]
    out = args[0]
    rings, sides = (int(args[1]), int(args[2])) if len(args) == 3 else (RINGS, SIDES)
    bpy.ops.object.select_all(action="SELECT")
    bpy.ops.object.delete()
    leg = bpy.data.objects.new("leg", leg_mesh(rings, sides))
    bpy.context.scene.collection.objects.link(leg)
    rig = armature()
    skin(leg, rig)
    animate(rig)
    bpy.ops.export_scene.gltf(filepath=out, export_format="GLB", export_animations=True,
                              export_skins=True, export_morph=False, export_normals=False,
                              export_texcoords=False, export_materials="NONE",
                              export_force_sampling=True, export_frame_range=True)


main()

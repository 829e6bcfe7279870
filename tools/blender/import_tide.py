"""Imports a tide shot into Blender: every fluid's surface mesh sequence and every solid's, the
obstacles (still, moving on keyframes, or an animated mesh's sequence), with the shot's
materials, camera, frame range and frame rate.

    blender -P tools/blender/import_tide.py -- shots/egg_floor
    blender -b -P tools/blender/import_tide.py -- shots/egg_floor --save egg_floor.blend

Each frame of a sequence is its own object, shown only on its frame (keyframed visibility),
so the .blend plays and renders without add-ons or scripts. tide is y-up and Blender z-up:
everything hangs under one empty, "tide_shot", turned 90 degrees about x. Shots with Kim 2000's
implicit surface have no meshes; export their level sets with `tide export SHOT` and load the
.vdb files as volumes instead. Tested with Blender 3.4 (Debian 12).
"""

import json
import math
import os
import struct
import sys

import bpy
import mathutils


def read_ply(path):
    """Vertices and triangles of a binary little-endian or ascii PLY as tide writes them."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header") + len(b"end_header")
    end = data.index(b"\n", end) + 1
    header = data[:end].decode("ascii").splitlines()
    fmt, elements = "", []
    for line in header:
        words = line.split()
        if not words:
            continue
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "element":
            elements.append([words[1], int(words[2]), []])
        elif words[0] == "property":
            elements[-1][2].append(words[1:])
    sizes = {"float": "f", "float32": "f", "double": "d", "float64": "d", "int": "i",
             "int32": "i", "uint": "I", "uint32": "I", "uchar": "B", "uint8": "B",
             "char": "b", "int8": "b", "short": "h", "ushort": "H"}
    verts, faces = [], []
    body = data[end:]
    if fmt == "ascii":
        tokens = iter(body.split())
        for name, count, props in elements:
            for _ in range(count):
                values = []
                for p in props:
                    if p[0] == "list":
                        n = int(next(tokens))
                        values.append([int(next(tokens)) for _ in range(n)])
                    else:
                        values.append(float(next(tokens)))
                if name == "vertex":
                    verts.append(tuple(values[:3]))
                elif name == "face":
                    faces.append(tuple(values[0]))
        return verts, faces
    at = 0
    for name, count, props in elements:
        if all(p[0] != "list" for p in props):
            layout = "<" + "".join(sizes[p[0]] for p in props)
            size = struct.calcsize(layout)
            for record in struct.iter_unpack(layout, body[at:at + size * count]):
                if name == "vertex":
                    verts.append(record[:3])
            at += size * count
        else:
            (_, count_type, index_type, _) = props[0]
            cs, isz = struct.calcsize(sizes[count_type]), struct.calcsize(sizes[index_type])
            for _ in range(count):
                (n,) = struct.unpack_from("<" + sizes[count_type], body, at)
                at += cs
                face = struct.unpack_from("<%d%s" % (n, sizes[index_type]), body, at)
                at += n * isz
                faces.append(face)
    return verts, faces


def material(name, spec):
    """A Principled BSDF from a tide material (the resolved render.materials entry)."""
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    bsdf = mat.node_tree.nodes.get("Principled BSDF")
    color = spec.get("color", [0.8, 0.8, 0.8])
    bsdf.inputs["Base Color"].default_value = (*color, 1.0)
    bsdf.inputs["Roughness"].default_value = spec.get("roughness", 0.5)
    bsdf.inputs["IOR"].default_value = spec.get("ior", 1.45)
    if spec.get("type") == "dielectric":
        # Blender 4 renamed the input.
        transmission = bsdf.inputs.get("Transmission Weight") or bsdf.inputs["Transmission"]
        transmission.default_value = 1.0
        bsdf.inputs["Base Color"].default_value = (*spec.get("absorption_color", [1, 1, 1]), 1.0)
    opacity = spec.get("opacity", 1.0)
    if opacity < 1:
        bsdf.inputs["Alpha"].default_value = opacity
        mat.blend_method = "BLEND"
    mat.diffuse_color = (*color, opacity)
    return mat


def show_only_on(obj, frame):
    """Keyframes obj visible on `frame` and hidden before and after (constant steps)."""
    for f, hidden in ((frame - 1, True), (frame, False), (frame + 1, True)):
        obj.hide_viewport = obj.hide_render = hidden
        obj.keyframe_insert("hide_viewport", frame=f)
        obj.keyframe_insert("hide_render", frame=f)
    for curve in obj.animation_data.action.fcurves:
        for key in curve.keyframe_points:
            key.interpolation = "CONSTANT"


def mesh_object(root, name, path, mat, smooth):
    """One object holding the PLY mesh at path, under root."""
    verts, faces = read_ply(path)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    mesh.update()
    for poly in mesh.polygons:
        poly.use_smooth = smooth
    if mat:
        mesh.materials.append(mat)
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.parent = root
    return obj


def import_sequence(root, name, folder, stem, frames, mat, smooth=True):
    """One object per frame file folder/stem_NNNN.ply found; returns how many were imported."""
    count = 0
    for f in range(1, frames + 1):
        path = os.path.join(folder, "%s_%04d.ply" % (stem, f))
        if not os.path.exists(path):
            continue
        show_only_on(mesh_object(root, "%s_%04d" % (name, f), path, mat, smooth), f)
        count += 1
    return count


def import_obstacles(root, sim, frames, materials, specs):
    """The obstacles the simulation wrote (sim/obstacles.json): a still one as one object; a
    rigid motion as one object keyed at every frame from sim/obstacles_NNNN.json (location,
    rotation, scale, interpolated linearly between frames); an animated mesh as its sequence
    of posed meshes. Returns {name: motion} for those imported."""
    listing = os.path.join(sim, "obstacles.json")
    if not os.path.exists(listing):
        return {}
    with open(listing) as f:
        obstacles = json.load(f)["obstacles"]
    imported = {}
    for ob in obstacles:
        name, motion = ob["name"], ob["motion"]
        if not specs.get(name, {}).get("visible", True):
            continue
        mat = materials.get(name)
        if motion == "animated":
            imported[name] = motion
            import_sequence(root, name, sim, "obstacle_" + name, frames, mat, smooth=False)
            continue
        obj = mesh_object(root, name, os.path.join(sim, ob["mesh"]), mat, smooth=False)
        imported[name] = motion
        if motion != "rigid":
            continue
        obj.rotation_mode = "QUATERNION"
        for frame in range(1, frames + 1):
            path = os.path.join(sim, "obstacles_%04d.json" % frame)
            if not os.path.exists(path):
                continue
            with open(path) as f:
                m = json.load(f)["obstacles"][name]["matrix"]
            obj.matrix_basis = mathutils.Matrix([m[0:4], m[4:8], m[8:12], m[12:16]])
            for channel in ("location", "rotation_quaternion", "scale"):
                obj.keyframe_insert(channel, frame=frame)
        if obj.animation_data:
            for curve in obj.animation_data.action.fcurves:
                for key in curve.keyframe_points:
                    key.interpolation = "LINEAR"
    return imported


def camera(root, spec):
    cam = bpy.data.cameras.new("tide_camera")
    cam.sensor_fit = "VERTICAL"
    cam.angle_y = math.radians(spec.get("fov_deg", 40))
    obj = bpy.data.objects.new("tide_camera", cam)
    bpy.context.scene.collection.objects.link(obj)
    obj.parent = root
    obj.location = spec.get("eye", [2, 1.5, 2.5])
    target = bpy.data.objects.new("tide_look_at", None)
    bpy.context.scene.collection.objects.link(target)
    target.parent = root
    target.location = spec.get("look_at", [0.5, 0.3, 0.5])
    track = obj.constraints.new("TRACK_TO")
    track.target = target
    track.track_axis = "TRACK_NEGATIVE_Z"
    track.up_axis = "UP_Y"
    bpy.context.scene.camera = obj
    return obj


def main(argv):
    if not argv:
        sys.exit("import_tide.py: give the shot folder after --, e.g. -- shots/egg_floor")
    shot, save = argv[0], None
    if "--save" in argv:
        save = argv[argv.index("--save") + 1]
    manifest_path = os.path.join(shot, "manifest.json")
    if not os.path.exists(manifest_path):
        sys.exit("import_tide.py: %s: no manifest.json; not a tide shot" % shot)
    with open(manifest_path) as f:
        manifest = json.load(f)
    scene_spec = manifest.get("scene", {})
    time = scene_spec.get("time", {})
    frames = int(time.get("frames", 1))
    render = scene_spec.get("render", {})
    sim = manifest.get("stages", {}).get("simulate", {})
    fluids, solids = sim.get("fluids", []), sim.get("solids", [])

    scene = bpy.context.scene
    for obj in list(bpy.data.objects):  # the startup file's cube, camera and light
        bpy.data.objects.remove(obj, do_unlink=True)
    world = scene.world or bpy.data.worlds.new("tide_sky")
    scene.world = world
    world.use_nodes = True
    sky = world.node_tree.nodes.get("Background")
    sky.inputs["Color"].default_value = (*render.get("background", [0.82, 0.87, 0.93]), 1.0)
    sky.inputs["Strength"].default_value = render.get("environment_intensity", 1.0)
    scene.frame_start, scene.frame_end = 1, frames
    scene.render.fps = int(round(time.get("fps", 24)))
    width, height = render.get("resolution", [640, 360])
    scene.render.resolution_x, scene.render.resolution_y = width, height

    root = bpy.data.objects.new("tide_shot", None)
    scene.collection.objects.link(root)
    root.rotation_euler = (math.radians(90), 0, 0)  # tide's +y up is Blender's +z

    # The materials as the render stage used them (named ones resolved), else the scene's.
    specs = manifest.get("stages", {}).get("render", {}).get("materials") or {
        name: spec for name, spec in render.get("materials", {}).items() if isinstance(spec, dict)}
    materials = {name: material(name, spec) for name, spec in specs.items()
                 if spec.get("visible", True)}
    summary = {"frames": frames, "sequences": {}, "materials": sorted(materials)}
    for name in fluids:
        summary["sequences"][name] = import_sequence(
            root, name, os.path.join(shot, "surface"), name, frames,
            materials.get(name, materials.get("liquid")))
    for name in solids:
        summary["sequences"][name] = import_sequence(
            root, name, os.path.join(shot, "sim"), "solid_" + name, frames, materials.get(name))
    summary["obstacles"] = import_obstacles(root, os.path.join(shot, "sim"), frames, materials,
                                            specs)
    camera(root, render.get("camera", {}))
    for i, light in enumerate(render.get("lights", [])):
        kind = {"point": "POINT", "area": "AREA", "directional": "SUN"}[light.get("type", "point")]
        data = bpy.data.lights.new("tide_light_%d" % i, kind)
        data.color = light.get("color", [1, 1, 1])
        data.energy = light.get("intensity", 1.0) * (4 * math.pi if kind == "POINT" else 1.0)
        obj = bpy.data.objects.new(data.name, data)
        scene.collection.objects.link(obj)
        obj.parent = root
        obj.location = light.get("position", [2, 4, 3])
        # Area and sun lights shine along their -z: turn it to the light's direction.
        direction = mathutils.Vector(light.get("direction", [0, -1, 0]))
        obj.rotation_mode = "QUATERNION"
        obj.rotation_quaternion = direction.to_track_quat("-Z", "Y")
    print("tide-import: " + json.dumps(summary))
    if save:
        bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(save))


main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])

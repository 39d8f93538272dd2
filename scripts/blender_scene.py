"""Rebuild an issgeo scene in Blender (3.4+): the textured Earth and the
camera of one frame, from the `scene/scene.json` that `issgeo report` writes.

Run headless:
    blender -b --factory-startup --python scripts/blender_scene.py -- \
        EXP/scene/scene.json FRAME_ID [out.png] [--scale 0.25] [--samples 4]

Without out.png the scene is built and saved next to scene.json as
<FRAME_ID>.blend (open it in Blender's UI). With out.png it is rendered with
Cycles on the CPU at the frame's pixel size times --scale.

Conventions (the same as issgeo's, see scene.json "conventions"):
  * Blender units are kilometres; the world frame is ECEF (x: lon 0 on the
    equator, y: lon 90 E, z: north pole), the Earth centre at the origin.
  * The Earth is a UV ellipsoid (WGS84 or a sphere) whose vertices sit at
    geodetic latitude/longitude nodes; each vertex carries the UV of its
    lat/lon in the equirectangular texture (u = (lon + 180) / 360,
    v = (lat + 90) / 180), so no projection node and no seam rotation is
    involved. Emission shader, black world.
  * The camera's rotation is issgeo's cam -> ECEF matrix as is: its columns
    (x right, y up, z backwards; looks along -z) are Blender's camera axes.
    Focal length and sensor width (mm) give issgeo's focal in pixels with
    the sensor fitted horizontally; issgeo's radial distortion k1 is not
    modelled by Blender's camera (a warning says so when k1 != 0).
"""
import json
import math
import os
import sys

import bpy
from mathutils import Matrix, Vector


def parse_args(argv):
    args = argv[argv.index("--") + 1:] if "--" in argv else []
    opts = {"scale": 1.0, "samples": 4, "segments": 512, "rings": 256}
    pos = []
    i = 0
    while i < len(args):
        a = args[i]
        if a.startswith("--") and a[2:] in opts:
            if i + 1 >= len(args):
                raise SystemExit(f"blender_scene.py: {a} needs a value")
            kind = type(opts[a[2:]])
            opts[a[2:]] = kind(args[i + 1])
            i += 2
        else:
            pos.append(a)
            i += 1
    if len(pos) < 2:
        raise SystemExit("usage: blender ... --python blender_scene.py -- scene.json FRAME_ID [out.png]")
    return pos[0], pos[1], (pos[2] if len(pos) > 2 else None), opts


def geodetic_to_ecef_km(lat, lon, a, b):
    """ECEF (km) of a point on the ellipsoid surface at geodetic lat, lon (rad)."""
    e2 = 1.0 - (b * b) / (a * a)
    sl, cl = math.sin(lat), math.cos(lat)
    n = a / math.sqrt(1.0 - e2 * sl * sl)
    return (n * cl * math.cos(lon), n * cl * math.sin(lon), n * (1.0 - e2) * sl)


def earth_mesh(earth, segments, rings):
    """Ellipsoid on a (rings + 1) x (segments + 1) lat/lon grid; the seam
    column is duplicated so that u runs 0..1 without wrapping."""
    a, b = earth["equatorial_radius_km"], earth["polar_radius_km"]
    verts, uvs = [], []
    for r in range(rings + 1):
        lat = math.pi / 2 - math.pi * r / rings
        for s in range(segments + 1):
            lon = -math.pi + 2 * math.pi * s / segments
            verts.append(geodetic_to_ecef_km(lat, lon, a, b))
            uvs.append((s / segments, 1.0 - r / rings))
    faces = []
    w = segments + 1
    for r in range(rings):
        for s in range(segments):
            i = r * w + s
            # Counter-clockwise seen from outside: outward normals.
            faces.append((i, i + w, i + w + 1, i + 1))
    me = bpy.data.meshes.new("earth")
    me.from_pydata(verts, [], faces)
    uv = me.uv_layers.new(name="lonlat")
    for poly in me.polygons:
        poly.use_smooth = True
        for li in poly.loop_indices:
            uv.data[li].uv = uvs[me.loops[li].vertex_index]
    me.update()
    return me


def earth_material(texture_path):
    img = bpy.data.images.load(os.path.abspath(texture_path))
    img.colorspace_settings.name = "sRGB"
    mat = bpy.data.materials.new("night_lights")
    mat.use_nodes = True
    nt = mat.node_tree
    for n in list(nt.nodes):
        nt.nodes.remove(n)
    uvmap = nt.nodes.new("ShaderNodeUVMap")
    uvmap.uv_map = "lonlat"
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = img
    tex.interpolation = "Linear"
    tex.extension = "EXTEND"
    emit = nt.nodes.new("ShaderNodeEmission")
    emit.inputs["Strength"].default_value = 1.0
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(uvmap.outputs["UV"], tex.inputs["Vector"])
    nt.links.new(tex.outputs["Color"], emit.inputs["Color"])
    nt.links.new(emit.outputs["Emission"], out.inputs["Surface"])
    return mat


def add_camera(scene, f):
    cam_data = bpy.data.cameras.new(f["id"])
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.sensor_width = f["sensor_mm"][0]
    cam_data.sensor_height = f["sensor_mm"][1]
    # focal_px = width_px * lens / sensor_width (horizontal fit).
    cam_data.lens = f["focal_px"] * f["sensor_mm"][0] / f["width_px"]
    cam_data.clip_start = 1.0
    cam_data.clip_end = 50000.0
    cam = bpy.data.objects.new(f["id"], cam_data)
    rot = Matrix(f["rot_cam_to_ecef_rows"])
    m = rot.to_4x4()
    m.translation = Vector(f["position_ecef_km"])
    cam.matrix_world = m
    scene.collection.objects.link(cam)
    scene.camera = cam
    if abs(f.get("k1", 0.0)) > 0.0:
        print(f"blender_scene.py: warning: k1 = {f['k1']} is not modelled by Blender's camera")
    return cam


def main():
    scene_path, frame_id, out_png, opts = parse_args(sys.argv)
    with open(scene_path) as fh:
        data = json.load(fh)
    frames = {f["id"]: f for f in data["frames"]}
    if frame_id not in frames:
        raise SystemExit(f"blender_scene.py: {scene_path} has no frame {frame_id} "
                         f"(it has {', '.join(sorted(frames)) or 'none'})")
    f = frames[frame_id]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    earth = bpy.data.objects.new("earth", earth_mesh(data["earth"], opts["segments"], opts["rings"]))
    earth.data.materials.append(earth_material(data["texture"]))
    scene.collection.objects.link(earth)
    add_camera(scene, f)
    world = bpy.data.worlds.new("black")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0, 0, 0, 1)
    scene.world = world
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.render.resolution_x = max(1, round(f["width_px"] * opts["scale"]))
    scene.render.resolution_y = max(1, round(f["height_px"] * opts["scale"]))
    scene.render.resolution_percentage = 100
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = opts["samples"]
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.max_bounces = 0
    if out_png is None:
        blend = os.path.join(os.path.dirname(os.path.abspath(scene_path)), f"{frame_id}.blend")
        bpy.ops.wm.save_as_mainfile(filepath=blend)
        print(f"blender_scene.py: wrote {blend}")
        return
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.filepath = os.path.abspath(out_png)
    bpy.ops.render.render(write_still=True)
    print(f"blender_scene.py: wrote {out_png}")


main()

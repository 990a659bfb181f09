"""Renders the ground-truth multi-view scenes of `data/scenes/` with Blender's Cycles (CPU).

Developer tooling, not part of the product: the scenes are the benchmark's inputs with known
answers (true base colour, roughness, metallicity, depth and cameras), which no downloadable
dataset offers here.

Install (a venv outside the repository; the bpy wheel is ~500 MB and needs Python 3.11):

    python3.11 -m venv ~/.cache/geoid/bpy-venv
    ~/.cache/geoid/bpy-venv/bin/pip install bpy==4.2.0

Run (from the repository root). 32 views at 384x288, 32 samples, took 1537 s (room), 1008 s
(tabletop) and 786 s (courtyard) on the 2-core development VM shared with other builds:

    ~/.cache/geoid/bpy-venv/bin/python scripts/scenes/render_scenes.py --out data/scenes
    ~/.cache/geoid/bpy-venv/bin/python scripts/scenes/render_scenes.py --out data/validation \
        --scenes study,patio                            # the tuning scenes (7.5 min each)
    ~/.cache/geoid/bpy-venv/bin/python scripts/scenes/render_scenes.py --out /tmp/s \
        --scenes tabletop --views 4 --samples 8        # a quick look

Per scene folder (layout documented in README.md, "Rendered scenes"):

    images/<view>.png            the render, sRGB 8-bit ("Standard" view transform, no tone curve)
    gt/<view>/albedo.exr         true base colour, linear RGB, through a custom AOV wired to the
                                 Principled BSDF's Base Color input (Blender's Diffuse Color pass
                                 is base colour x (1 - metallic), which is not the albedo)
    gt/<view>/roughness.png      Principled roughness, through an AOV, 16-bit linear
    gt/<view>/metallic.png       Principled metallic, through an AOV, 16-bit linear
    depth/<view>.png             z-depth along the optical axis (Cycles' Z pass), 16-bit, in
                                 millimetres (`depth_unit_m` in scene.json), 0 where a pixel sees
                                 the sky
    cameras.json                 per view: width, height, K, OpenCV camera-from-world [R | t]
    scene.json                   render settings (samples, denoiser, seed, filter), capture order

Albedo is half-float EXR with ZIP compression (11 significant bits); roughness, metallic and
depth are 16-bit gray PNG written raw (no view transform), since Blender 4.2 writes no
one-channel EXR and a three-channel one costs three times the space: the three scenes take
34 MB. `data/scenes/SHA256SUMS` lists every file (`sha256sum -c SHA256SUMS` in data/scenes).

The pixel filter is 0.01 px wide, so every sample of a pixel passes through its centre: each
pixel's maps and depth then belong to one surface point, the point that unprojecting the depth
at the pixel centre gives back. The price is an RGB image without anti-aliasing.

View names are random hex strings drawn from the seed, so name order is not capture order (the
images come as an unordered photo collection); `scene.json` lists the capture order.
"""

import argparse
import json
import math
import os
import random
import shutil
import struct
import sys
import time
import zlib

import bpy
from mathutils import Matrix, Vector

SEED = 8


# ---------------------------------------------------------------------------------------------
# Materials: procedural base colour, per-object roughness / metallic, all three also to AOVs.


def _tree(mat):
    mat.use_nodes = True
    nt = mat.node_tree
    for n in list(nt.nodes):
        nt.nodes.remove(n)
    return nt


def _coord(nt, scale):
    """World position x `scale`: the same texture density on every object whatever its scale
    (object and generated coordinates stretch with the object). The scenes are static."""
    geo = nt.nodes.new("ShaderNodeNewGeometry")
    mp = nt.nodes.new("ShaderNodeMapping")
    mp.inputs["Scale"].default_value = (scale, scale, scale)
    nt.links.new(geo.outputs["Position"], mp.inputs["Vector"])
    return mp.outputs["Vector"]


def _ramp(nt, fac, c1, c2):
    mix = nt.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    nt.links.new(fac, mix.inputs["Factor"])
    mix.inputs["A"].default_value = (*c1, 1.0)
    mix.inputs["B"].default_value = (*c2, 1.0)
    return mix.outputs["Result"]


def colour(kind, c1, c2=None, scale=1.0):
    """A base colour builder: plain, checker, noise, wave, brick or voronoi between two colours."""

    def build(nt):
        if kind == "plain":
            rgb = nt.nodes.new("ShaderNodeRGB")
            rgb.outputs[0].default_value = (*c1, 1.0)
            return rgb.outputs[0]
        vec = _coord(nt, scale)
        if kind == "checker":
            t = nt.nodes.new("ShaderNodeTexChecker")
            t.inputs["Scale"].default_value = 1.0
            t.inputs["Color1"].default_value = (*c1, 1.0)
            t.inputs["Color2"].default_value = (*c2, 1.0)
            nt.links.new(vec, t.inputs["Vector"])
            return t.outputs["Color"]
        if kind == "brick":
            t = nt.nodes.new("ShaderNodeTexBrick")
            t.inputs["Scale"].default_value = 1.0
            t.inputs["Color1"].default_value = (*c1, 1.0)
            t.inputs["Color2"].default_value = (*[0.8 * c for c in c1], 1.0)
            t.inputs["Mortar"].default_value = (*c2, 1.0)
            nt.links.new(vec, t.inputs["Vector"])
            return t.outputs["Color"]
        if kind == "noise":
            t = nt.nodes.new("ShaderNodeTexNoise")
            t.inputs["Scale"].default_value = 1.0
            t.inputs["Detail"].default_value = 4.0
            fac = t.outputs["Fac"]
        elif kind == "wave":
            t = nt.nodes.new("ShaderNodeTexWave")
            t.inputs["Scale"].default_value = 1.0
            t.inputs["Distortion"].default_value = 4.0
            fac = t.outputs["Fac"]
        elif kind == "voronoi":
            t = nt.nodes.new("ShaderNodeTexVoronoi")
            t.inputs["Scale"].default_value = 1.0
            fac = t.outputs["Distance"]
        else:
            raise ValueError(kind)
        nt.links.new(vec, t.inputs["Vector"])
        return _ramp(nt, fac, c1, c2)

    return build


def material(name, base, roughness, metallic, rough_noise=0.0, scale=1.0):
    """A Principled BSDF whose base colour, roughness and metallic also feed the AOVs.

    `rough_noise` > 0 makes roughness vary with a noise texture (+- rough_noise around the
    value), so some surfaces have textured roughness too.
    """
    mat = bpy.data.materials.new(name)
    nt = _tree(mat)
    bsdf = nt.nodes.new("ShaderNodeBsdfPrincipled")
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    col = base(nt)
    nt.links.new(col, bsdf.inputs["Base Color"])
    if rough_noise > 0:
        t = nt.nodes.new("ShaderNodeTexNoise")
        t.inputs["Scale"].default_value = 3.0 * scale
        nt.links.new(_coord(nt, 1.0), t.inputs["Vector"])
        mr = nt.nodes.new("ShaderNodeMapRange")
        mr.inputs["To Min"].default_value = roughness - rough_noise
        mr.inputs["To Max"].default_value = roughness + rough_noise
        nt.links.new(t.outputs["Fac"], mr.inputs["Value"])
        rough = mr.outputs["Result"]
    else:
        v = nt.nodes.new("ShaderNodeValue")
        v.outputs[0].default_value = roughness
        rough = v.outputs[0]
    metal = nt.nodes.new("ShaderNodeValue")
    metal.outputs[0].default_value = metallic
    nt.links.new(rough, bsdf.inputs["Roughness"])
    nt.links.new(metal.outputs[0], bsdf.inputs["Metallic"])
    for aov_name, sock, slot in (
        ("albedo", col, "Color"),
        ("roughness", rough, "Value"),
        ("metallic", metal.outputs[0], "Value"),
    ):
        aov = nt.nodes.new("ShaderNodeOutputAOV")
        aov.aov_name = aov_name
        nt.links.new(sock, aov.inputs[slot])
    return mat


# ---------------------------------------------------------------------------------------------
# Geometry helpers (Blender world: metres, Z up).


def box(name, centre, size, mat, rot_z=0.0):
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=centre, rotation=(0, 0, rot_z))
    o = bpy.context.active_object
    o.name = name
    o.scale = size
    o.data.materials.append(mat)
    return o


def sphere(name, centre, radius, mat):
    bpy.ops.mesh.primitive_uv_sphere_add(radius=radius, location=centre, segments=48, ring_count=24)
    o = bpy.context.active_object
    o.name = name
    bpy.ops.object.shade_smooth()
    o.data.materials.append(mat)
    return o


def cylinder(name, centre, radius, depth, mat):
    bpy.ops.mesh.primitive_cylinder_add(radius=radius, depth=depth, location=centre, vertices=48)
    o = bpy.context.active_object
    o.name = name
    o.data.materials.append(mat)
    return o


def torus(name, centre, major, minor, mat, rot=(0, 0, 0)):
    bpy.ops.mesh.primitive_torus_add(
        major_radius=major, minor_radius=minor, location=centre, rotation=rot
    )
    o = bpy.context.active_object
    o.name = name
    bpy.ops.object.shade_smooth()
    o.data.materials.append(mat)
    return o


def monkey(name, centre, size, mat, rot_z=0.0):
    bpy.ops.mesh.primitive_monkey_add(size=size, location=centre, rotation=(0, 0, rot_z))
    o = bpy.context.active_object
    o.name = name
    mod = o.modifiers.new("subsurf", "SUBSURF")
    mod.levels = 1
    mod.render_levels = 2
    bpy.ops.object.shade_smooth()
    o.data.materials.append(mat)
    return o


def rock(name, centre, size, mat, seed):
    bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=3, radius=1.0, location=centre)
    o = bpy.context.active_object
    o.name = name
    r = random.Random(seed)
    for v in o.data.vertices:
        v.co *= 1.0 + 0.15 * (r.random() - 0.5)
    o.scale = size
    o.data.materials.append(mat)
    return o


def light(kind, location, energy, size=0.5, target=None, colour_=(1, 1, 1)):
    data = bpy.data.lights.new(f"{kind}_{len(bpy.data.lights)}", kind)
    data.energy = energy
    data.color = colour_
    if kind == "AREA":
        data.size = size
    elif kind in ("POINT", "SPOT"):
        data.shadow_soft_size = size
    elif kind == "SUN":
        data.angle = size
    o = bpy.data.objects.new(data.name, data)
    bpy.context.scene.collection.objects.link(o)
    o.location = location
    if target is not None:
        d = Vector(target) - Vector(location)
        o.rotation_euler = d.to_track_quat("-Z", "Y").to_euler()
    return o


# ---------------------------------------------------------------------------------------------
# Scenes. Each returns the capture path: a list of (eye, look-at target) in capture order.


def handheld_path(n, centre, radius, height, arc, target, rng, start=0.0, wobble=0.06):
    """A walk along an arc of `arc` radians around `centre`, the camera pointed at `target`, with
    the position and aim jitter and the height drift of a hand-held capture."""
    path = []
    for i in range(n):
        a = start + arc * (i / max(n - 1, 1) - 0.5)
        eye = Vector(
            (
                centre[0] + radius * math.cos(a) + rng.gauss(0, wobble),
                centre[1] + radius * math.sin(a) + rng.gauss(0, wobble),
                height + 0.15 * math.sin(3.1 * a) + rng.gauss(0, wobble),
            )
        )
        aim = Vector(target) + Vector([rng.gauss(0, 0.12) for _ in range(3)])
        path.append((eye, aim))
    return path


def scene_room(rng, n):
    """A furnished room: textured floor and a brick wall, plain walls and ceiling, a table with
    objects of different metals and plastics, a shelf with books, ceiling and window lights."""
    wood = material("wood", colour("wave", (0.35, 0.2, 0.09), (0.6, 0.4, 0.2), 1.5), 0.45, 0.0, 0.15)
    plaster = material("plaster", colour("plain", (0.75, 0.72, 0.66)), 0.9, 0.0)
    brick = material("brick", colour("brick", (0.5, 0.17, 0.1), (0.7, 0.7, 0.65), 2.0), 0.85, 0.0)
    table_top = material("table_top", colour("noise", (0.15, 0.2, 0.25), (0.45, 0.4, 0.35), 6.0), 0.3, 0.0)
    steel = material("steel", colour("plain", (0.8, 0.8, 0.82)), 0.25, 1.0)
    gold = material("gold", colour("plain", (1.0, 0.76, 0.33)), 0.15, 1.0)
    red = material("red_plastic", colour("plain", (0.7, 0.05, 0.04)), 0.35, 0.0)
    checker = material("checker", colour("checker", (0.9, 0.9, 0.85), (0.1, 0.25, 0.5), 12.0), 0.5, 0.0)
    copper = material("copper", colour("noise", (0.95, 0.55, 0.4), (0.7, 0.35, 0.25), 20.0), 0.35, 1.0)
    green = material("green", colour("plain", (0.1, 0.45, 0.15)), 0.6, 0.0)
    shelf_wood = material("shelf", colour("wave", (0.5, 0.35, 0.2), (0.3, 0.18, 0.1), 3.0), 0.6, 0.0)
    # Room 6 x 5 x 2.8 m.
    box("floor", (0, 0, -0.05), (6, 5, 0.1), wood)
    box("ceiling", (0, 0, 2.85), (6, 5, 0.1), plaster)
    box("wall_back", (0, 2.55, 1.4), (6, 0.1, 2.8), brick)
    box("wall_left", (-3.05, 0, 1.4), (0.1, 5, 2.8), plaster)
    box("wall_right", (3.05, 0, 1.4), (0.1, 5, 2.8), plaster)
    box("wall_front", (0, -2.55, 1.4), (6, 0.1, 2.8), plaster)
    # Table.
    box("table", (0, 0.6, 0.75), (1.6, 0.9, 0.05), table_top)
    for sx in (-0.72, 0.72):
        for sy in (0.22, 0.98):
            box("leg", (sx, sy, 0.37), (0.06, 0.06, 0.74), steel)
    sphere("gold_ball", (-0.4, 0.55, 0.93), 0.16, gold)
    cylinder("red_cup", (0.1, 0.75, 0.87), 0.08, 0.2, red)
    box("checker_box", (0.45, 0.45, 0.87), (0.2, 0.2, 0.2), checker, rot_z=0.5)
    torus("copper_ring", (-0.05, 0.35, 0.8), 0.12, 0.035, copper)
    # Shelf against the back wall with books.
    for z in (0.3, 0.8, 1.3, 1.8):
        box("board", (-2.0, 2.3, z), (1.4, 0.35, 0.03), shelf_wood)
    for sx in (-2.68, -1.32):
        box("side", (sx, 2.3, 1.05), (0.04, 0.35, 1.55), shelf_wood)
    book_mats = [red, green, checker, steel]
    for row, z in enumerate((0.3, 0.8, 1.3)):
        x = -2.6
        while x < -1.5:
            w = rng.uniform(0.04, 0.09)
            h = rng.uniform(0.22, 0.36)
            box("book", (x + w / 2, 2.3, z + 0.015 + h / 2), (w, 0.25, h), book_mats[rng.randrange(4)])
            x += w + 0.01
    sphere("globe", (-1.7, 2.3, 1.93), 0.12, steel)
    box("cabinet", (2.2, 2.1, 0.45), (1.0, 0.6, 0.9), green)
    sphere("lamp_ball", (2.2, 2.1, 1.05), 0.15, copper)
    light("AREA", (0.0, 0.3, 2.7), 80.0, size=1.2, target=(0, 0.3, 0))
    light("POINT", (2.0, -1.0, 2.0), 60.0, size=0.1, colour_=(1.0, 0.9, 0.75))
    light("SPOT", (-2.5, -2.0, 2.5), 150.0, size=0.05, target=(0, 0.6, 0.8))
    return handheld_path(n, (0.0, 0.2), 2.0, 1.45, 2.2, (-0.4, 0.9, 0.8), rng, start=-math.pi / 2)


def scene_tabletop(rng, n):
    """Objects on a marble-like table: chrome, copper, a checker cube, a striped cylinder, a
    monkey head, a plain ball; a key light that casts hard shadows and a soft fill."""
    marble = material("marble", colour("voronoi", (0.85, 0.83, 0.8), (0.35, 0.35, 0.4), 8.0), 0.2, 0.0, 0.1)
    backdrop = material("backdrop", colour("plain", (0.55, 0.6, 0.65)), 0.8, 0.0)
    chrome = material("chrome", colour("plain", (0.9, 0.9, 0.9)), 0.05, 1.0)
    copper = material("copper", colour("plain", (0.95, 0.6, 0.45)), 0.3, 1.0)
    checker = material("checker", colour("checker", (0.95, 0.85, 0.2), (0.15, 0.15, 0.6), 20.0), 0.55, 0.0)
    stripes = material("stripes", colour("wave", (0.8, 0.2, 0.2), (0.95, 0.9, 0.85), 15.0), 0.4, 0.0)
    clay = material("clay", colour("noise", (0.6, 0.35, 0.25), (0.3, 0.15, 0.1), 20.0), 0.75, 0.0)
    plain = material("plain_ball", colour("plain", (0.2, 0.55, 0.3)), 0.5, 0.0)
    box("table", (0, 0, -0.025), (1.6, 1.2, 0.05), marble)
    box("floor", (0, 0, -0.8), (8, 8, 0.1), backdrop)
    box("backdrop", (0, 1.6, 0.6), (4, 0.1, 3), backdrop)
    sphere("chrome_ball", (-0.25, 0.1, 0.1), 0.1, chrome)
    cylinder("copper_can", (0.25, 0.2, 0.09), 0.06, 0.18, copper)
    box("checker_cube", (0.05, -0.15, 0.07), (0.14, 0.14, 0.14), checker, rot_z=0.7)
    cylinder("striped", (-0.05, 0.35, 0.12), 0.07, 0.24, stripes)
    monkey("monkey", (0.32, -0.2, 0.1), 0.18, clay, rot_z=0.3)
    sphere("plain_ball", (-0.4, -0.25, 0.07), 0.07, plain)
    light("AREA", (1.2, -1.0, 1.4), 15.0, size=0.3, target=(0, 0, 0))
    light("AREA", (-1.5, -0.5, 1.0), 4.0, size=2.0, target=(0, 0, 0))
    return handheld_path(n, (0.0, 0.0), 0.95, 0.55, 2.6, (0.0, 0.05, 0.05), rng, start=-math.pi / 2, wobble=0.03)


def world_hdri(file, strength):
    """Lights the world with one of Blender's bundled HDRIs."""
    nt = bpy.context.scene.world.node_tree
    env = nt.nodes.new("ShaderNodeTexEnvironment")
    hdri = os.path.join(bpy.utils.system_resource("DATAFILES", path="studiolights/world"), file)
    env.image = bpy.data.images.load(hdri)
    bg = nt.nodes["Background"]
    bg.inputs["Strength"].default_value = strength
    nt.links.new(env.outputs["Color"], bg.inputs["Color"])


def scene_courtyard(rng, n):
    """An outdoor-like yard under Blender's bundled courtyard HDRI and a sun: grassy ground, a
    brick hut, rocks, a metal post and a bench; the sky is visible (no depth there)."""
    world_hdri("courtyard.exr", 1.0)
    grass = material("grass", colour("noise", (0.12, 0.3, 0.06), (0.3, 0.4, 0.12), 2.0), 0.85, 0.0, 0.1)
    brick = material("brick", colour("brick", (0.55, 0.25, 0.15), (0.6, 0.6, 0.55), 2.5), 0.8, 0.0)
    roof = material("roof", colour("plain", (0.25, 0.25, 0.28)), 0.5, 0.0)
    stone = material("stone", colour("voronoi", (0.5, 0.48, 0.45), (0.3, 0.3, 0.3), 2.5), 0.7, 0.0)
    metal = material("post", colour("plain", (0.7, 0.72, 0.75)), 0.3, 1.0)
    bench = material("bench", colour("wave", (0.45, 0.28, 0.12), (0.3, 0.17, 0.08), 2.0), 0.55, 0.0)
    paint = material("paint", colour("plain", (0.1, 0.2, 0.7)), 0.2, 0.0)
    box("ground", (0, 0, -0.05), (30, 30, 0.1), grass)
    box("hut", (0, 3.0, 1.2), (3.0, 2.0, 2.4), brick)
    box("roof", (0, 3.0, 2.5), (3.4, 2.4, 0.2), roof)
    box("door", (0.6, 1.99, 0.9), (0.8, 0.02, 1.8), paint)
    for i, (x, y, s) in enumerate(((-2.0, 1.0, 0.5), (2.2, 0.5, 0.35), (-1.2, -0.8, 0.25))):
        rock(f"rock{i}", (x, y, s * 0.6), (s, s * 1.2, s * 0.8), stone, seed=SEED + i)
    cylinder("post", (1.2, -0.3, 1.0), 0.05, 2.0, metal)
    sphere("post_ball", (1.2, -0.3, 2.05), 0.1, metal)
    box("bench_seat", (-0.6, 0.8, 0.45), (1.4, 0.4, 0.06), bench)
    for sx in (-1.2, 0.0):
        box("bench_leg", (sx, 0.8, 0.21), (0.06, 0.35, 0.42), metal)
    light("SUN", (0, 0, 10), 3.0, size=0.02, target=(1.0, 2.0, 0.0))
    return handheld_path(n, (0.0, 0.8), 5.0, 1.6, 1.6, (0.0, 1.5, 0.8), rng, start=-math.pi / 2, wobble=0.1)


def scene_study(rng, n):
    """A study, for tuning only: a desk with a ceramic mug, an aluminium ball, a brass ring, a
    plaster bust and a row of books, a rug, painted walls with a tiled one; a window-like area
    light and a warm lamp."""
    rug = material("rug", colour("checker", (0.55, 0.12, 0.1), (0.85, 0.8, 0.65), 5.0), 0.95, 0.0)
    paint = material("paint", colour("plain", (0.55, 0.62, 0.7)), 0.85, 0.0)
    tiles = material("tiles", colour("brick", (0.2, 0.35, 0.4), (0.9, 0.9, 0.88), 4.0), 0.25, 0.0)
    desk = material("desk", colour("wave", (0.55, 0.33, 0.15), (0.35, 0.2, 0.08), 2.5), 0.4, 0.0, 0.1)
    ceramic = material("ceramic", colour("plain", (0.88, 0.87, 0.82)), 0.12, 0.0)
    aluminium = material("aluminium", colour("plain", (0.91, 0.92, 0.92)), 0.35, 1.0)
    brass = material("brass", colour("noise", (0.9, 0.72, 0.35), (0.75, 0.55, 0.25), 15.0), 0.2, 1.0)
    plaster = material("plaster", colour("plain", (0.8, 0.78, 0.72)), 0.7, 0.0)
    leather = material("leather", colour("voronoi", (0.3, 0.12, 0.06), (0.18, 0.07, 0.03), 10.0), 0.6, 0.0)
    blue = material("blue", colour("plain", (0.08, 0.15, 0.55)), 0.45, 0.0)
    yellow = material("yellow", colour("plain", (0.85, 0.7, 0.1)), 0.5, 0.0)
    # Room 5 x 4 x 2.6 m.
    box("floor", (0, 0, -0.05), (5, 4, 0.1), rug)
    box("ceiling", (0, 0, 2.65), (5, 4, 0.1), paint)
    box("wall_back", (0, 2.05, 1.3), (5, 0.1, 2.6), tiles)
    box("wall_left", (-2.55, 0, 1.3), (0.1, 4, 2.6), paint)
    box("wall_right", (2.55, 0, 1.3), (0.1, 4, 2.6), paint)
    box("wall_front", (0, -2.05, 1.3), (5, 0.1, 2.6), paint)
    box("desk", (0.2, 1.2, 0.72), (1.8, 0.8, 0.05), desk)
    for sx in (-0.62, 1.02):
        box("desk_side", (sx, 1.2, 0.35), (0.05, 0.75, 0.7), desk)
    cylinder("mug", (-0.35, 1.05, 0.8), 0.05, 0.11, ceramic)
    sphere("ball", (0.05, 1.3, 0.86), 0.11, aluminium)
    torus("ring", (0.45, 0.95, 0.77), 0.09, 0.03, brass)
    monkey("bust", (0.8, 1.35, 0.87), 0.22, plaster, rot_z=-0.4)
    x = -0.5
    while x < -0.05:
        w = rng.uniform(0.035, 0.07)
        h = rng.uniform(0.18, 0.28)
        mat = (leather, blue, yellow)[rng.randrange(3)]
        box("book", (x + w / 2, 1.45, 0.745 + h / 2), (w, 0.2, h), mat)
        x += w + 0.008
    box("chair_seat", (0.1, 0.45, 0.45), (0.5, 0.5, 0.05), leather, rot_z=0.2)
    box("cabinet", (-1.9, 1.6, 0.5), (0.8, 0.7, 1.0), blue)
    sphere("cabinet_knob", (-1.9, 1.23, 0.7), 0.04, brass)
    light("AREA", (-2.4, 0.0, 1.6), 45.0, size=1.5, target=(0.2, 1.2, 0.8), colour_=(0.9, 0.95, 1.0))
    light("POINT", (1.4, 1.5, 1.5), 20.0, size=0.08, colour_=(1.0, 0.8, 0.55))
    return handheld_path(n, (0.2, 0.1), 1.15, 1.25, 2.0, (0.2, 1.2, 0.8), rng, start=-math.pi / 2, wobble=0.04)


def scene_patio(rng, n):
    """A patio, for tuning only: stone paving under Blender's bundled forest HDRI and a low sun,
    a painted planter with a shrub-like rock, steel bollards, a wooden table with a copper bowl,
    a ball; the sky is visible (no depth there)."""
    world_hdri("forest.exr", 0.8)
    paving = material("paving", colour("brick", (0.45, 0.43, 0.4), (0.25, 0.24, 0.22), 1.5), 0.75, 0.0, 0.1)
    planter = material("planter", colour("plain", (0.7, 0.3, 0.12)), 0.6, 0.0)
    shrub = material("shrub", colour("noise", (0.08, 0.25, 0.05), (0.2, 0.35, 0.1), 6.0), 0.9, 0.0)
    steel = material("steel", colour("plain", (0.75, 0.76, 0.78)), 0.2, 1.0)
    teak = material("teak", colour("wave", (0.5, 0.3, 0.15), (0.3, 0.18, 0.09), 3.0), 0.5, 0.0)
    copper = material("copper", colour("plain", (0.95, 0.58, 0.42)), 0.25, 1.0)
    ball = material("ball", colour("checker", (0.9, 0.9, 0.9), (0.05, 0.05, 0.05), 8.0), 0.4, 0.0)
    wall = material("wall", colour("voronoi", (0.8, 0.75, 0.65), (0.6, 0.55, 0.45), 3.0), 0.85, 0.0)
    box("ground", (0, 0, -0.05), (24, 24, 0.1), paving)
    box("wall", (0, 3.5, 0.6), (6.0, 0.3, 1.2), wall)
    box("planter", (-1.6, 1.6, 0.3), (0.9, 0.9, 0.6), planter)
    rock("shrub", (-1.6, 1.6, 0.85), (0.45, 0.45, 0.4), shrub, seed=SEED + 10)
    for i, x in enumerate((1.2, 1.8, 2.4)):
        cylinder(f"bollard{i}", (x, 0.2 + 0.3 * i, 0.4), 0.06, 0.8, steel)
        sphere(f"bollard_cap{i}", (x, 0.2 + 0.3 * i, 0.82), 0.065, steel)
    box("table", (0.0, 1.4, 0.7), (1.2, 0.8, 0.05), teak)
    for sx in (-0.5, 0.5):
        for sy in (1.1, 1.7):
            box("table_leg", (sx, sy, 0.34), (0.05, 0.05, 0.68), teak)
    sphere("bowl", (0.15, 1.4, 0.76), 0.12, copper)
    sphere("ball", (0.9, -0.4, 0.15), 0.15, ball)
    light("SUN", (0, 0, 10), 1.2, size=0.03, target=(-1.5, 1.0, 0.0))
    return handheld_path(n, (0.0, 0.8), 2.7, 1.4, 1.8, (0.0, 1.4, 0.5), rng, start=-math.pi / 2, wobble=0.06)


SCENES = {
    "room": scene_room,
    "tabletop": scene_tabletop,
    "courtyard": scene_courtyard,
    "study": scene_study,
    "patio": scene_patio,
}

# The benchmark's scenes (data/scenes/); the others tune defaults (data/validation/) and are
# never scored as results, so the defaults are not fitted to the benchmark.
BENCHMARK = ("room", "tabletop", "courtyard")
LENS_MM = {"tabletop": 35.0, "study": 28.0}


# ---------------------------------------------------------------------------------------------
# Rendering and cameras.


def setup_render(width, height, samples, tmp):
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    sc.cycles.device = "CPU"
    sc.cycles.samples = samples
    sc.cycles.use_adaptive_sampling = False
    sc.cycles.use_denoising = True
    sc.cycles.denoiser = "OPENIMAGEDENOISE"
    sc.cycles.seed = SEED
    sc.cycles.filter_width = 0.01
    sc.cycles.max_bounces = 4
    sc.cycles.diffuse_bounces = 2
    sc.cycles.glossy_bounces = 3
    sc.cycles.transmission_bounces = 0
    sc.cycles.transparent_max_bounces = 0
    sc.cycles.caustics_reflective = False
    sc.cycles.caustics_refractive = False
    sc.render.resolution_x = width
    sc.render.resolution_y = height
    sc.render.resolution_percentage = 100
    sc.render.pixel_aspect_x = 1.0
    sc.render.pixel_aspect_y = 1.0
    sc.render.film_transparent = False
    sc.render.image_settings.file_format = "PNG"
    sc.render.image_settings.color_mode = "RGB"
    sc.render.image_settings.color_depth = "8"
    sc.view_settings.view_transform = "Standard"
    sc.view_settings.look = "None"
    sc.view_settings.exposure = 0.0
    sc.view_settings.gamma = 1.0
    vl = sc.view_layers[0]
    vl.use_pass_z = True
    for name, kind in (("albedo", "COLOR"), ("roughness", "VALUE"), ("metallic", "VALUE")):
        aov = vl.aovs.add()
        aov.name = name
        aov.type = kind
    # Compositor: the image to the render result, the maps to half EXR files.
    sc.use_nodes = True
    nt = sc.node_tree
    for n in list(nt.nodes):
        nt.nodes.remove(n)
    rl = nt.nodes.new("CompositorNodeRLayers")
    comp = nt.nodes.new("CompositorNodeComposite")
    nt.links.new(rl.outputs["Image"], comp.inputs["Image"])
    fo = nt.nodes.new("CompositorNodeOutputFile")
    fo.base_path = tmp
    fo.format.file_format = "OPEN_EXR"
    fo.format.color_depth = "16"
    fo.format.exr_codec = "ZIP"
    fo.file_slots.clear()
    for name in ("albedo", "roughness", "metallic", "depth"):
        fo.file_slots.new(name)
        slot = fo.file_slots[name]
        slot.use_node_format = False
        src = rl.outputs["Depth"] if name == "depth" else rl.outputs[name]
        if name == "albedo":
            slot.format.file_format = "OPEN_EXR"
            slot.format.color_depth = "16"
            slot.format.exr_codec = "ZIP"
            slot.format.color_mode = "RGB"
        else:
            # 16-bit gray PNG written raw (no view transform): Blender 4.2 writes no
            # one-channel EXR, and a 3-channel one is three times the size.
            slot.format.file_format = "PNG"
            slot.format.color_mode = "BW"
            slot.format.color_depth = "16"
            slot.format.compression = 100
            slot.format.color_management = "OVERRIDE"
            slot.format.view_settings.view_transform = "Raw"
        if name == "depth":
            # Millimetres / 65535 (1 mm steps up to 65.535 m). The sky has Z = 1e10; it
            # becomes 0 (no surface), which readers take as invalid.
            near = nt.nodes.new("CompositorNodeMath")
            near.operation = "LESS_THAN"
            near.inputs[1].default_value = 65.0
            nt.links.new(src, near.inputs[0])
            mul = nt.nodes.new("CompositorNodeMath")
            mul.operation = "MULTIPLY"
            nt.links.new(src, mul.inputs[0])
            nt.links.new(near.outputs[0], mul.inputs[1])
            scale = nt.nodes.new("CompositorNodeMath")
            scale.operation = "MULTIPLY"
            scale.inputs[1].default_value = 1000.0 / 65535.0
            nt.links.new(mul.outputs[0], scale.inputs[0])
            src = scale.outputs[0]
        nt.links.new(src, fo.inputs[name])


def recompress_png(path):
    """Re-deflates a PNG's image data at zlib level 9, pixels unchanged (Blender writes the
    render at its default, weaker compression): ~15 % smaller scenes in the repository."""
    with open(path, "rb") as f:
        data = f.read()
    sig, pos, chunks, idat = data[:8], 8, [], b""
    while pos < len(data):
        n = struct.unpack(">I", data[pos : pos + 4])[0]
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + n]
        pos += 12 + n
        if kind == b"IDAT":
            idat += body
            if not any(k == b"IDAT" for k, _ in chunks):
                chunks.append((b"IDAT", None))
        else:
            chunks.append((kind, body))
    out = [sig]
    for kind, body in chunks:
        if kind == b"IDAT":
            body = zlib.compress(zlib.decompress(idat), 9)
        crc = zlib.crc32(kind + body) & 0xFFFFFFFF
        out.append(struct.pack(">I", len(body)) + kind + body + struct.pack(">I", crc))
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(b"".join(out))
    os.replace(tmp, path)


def opencv_camera(cam_obj, width, height):
    """K and the OpenCV camera-from-world [R | t] (x right, y down, z forward) of a Blender
    camera (x right, y up, looking down -z). Pixel (0, 0) is the centre of the top-left pixel,
    so the principal point of an unshifted sensor is ((W - 1) / 2, (H - 1) / 2)."""
    cam = cam_obj.data
    fx = cam.lens / cam.sensor_width * width
    K = [[fx, 0.0, (width - 1) / 2.0], [0.0, fx, (height - 1) / 2.0], [0.0, 0.0, 1.0]]
    m = cam_obj.matrix_world
    r_wc = m.to_3x3().normalized()  # world-from-camera (Blender axes)
    flip = Matrix(((1, 0, 0), (0, -1, 0), (0, 0, -1)))
    r = flip @ r_wc.transposed()
    t = -(r @ m.translation)
    ext = [[r[i][0], r[i][1], r[i][2], t[i]] for i in range(3)]
    return K, ext


def render_scene(name, out_root, views, width, height, samples):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    if sc.world is None:
        sc.world = bpy.data.worlds.new("World")
    sc.world.use_nodes = True
    sc.world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.05, 0.05, 0.05, 1)
    rng = random.Random(f"{SEED}-{name}")
    path = SCENES[name](rng, views)
    out = os.path.join(out_root, name)
    tmp = os.path.join(out, ".tmp")
    for sub in ("images", "gt", "depth", ".tmp"):
        shutil.rmtree(os.path.join(out, sub), ignore_errors=True)
        os.makedirs(os.path.join(out, sub))
    setup_render(width, height, samples, tmp)
    cam_data = bpy.data.cameras.new("cam")
    cam_data.lens = LENS_MM.get(name, 24.0)
    cam_data.sensor_width = 36.0
    cam_data.sensor_fit = "HORIZONTAL"
    cam_obj = bpy.data.objects.new("cam", cam_data)
    sc.collection.objects.link(cam_obj)
    sc.camera = cam_obj
    names = [f"v{n:06x}" for n in rng.sample(range(16**6), views)]
    cameras = {}
    t0 = time.time()
    for i, ((eye, aim), view) in enumerate(zip(path, names)):
        cam_obj.location = eye
        q = (aim - eye).to_track_quat("-Z", "Y")
        roll = Matrix.Rotation(rng.gauss(0, 0.04), 4, "Z")
        cam_obj.rotation_euler = (q.to_matrix().to_4x4() @ roll).to_euler()
        bpy.context.view_layer.update()
        sc.render.filepath = os.path.join(out, "images", f"{view}.png")
        sc.frame_set(1)
        bpy.ops.render.render(write_still=True)
        recompress_png(sc.render.filepath)
        os.makedirs(os.path.join(out, "gt", view))
        for m, ext in (("albedo", "exr"), ("roughness", "png"), ("metallic", "png")):
            os.replace(os.path.join(tmp, f"{m}0001.{ext}"), os.path.join(out, "gt", view, f"{m}.{ext}"))
        os.replace(os.path.join(tmp, "depth0001.png"), os.path.join(out, "depth", f"{view}.png"))
        K, ext = opencv_camera(cam_obj, width, height)
        cameras[view] = {"width": width, "height": height, "K": K, "extrinsic": ext}
        print(f"{name}: view {i + 1}/{views} ({view}) {time.time() - t0:.0f} s", flush=True)
    shutil.rmtree(tmp)
    with open(os.path.join(out, "cameras.json"), "w") as f:
        json.dump(dict(sorted(cameras.items())), f, indent=1)
    meta = {
        "scene": name,
        "description": SCENES[name].__doc__.split("\n\n")[0].replace("\n    ", " "),
        "renderer": f"Blender {bpy.app.version_string} Cycles, CPU",
        "width": width,
        "height": height,
        "views": views,
        "samples": samples,
        "adaptive_sampling": False,
        "denoiser": "OpenImageDenoise (Combined pass only; the maps are not denoised)",
        "seed": SEED,
        "pixel_filter_width_px": 0.01,
        "max_bounces": 4,
        "view_transform": "Standard",
        "depth": "z-depth along the optical axis (Cycles Z pass), 16-bit PNG; 0 = sky",
        "depth_unit_m": 0.001,
        "maps": "albedo: half-float EXR (ZIP), linear; roughness, metallic: 16-bit PNG, linear; "
        "all three are the Principled BSDF inputs, through AOVs",
        "capture_order": names,
        "render_seconds": round(time.time() - t0, 1),
    }
    with open(os.path.join(out, "scene.json"), "w") as f:
        json.dump(meta, f, indent=1)


def main():
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True)
    p.add_argument("--scenes", default=",".join(BENCHMARK), help=f"of {', '.join(SCENES)}")
    p.add_argument("--views", type=int, default=32)
    p.add_argument("--width", type=int, default=384)
    p.add_argument("--height", type=int, default=288)
    p.add_argument("--samples", type=int, default=32)
    a = p.parse_args(argv)
    for name in a.scenes.split(","):
        render_scene(name, os.path.abspath(a.out), a.views, a.width, a.height, a.samples)


if __name__ == "__main__":
    main()

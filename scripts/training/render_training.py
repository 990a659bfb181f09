"""Renders the procedural training set of geoid's small pixel-space intrinsic model with
Blender's Cycles (CPU): random rooms, tabletops and yards, random primitives and meshes,
random procedural materials, random lights and environment maps, each view with its true
base colour, roughness and metallicity.

Developer tooling, not part of the product. The data is not committed; this command makes it
again (same seed, same scenes). The benchmark scenes of `data/scenes/` are never drawn: they
are hand-built by `scripts/scenes/render_scenes.py`, and the courtyard HDRI they light with
is left out here.

Install: the bpy venv of `scripts/scenes/render_scenes.py` (bpy 4.2.0, Python 3.11).

Run (from the repository root; `--shard i/n` splits the scenes between processes, each using
`--threads` render threads, so two single-thread processes keep a 2-core machine busy while
one writes its files):

    ~/.cache/geoid/bpy-venv/bin/python scripts/training/render_training.py \
        --out ~/.cache/geoid/training --scenes 640 --views 8 --shard 0/2 --threads 1 &
    ~/.cache/geoid/bpy-venv/bin/python scripts/training/render_training.py \
        --out ~/.cache/geoid/training --scenes 640 --views 8 --shard 1/2 --threads 1

A scene whose folder already holds `done.json` is skipped, so an interrupted run resumes.

Per scene `s<index>/`: `<k>.png` the render (sRGB 8-bit, 96 x 96 by default), `<k>_albedo.exr`
(linear half RGB), `<k>_roughness.png`, `<k>_metallic.png` (16-bit linear),
`<k>_depth.png` (16-bit millimetres, 0 where the sky is seen), and `done.json`
(the scene's kind, the exposure of each view, seconds).
"""

import argparse
import colorsys
import json
import math
import os
import random
import shutil
import sys
import time

import bpy
from mathutils import Matrix, Vector

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scenes"))
import render_scenes as rs  # noqa: E402

SEED = 20261212
PATTERNS = ("plain", "plain", "checker", "noise", "wave", "brick", "voronoi")
HDRIS = ("city", "forest", "interior", "night", "studio", "sunrise", "sunset")


def random_colour(rng):
    """A base colour spread like real materials: mostly mid saturation and value, sometimes
    near-white, near-black or a vivid hue."""
    h = rng.random()
    s = rng.choice((rng.uniform(0.0, 0.15), rng.uniform(0.2, 0.7), rng.uniform(0.7, 1.0)))
    v = rng.choice((rng.uniform(0.03, 0.2), rng.uniform(0.2, 0.8), rng.uniform(0.8, 0.95)))
    return colorsys.hsv_to_rgb(h, s, v)


def random_material(rng, name, metal_share=0.25):
    kind = rng.choice(PATTERNS)
    c1 = random_colour(rng)
    c2 = random_colour(rng)
    scale = math.exp(rng.uniform(math.log(0.8), math.log(25.0)))
    roughness = rng.uniform(0.03, 1.0)
    r = rng.random()
    metallic = 1.0 if r < metal_share else (rng.uniform(0.2, 0.8) if r < metal_share + 0.05 else 0.0)
    rough_noise = rng.uniform(0.05, 0.25) if rng.random() < 0.25 else 0.0
    rough_noise = min(rough_noise, roughness, 1.0 - roughness)
    return rs.material(name, rs.colour(kind, c1, c2, scale), roughness, metallic, rough_noise, scale)


def random_object(rng, i, centre, size, mat):
    """One primitive or mesh of about `size` metres standing on z = 0 at `centre`."""
    x, y = centre
    kind = rng.choice(("box", "sphere", "cylinder", "torus", "monkey", "rock", "cone"))
    if kind == "box":
        dims = [size * rng.uniform(0.4, 1.2) for _ in range(3)]
        return rs.box(f"o{i}", (x, y, dims[2] / 2), dims, mat, rot_z=rng.uniform(0, math.pi))
    if kind == "sphere":
        r = size * rng.uniform(0.3, 0.6)
        return rs.sphere(f"o{i}", (x, y, r), r, mat)
    if kind == "cylinder":
        r, h = size * rng.uniform(0.2, 0.5), size * rng.uniform(0.5, 1.5)
        return rs.cylinder(f"o{i}", (x, y, h / 2), r, h, mat)
    if kind == "torus":
        major = size * rng.uniform(0.3, 0.5)
        minor = major * rng.uniform(0.2, 0.45)
        upright = rng.random() < 0.5
        z = major + minor if upright else minor
        return rs.torus(f"o{i}", (x, y, z), major, minor, mat, rot=(math.pi / 2 if upright else 0, 0, rng.uniform(0, math.pi)))
    if kind == "monkey":
        s = size * rng.uniform(0.6, 1.0)
        return rs.monkey(f"o{i}", (x, y, s * 0.45), s, mat, rot_z=rng.uniform(-math.pi, math.pi))
    if kind == "rock":
        s = size * rng.uniform(0.3, 0.6)
        return rs.rock(f"o{i}", (x, y, s * 0.7), (s, s * rng.uniform(0.7, 1.3), s * rng.uniform(0.6, 1.0)), mat, seed=rng.randrange(1 << 30))
    h = size * rng.uniform(0.6, 1.4)
    bpy.ops.mesh.primitive_cone_add(radius1=size * rng.uniform(0.25, 0.5), depth=h, location=(x, y, h / 2), vertices=32)
    o = bpy.context.active_object
    o.name = f"o{i}"
    o.data.materials.append(mat)
    return o


def world_hdri(rng, strength):
    nt = bpy.context.scene.world.node_tree
    env = nt.nodes.new("ShaderNodeTexEnvironment")
    folder = bpy.utils.system_resource("DATAFILES", path="studiolights/world")
    env.image = bpy.data.images.load(os.path.join(folder, rng.choice(HDRIS) + ".exr"))
    mp = nt.nodes.new("ShaderNodeMapping")
    mp.inputs["Rotation"].default_value = (0, 0, rng.uniform(0, 2 * math.pi))
    tc = nt.nodes.new("ShaderNodeTexCoord")
    nt.links.new(tc.outputs["Generated"], mp.inputs["Vector"])
    nt.links.new(mp.outputs["Vector"], env.inputs["Vector"])
    bg = nt.nodes["Background"]
    bg.inputs["Strength"].default_value = strength
    nt.links.new(env.outputs["Color"], bg.inputs["Color"])


def light_colour(rng):
    """Warm to cold white, sometimes tinted."""
    if rng.random() < 0.2:
        return colorsys.hsv_to_rgb(rng.random(), rng.uniform(0.2, 0.5), 1.0)
    t = rng.uniform(-1, 1)
    return (1.0, 1.0 - 0.12 * max(t, 0) + 0.02 * min(t, 0), 1.0 - 0.3 * max(t, 0) + 0.1 * min(t, 0))


def scene(rng, views):
    """Builds one random scene; returns its kind and `views` (eye, aim, lens) triples."""
    kind = rng.choice(("room", "tabletop", "yard"))
    s = {"room": 1.0, "tabletop": 0.2, "yard": 1.5}[kind]
    floor = random_material(rng, "floor", metal_share=0.05)
    rs.box("floor", (0, 0, -0.05 * s), (40 * s, 40 * s, 0.1 * s), floor)
    if kind == "room":
        w, d, h = rng.uniform(3, 7), rng.uniform(3, 6), rng.uniform(2.4, 3.2)
        wall_mats = [random_material(rng, f"wall{i}", metal_share=0.03) for i in range(rng.choice((1, 2, 4)))]
        walls = (((0, d / 2, h / 2), (w, 0.1, h)), ((0, -d / 2, h / 2), (w, 0.1, h)), ((w / 2, 0, h / 2), (0.1, d, h)), ((-w / 2, 0, h / 2), (0.1, d, h)))
        for i, (c, size) in enumerate(walls):
            rs.box(f"wall{i}", c, size, wall_mats[i % len(wall_mats)])
        rs.box("ceiling", (0, 0, h + 0.05), (w, d, 0.1), random_material(rng, "ceiling", metal_share=0.0))
        bpy.context.scene.world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.02, 0.02, 0.02, 1)
        rs.light("AREA", (rng.uniform(-w / 4, w / 4), rng.uniform(-d / 4, d / 4), h - 0.05), rng.uniform(20, 100), size=rng.uniform(0.5, 2.0), target=(0, 0, 0), colour_=light_colour(rng))
        for _ in range(rng.randrange(0, 3)):
            kind_l = rng.choice(("POINT", "SPOT"))
            loc = (rng.uniform(-w / 2.5, w / 2.5), rng.uniform(-d / 2.5, d / 2.5), rng.uniform(1.0, h - 0.2))
            rs.light(kind_l, loc, rng.uniform(8, 50), size=rng.uniform(0.02, 0.3), target=(0, 0, 0.5), colour_=light_colour(rng))
        extent = min(w, d) / 2 - 0.4
    else:
        world_hdri(rng, rng.uniform(0.3, 1.0))
        if kind == "tabletop":
            rs.box("backdrop", (0, rng.uniform(1.0, 2.0) * s * 5, 3 * s), (40 * s, 0.1, 10 * s), random_material(rng, "backdrop", metal_share=0.0))
            for _ in range(rng.randrange(1, 3)):
                a = rng.uniform(0, 2 * math.pi)
                loc = (2 * math.cos(a), 2 * math.sin(a), rng.uniform(1.0, 2.5))
                rs.light("AREA", loc, rng.uniform(5, 40), size=rng.uniform(0.2, 2.0), target=(0, 0, 0), colour_=light_colour(rng))
        elif rng.random() < 0.8:
            rs.light("SUN", (0, 0, 10), rng.uniform(0.3, 1.5), size=rng.uniform(0.01, 0.2), target=(rng.uniform(-1, 1), rng.uniform(-1, 1), -rng.uniform(0.3, 1.0)), colour_=light_colour(rng))
        extent = 2 * s
    # Objects scattered on the floor (and, in rooms, some on a table).
    n = rng.randrange(3, 10)
    mats = [random_material(rng, f"m{i}") for i in range(max(2, n // 2 + rng.randrange(0, 3)))]
    placed = []
    for i in range(n):
        size = s * math.exp(rng.uniform(math.log(0.15), math.log(0.8)))
        for _ in range(20):
            c = (rng.uniform(-extent, extent) * 0.6, rng.uniform(-extent, extent) * 0.6)
            if all(math.dist(c, p) > 0.6 * (size + q) for p, q in placed):
                break
        placed.append((c, size))
        random_object(rng, i, c, size, rng.choice(mats))
    # Cameras: each aimed at one object from a distance that makes it fill part of the frame,
    # from above the floor, kept inside the room.
    path = []
    for _ in range(views):
        (tx, ty), size = rng.choice(placed)
        lens = rng.uniform(20.0, 50.0)
        dist = size * rng.uniform(2.0, 6.0) * lens / 30.0
        a, el = rng.uniform(0, 2 * math.pi), math.radians(rng.uniform(8, 55))
        eye = Vector((tx + dist * math.cos(a) * math.cos(el), ty + dist * math.sin(a) * math.cos(el), max(0.1 * s, dist * math.sin(el))))
        if kind == "room":
            eye.x = max(-w / 2 + 0.2, min(w / 2 - 0.2, eye.x))
            eye.y = max(-d / 2 + 0.2, min(d / 2 - 0.2, eye.y))
            eye.z = min(h - 0.2, eye.z)
        aim = Vector((tx, ty, size * 0.4)) + Vector([rng.gauss(0, 0.3 * size) for _ in range(3)])
        path.append((eye, aim, lens))
    return kind, path


def luminance(path):
    img = bpy.data.images.load(path)
    px = img.pixels[:]
    bpy.data.images.remove(img)
    # The loaded PNG is linearised by Blender; the mean luminance of the linear pixels.
    n = len(px) // 4
    return sum(0.2126 * px[4 * i] + 0.7152 * px[4 * i + 1] + 0.0722 * px[4 * i + 2] for i in range(0, n)) / n


def render_one(index, out_root, views, size, samples, threads):
    out = os.path.join(out_root, f"s{index:05d}")
    if os.path.exists(os.path.join(out, "done.json")):
        return 0
    rng = random.Random(f"{SEED}-{index}")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.world = bpy.data.worlds.new("World")
    sc.world.use_nodes = True
    shutil.rmtree(out, ignore_errors=True)
    tmp = os.path.join(out, ".tmp")
    os.makedirs(tmp)
    kind, path = scene(rng, views)
    rs.setup_render(size, size, samples, tmp)
    sc.cycles.seed = index
    sc.render.use_persistent_data = True
    if threads > 0:
        sc.render.threads_mode = "FIXED"
        sc.render.threads = threads
    cam_data = bpy.data.cameras.new("cam")
    cam_data.sensor_width = 36.0
    cam_obj = bpy.data.objects.new("cam", cam_data)
    sc.collection.objects.link(cam_obj)
    sc.camera = cam_obj
    t0 = time.time()
    exposures = []
    for k, (eye, aim, lens) in enumerate(path):
        cam_data.lens = lens
        cam_obj.location = eye
        q = (aim - eye).to_track_quat("-Z", "Y")
        roll = Matrix.Rotation(rng.gauss(0, 0.05), 4, "Z")
        cam_obj.rotation_euler = (q.to_matrix().to_4x4() @ roll).to_euler()
        png = os.path.join(out, f"{k}.png")
        sc.render.filepath = png
        sc.view_settings.exposure = 0.0
        for attempt in range(2):
            bpy.context.view_layer.update()
            bpy.ops.render.render(write_still=True)
            lum = luminance(png)
            if attempt == 1 or 0.04 < lum < 0.45:
                break
            # One re-render at the exposure that brings the mean to ~0.15 linear (~0.42 sRGB).
            sc.view_settings.exposure = max(-4.0, min(6.0, math.log2(0.15 / max(lum, 1e-4))))
        exposures.append(round(sc.view_settings.exposure, 3))
        for m, ext in (("albedo", "exr"), ("roughness", "png"), ("metallic", "png")):
            os.replace(os.path.join(tmp, f"{m}0001.{ext}"), os.path.join(out, f"{k}_{m}.{ext}"))
        # Depth 0 marks the sky: no surface, no truth (a training mask).
        os.replace(os.path.join(tmp, "depth0001.png"), os.path.join(out, f"{k}_depth.png"))
    shutil.rmtree(tmp)
    seconds = round(time.time() - t0, 1)
    with open(os.path.join(out, "done.json.tmp"), "w") as f:
        json.dump({"kind": kind, "views": views, "exposure": exposures, "seconds": seconds}, f)
    os.replace(os.path.join(out, "done.json.tmp"), os.path.join(out, "done.json"))
    return seconds


def main():
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True)
    p.add_argument("--scenes", type=int, default=640)
    p.add_argument("--views", type=int, default=8)
    p.add_argument("--size", type=int, default=96)
    p.add_argument("--samples", type=int, default=16)
    p.add_argument("--shard", default="0/1")
    p.add_argument("--threads", type=int, default=0, help="render threads (0: all cores)")
    a = p.parse_args(argv)
    shard, shards = (int(x) for x in a.shard.split("/"))
    t0 = time.time()
    mine = [i for i in range(a.scenes) if i % shards == shard]
    for j, i in enumerate(mine):
        s = render_one(i, os.path.abspath(a.out), a.views, a.size, a.samples, a.threads)
        print(f"scene {i} ({j + 1}/{len(mine)}): {s} s, {time.time() - t0:.0f} s in all", flush=True)


if __name__ == "__main__":
    main()

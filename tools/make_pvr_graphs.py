#!/usr/bin/env python3
"""Writes graphs/pvr/<category>/<scene>.json: PVR's regression scenes as pvr-graph graphs.

The scene definitions follow pvr-reference-behaviour.md §3 (the standard camera, the
three-point light rig, the standard raymarcher) and each scene's render.py parameters.
Geometry paths point into ../shared/reference. Run from the repository root:
    python3 tools/make_pvr_graphs.py
"""
import json
import math
import os

REF = "../../../../shared/reference"


def std_camera(m):
    res = [int(2048 * m), int(1556 * m)]
    fov = math.degrees(2 * math.atan((res[1] * 24 / res[0]) / 2 / 45))
    return {"type": "PerspectiveCamera", "params": {"position": [0, 0, 10], "fov": fov, "clip": [0.1, 1.0], "resolution": res}}


RAYMARCHER = {"type": "UniformRaymarcher", "params": {"use_volume_step_length": True, "volume_step_length_multiplier": 1.0,
                                                       "do_early_termination": True, "early_termination_threshold": 0.01}}

LIGHTS = {"key": ([-10, 10, 10], [-35, -45, 0], 0.5), "fill": ([10, 5, 10], [-19, 45, 0], 0.06),
          "rim": ([10, 10, -10], [-35, 135, 0], 0.125), "behind": ([0, 0, -20], [0, 180, 0], 1.0)}


def lights(nodes, names, m, occluder="OtfTransmittanceMapOccluder", samples=32):
    """PVR lights.standard*: spot lights with a 20° camera and no cone, shadowed."""
    out = []
    for n in names:
        pos, rot, inten = LIGHTS[n]
        r = int(1024 * m)
        nodes[n] = {"type": "SpotLight", "params": {"position": pos, "rotation": rot, "fov": 20.0, "resolution": [r, r], "intensity": inten}}
        if occluder == "TransmittanceMapOccluder":
            nodes[n + "_map"] = {"type": "TransmittanceMap", "inputs": {"light": n, "volume": "volume", "raymarcher": "raymarcher"}, "params": {"samples": samples}}
            nodes[n + "_shadow"] = {"type": "TransmittanceMapOccluder", "inputs": {"light": n, "map": n + "_map"}}
        else:
            nodes[n + "_shadow"] = {"type": occluder, "inputs": {"light": n, "volume": "volume", "raymarcher": "raymarcher"}, "params": {"samples": samples}}
        out.append(n + "_shadow")
    return out


def scene(prims, buffer, name, m=0.25, light_names=("key", "fill", "rim"), phase=None, eso=True, occluder="OtfTransmittanceMapOccluder", extra=None):
    nodes = dict(prims)
    nodes["camera"] = std_camera(m)
    nodes["density"] = {"type": "Modeler", "inputs": {"primitives": ["prim"]}, "params": buffer}
    if buffer.get("mapping") == "frustum":
        nodes["density"]["inputs"]["camera"] = "camera"
    vol = {"type": "VoxelVolume", "inputs": {"buffer": "density"}, "params": {"attributes": {"scattering": [1, 1, 1]}, "empty_space_optimization": eso}}
    if phase:
        vol["params"]["phase"] = phase
    nodes["volume"] = vol
    nodes["raymarcher"] = RAYMARCHER
    shadows = lights(nodes, light_names, 0.25, occluder)
    nodes["render"] = {"type": "Render", "inputs": {"camera": "camera", "volume": "volume", "lights": shadows, "raymarcher": "raymarcher"}}
    nodes["exr"] = {"type": "WriteImage", "inputs": {"image": "render"}, "params": {"path": f"out/{name}.exr"}}
    nodes["png"] = {"type": "WriteImage", "inputs": {"image": "render"}, "params": {"path": f"out/{name}.png"}}
    if extra:
        nodes.update(extra)
    return {"format": "pvr-graph/1", "globals": {"fps": 24, "shutter": 0.5}, "nodes": nodes}


def fr(x=512, y=389, z=50, block=16):
    return {"mapping": "frustum", "structure": "sparse", "block_size": block, "resolution": [x, y, z]}


def read(path):
    return {"type": "ReadGeometry", "params": {"path": f"{REF}/{path}"}}


ORIGIN = {"type": "Particles", "params": {"points": {"P": [[0, 0, 0]]}}}
PYRO = {"radius": 1.0, "density": 5.0, "scale": 1.5, "octaves": 8.0, "octave_gain": 0.5, "lacunarity": 1.92, "amplitude": 1.0,
        "pyroclastic": True, "pyroclastic_2d": True, "absolute_noise": True}
PYRO_ORIENTED = dict(PYRO, orientation=[0.0, math.radians(5), math.radians(5)])
SURFACE = {"num_points": 80000, "density": 2000.0, "thickness": 0.1, "instance_radius": 0.002, "density_noise": True,
           "density_noise_scale": [0.2, 0.2, 0.4], "density_noise_fade": [0.5, 0.5, 0.5], "density_noise_octave_gain": 0.75,
           "displacement_noise": False}


def curve(pyro):
    n = 100
    fr_ = [i / (n - 1) for i in range(n)]
    pts = {"P": [[-1.5 + 3 * f, 0.5 * math.sin(2 * math.pi * f), 0.0] for f in fr_]}
    if pyro:
        pts["T"] = [[1, 0, 0]] * n
        pts["N"] = [[0, 1, 0]] * n
        pts["u"] = fr_
    else:
        pts["radius"] = [0.05 + (1 + math.cos(4 * math.pi * f)) * 0.1 for f in fr_]
        pts["amplitude"] = {"type": "float", "values": fr_}
    return {"type": "Polygons", "params": {"points": pts, "polygons": [list(range(n))]}}


SCENES = {
    "rasterization/point": ({"geo": read("rasterization/point/point.bgeo"),
                             "prim": {"type": "Point", "inputs": {"geometry": "geo"}, "params": {"density": 50.0, "antialiased": True}}}, fr()),
    "rasterization/pyroclastic_point": ({"geo": read("rasterization/pyroclastic_point/point.bgeo"),
                                         "prim": {"type": "PyroclasticPoint", "inputs": {"geometry": "geo"}, "params": dict(PYRO, density=50.0)}}, fr()),
    "rasterization/pyroclastic_point_single": ({"geo": ORIGIN, "prim": {"type": "PyroclasticPoint", "inputs": {"geometry": "geo"}, "params": PYRO_ORIENTED}}, fr()),
    "rasterization/line": ({"geo": read("rasterization/line/line.bgeo"),
                            "prim": {"type": "Line", "inputs": {"geometry": "geo"}, "params": {"density": 1.0}}}, fr()),
    "rasterization/pyroclastic_line": ({"geo": read("rasterization/pyroclastic_line/line.bgeo"),
                                        "prim": {"type": "PyroclasticLine", "inputs": {"geometry": "geo"}, "params": {"density": 20.0, "scale": [0.75, 0.75, 0.1]}}}, fr()),
    "rasterization/curved_line": ({"geo": curve(False), "prim": {"type": "Line", "inputs": {"geometry": "geo"}, "params": {"density": [4, 8, 16]}}}, fr()),
    "rasterization/curved_pyroclastic_line": ({"geo": curve(True), "prim": {"type": "PyroclasticLine", "inputs": {"geometry": "geo"}, "params": {
        "density": [4, 8, 16], "radius": 0.23, "amplitude": 0.5, "gamma": 1.0, "scale": [0.75, 0.75, 0.1], "octaves": 8.0,
        "octave_gain": 0.5, "lacunarity": 1.92, "absolute_noise": True, "pyroclastic": True}}}, fr()),
    "instancing/sphere": ({"geo": read("instancing/sphere/sphere.bgeo"),
                           "prim": {"type": "SphereInstancer", "inputs": {"geometry": "geo"}, "params": {
                               "num_points": 125000, "instance_radius": 0.002, "density": 800.0, "fill": True, "density_noise_octave_gain": 0.75,
                               "density_noise": True, "displacement_noise": True,
                               "density_noise_scale": 0.75, "displacement_noise_scale": 1.5, "displacement_noise_amplitude": 0.1}}}, fr()),
    "instancing/line": ({"geo": read("instancing/line/line.bgeo"),
                         "prim": {"type": "LineInstancer", "inputs": {"geometry": "geo"}, "params": {
                             "num_points": 100000, "density": 20.0, "radius": 0.1, "N": [0, 1, 0], "T": [1, 0, 0], "instance_radius": 0.002,
                             "fill": True, "density_noise_octave_gain": 0.75, "density_noise": True, "displacement_noise": True,
                             "density_noise_scale": [0.5, 0.5, 0.1], "displacement_noise_scale": [0.5, 0.5, 0.1], "displacement_noise_amplitude": 0.6}}}, fr()),
    "instancing/surface": ({"geo": read("instancing/surface/surface.bgeo"),
                            "prim": {"type": "SurfaceInstancer", "inputs": {"geometry": "geo"}, "params": dict(
                                SURFACE, num_points=800000, density=200.0, N=[0, 1, 0], displacement_noise_scale=[0.3, 0.3, 0.3],
                                displacement_noise_amplitude=0.6)}}, fr()),
}

SPECIAL = {
    "rendering/phase_isotropic": dict(phase={"type": "Isotropic"}),
    "rendering/phase_hg": dict(phase={"type": "HenyeyGreenstein", "g": 0.8}),
    "rendering/phase_dhg": dict(phase={"type": "DoubleHenyeyGreenstein", "g1": 0.8, "g2": 0.0, "blend": 0.5}),
}


def main():
    out = {}
    for name, (prims, buf) in SCENES.items():
        out[name] = scene(prims, buf, name.split("/")[1])
    for name, kw in SPECIAL.items():
        out[name] = scene({"geo": ORIGIN, "prim": {"type": "PyroclasticPoint", "inputs": {"geometry": "geo"}, "params": PYRO_ORIENTED}}, fr(), name.split("/")[1], **kw)
    surf = {"geo": read("instancing/surface/surface.bgeo"), "prim": {"type": "SurfaceInstancer", "inputs": {"geometry": "geo"}, "params": SURFACE}}
    out["rendering/sparse_eso"] = scene(surf, {"mapping": "uniform", "structure": "sparse", "block_size": 8, "resolution": 256}, "sparse_eso")
    out["rendering/sparse_frustum_eso"] = scene(surf, fr(block=8), "sparse_frustum_eso")
    out["volumes/uniform_buffer"] = scene(surf, {"mapping": "uniform", "structure": "sparse", "block_size": 16, "resolution": [256, 256, 256]}, "uniform_buffer", eso=False)
    pyro = {"geo": ORIGIN, "prim": {"type": "PyroclasticPoint", "inputs": {"geometry": "geo"}, "params": PYRO}}
    out["precomp_occl/otf_tmap"] = scene(pyro, fr(), "otf_tmap")
    out["precomp_occl/tmap"] = scene(pyro, fr(), "tmap", occluder="TransmittanceMapOccluder")
    # rendering/trivial is PVR's default scene; graphs/smoke.json is the same graph.
    trivial = json.load(open("graphs/smoke.json"))
    trivial["nodes"]["exr"]["params"]["path"] = "out/trivial.exr"
    trivial["nodes"]["png"]["params"]["path"] = "out/trivial.png"
    out["rendering/trivial"] = trivial
    for name, g in out.items():
        path = os.path.join("graphs/pvr", name + ".json")
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "w") as f:
            json.dump(g, f, indent=1)
            f.write("\n")
        print(path)


if __name__ == "__main__":
    main()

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


def lights(nodes, names, m, occluder="OtfTransmittanceMapOccluder", samples=32, pixel_samples=1):
    """PVR lights.standard*: spot lights with a 20° camera and no cone, shadowed."""
    out = []
    for n in names:
        pos, rot, inten = LIGHTS[n]
        r = int(1024 * m)
        nodes[n] = {"type": "SpotLight", "params": {"position": pos, "rotation": rot, "fov": 20.0, "resolution": [r, r], "intensity": inten}}
        if occluder == "VoxelOccluder":
            nodes[n + "_occlusion"] = {"type": "VoxelOcclusion", "inputs": {"light": n, "volume": "volume", "raymarcher": "raymarcher"}, "params": {"resolution": int(256 * m)}}
            nodes[n + "_shadow"] = {"type": "VoxelOccluder", "inputs": {"light": n, "occlusion": n + "_occlusion"}}
        elif occluder == "OtfVoxelOccluder":
            nodes[n + "_shadow"] = {"type": occluder, "inputs": {"light": n, "volume": "volume", "raymarcher": "raymarcher"}, "params": {"resolution": int(256 * m)}}
        elif occluder == "TransmittanceMapOccluder":
            nodes[n + "_map"] = {"type": "TransmittanceMap", "inputs": {"light": n, "volume": "volume", "raymarcher": "raymarcher"}, "params": {"samples": samples, "pixel_samples": pixel_samples}}
            nodes[n + "_shadow"] = {"type": "TransmittanceMapOccluder", "inputs": {"light": n, "map": n + "_map"}}
        else:
            nodes[n + "_shadow"] = {"type": occluder, "inputs": {"light": n, "volume": "volume", "raymarcher": "raymarcher"}, "params": {"samples": samples, "pixel_samples": pixel_samples}}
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


MULTIPLE = [  # volumes/multiple_constant_volumes (random.seed(1)), reference/README.md
    ([-0.0091298258161180978, -0.10101787042252375, 0.30318594544552591], [152.53807264870187, 137.47943141579051, 45.912424633095902], 0.2209278197011611, [8.9436167556775654, 5.4692979338711742, 5.1417373826100317]),
    ([-0.10922561189039715, 0.44308006468156513, -0.5424755574590947], [77.898072222909605, 137.21041484242957, 0.37908960319992469], 0.85218859352788268, [9.7263534777696119, 9.5071372880574181, 5.1529499151677687]),
    ([-0.56680120573877324, -0.15576684883456537, -0.94191842485026411], [97.45424510282939, 169.0468493001319, 68.616762783878244], 0.12290127489411473, [6.108458331365175, 7.1894379682528609, 7.479061206909253]),
    ([-0.42043677081902886, -0.95702058946818225, 0.67515595132514572], [41.555977477377169, 39.380586720783953, 82.728623832792039], 0.30977600523181537, [7.782271613262167, 8.2114718146622288, 5.9295313294735887]),
    ([0.44296881516653674, 0.42238353939055928, 0.87288117359891926], [154.79037518315218, 21.760192765045154, 59.88513336482324], 0.99328907095845864, [7.1105349998070766, 9.150178466371635, 8.3515278320703565]),
    ([0.010567641159200836, 0.17800451596510336, -0.93094833969731683], [105.7645091058407, 158.84622014973439, 152.31553531709631], 0.37303165983962583, [6.2136998677153388, 8.9870212377715148, 7.0715699965038716]),
    ([-0.25059395899671943, -0.12207673991087375, 0.016852976499963646], [98.783777049867538, 126.54733717181367, 121.4074494904189], 0.25570666142114584, [8.8922130750007291, 7.6046920880657254, 6.9662754748211313]),
    ([0.96637543461934783, 0.18636746076011512, -0.21280062724417204], [5.3234935140432711, 7.8277122641749379, 126.60877594869048], 0.54072416841603244, [5.8517459842784074, 7.5111927921674155, 9.9103831876926698]),
    ([0.027543326375274013, 0.90493477653653898, 0.15558961560240614], [97.131140720960175, 154.85216020569894, 41.791703051342623], 0.79347082584772055, [7.2956586595533413, 6.3463973872071051, 7.7399815473312454]),
    ([0.77235916165201646, 0.48100682366639269, 0.61827980174495911], [1.0276433010707264, 141.05794187077018, 147.68746414658673], 0.96140465331420422, [7.5933914176150097, 7.8067893238918948, 7.1304533984407499]),
]

SPHERICAL = [  # rendering/spherical_camera (random.seed(1)), scattering 10
    ([0.63170156550208367, -0.20737529255378326, -0.34209668970463547], [152.53807264870187, 137.47943141579051, 45.912424633095902], 0.22687284882248027),
    ([-0.00036122086853349067, 0.0047236238178291513, 0.71636786961436416], [16.89472561936228, 5.1025457739611362, 150.43771870557654], 0.35774467022710266),
    ([-0.074462190362693734, -0.014606287263714138, 0.94768065967311865], [129.87720582134085, 41.177199828681474, 170.14872519970601], 0.28907743881096032),
    ([-0.44826419086372848, -0.083409742642860329, 0.54562433840355518], [169.0468493001319, 68.616762783878244, 38.98789148351041], 0.30828249455869933),
    ([0.46568589791834936, -0.12074140186499614, 0.37405208540942431], [89.246203448733112, 41.955201046363072, 41.555977477377169], 0.28757751873011445),
    ([-0.252994946319335, 0.012259604030659279, -0.53613121259443242], [150.76403561926313, 100.16177807743802, 115.61298532784021], 0.20429794105318178),
    ([0.43595282192410928, -0.23206639120044698, -0.83279100840647036], [59.88513336482324, 129.86719336498831, 128.01451854515034], 0.22417799196116128),
    ([0.88699879519111324, 0.029443550100558703, -0.25392408637195324], [54.606331967925172, 105.7645091058407, 158.84622014973439], 0.33406111328281418),
    ([0.44959643655027831, 0.1422633342594844, -0.34872737060126935], [43.693195237752178, 143.53276455977451, 74.576519874139365], 0.20690516603026832),
    ([0.83225697167719326, 0.11007131221377238, 0.29316748290761185], [67.446543690295258, 79.013093408021362, 91.516767884996725], 0.33489716610046549),
    ([0.78067631987351993, 0.51728949229402554, 0.32590557723505681], [5.3234935140432711, 7.8277122641749379, 126.60877594869048], 0.29793870409245166),
    ([-0.32714145512609322, 0.39490457920550953, 0.57413788723028336], [90.402940518026952, 176.77379475693616, 138.69416516954411], 0.23406983937113626),
    ([0.082314615174400543, 0.025590735484347746, -0.62875831314548214], [171.4441298882885, 104.00306540421656, 82.643711743920306], 0.30275433263752743),
    ([-0.31465771217203964, 0.80981266529048368, -0.050319011879508838], [141.05794187077018, 147.68746414658673, 159.51232454868148], 0.20114182589007859),
    ([-0.24259382904316323, -0.74649279376844591, -0.01100999795760779], [76.696322343867038, 10.102193553733274, 156.60182793179516], 0.31227157295567581),
    ([0.61221143182075588, 0.52218286277696879, 0.10701271609586842], [64.222193618092021, 62.294025423267875, 96.926183232811979], 0.29698502244554686),
    ([-0.16573403239984841, 0.52939046108340015, -0.74707192777003639], [41.328905629864309, 31.898026608944885, 105.20295674011945], 0.20559499681676849),
    ([-0.024613189373451062, -0.0026290151422480104, 0.54105113299408869], [45.952927215715071, 151.51406980933729, 121.16043457896727], 0.36328747411213819),
    ([-0.29248641015786547, -0.13703618032906881, 0.58952607620879627], [44.920660617616107, 19.707952912984688, 112.46437514744574], 0.35111735505043967),
    ([0.31721471590153488, -0.65173940358350602, 0.060413425217433134], [30.266090320037087, 49.124598627362417, 128.08618689334912], 0.30547607980960256),
]


POINT_LIGHT = [  # lights/point_light (random.seed(2)), scattering (1, 2, 4) * 4
    ([0.11234673693940297, -0.74505594535601649, 1.2603435139762416], [170.60894767068288, 10.179246190825564, 15.276959128605894], 0.78241370875569982),
    ([0.79350946300981162, 0.30476558824845201, -0.36911411210803502], [109.06994982212323, 109.22431205535082, 104.61672308016055], 0.52325458303565775),
    ([0.014974701928784029, 1.1485371959565505, -0.12924545980706914], [179.0675213309537, 170.89118515678385, 97.951868537277747], 0.68920483249498643),
    ([1.4670257107047864, -0.2846451908991478, 0.23934866865989035], [83.680895177516177, 57.323723013661933, 68.402685942128088], 0.4109779428363276),
    ([-1.0317980528779909, -0.62847908098063865, 0.010173698910181574], [4.2944542453407948, 58.525727177008804, 24.605530737563999], 0.49444936284602486),
    ([-0.075022070292212154, -1.2032840698543088, 0.93431403582250216], [160.84287658493793, 143.41678585589511, 132.19230454091598], 0.4727373987292578),
    ([0.30346769394444617, 0.17073760983339487, 1.3593143156305243], [176.57578315298278, 173.14216882168063, 29.0132375947234], 0.54151479113664147),
    ([0.32164037509238491, -1.366360385345315, -0.42008953660144183], [88.202505933034445, 166.46977297702264, 90.151391273517874], 0.61214228644937807),
    ([0.88155022086203871, 1.0578461899509202, -0.074312127306632364], [82.98218967869478, 102.18691267564398, 165.65947905454718], 0.75988023550265038),
    ([-0.71084037825081714, 0.57180353550269858, 0.44382117398118515], [125.92289485264385, 29.892543388942705, 163.42928939269703], 0.52986689750755922),
    ([0.93356233717079373, 0.73678723788811307, 0.57532114480080787], [127.11704514616883, 90.764787056997164, 93.194596106739368], 0.78294468462246325),
    ([-0.27898219429917115, -0.55991400169633154, 0.590577551208602], [92.140498503950852, 168.14778464408016, 112.18771561065702], 0.48312738981517089),
    ([0.12550875252138197, 1.0014435243942079, -0.85434747412567158], [34.452491994741152, 134.06089036992375, 10.576601351758031], 0.76306144838052836),
    ([-0.089677226984158712, -0.92608819336848669, -0.35505902498520925], [19.127876876194481, 94.02527976460739, 153.70974129327698], 0.75019646857929523),
    ([0.11267332129925356, 0.90591903688688058, 0.21337914491561755], [129.05299780289556, 5.7371526228141212, 65.224244034583322], 0.56916705935587841),
    ([-0.18397534628973219, 0.88475985329217055, 0.4387230123319395], [4.5620486688421868, 131.29623133952472, 3.806076550167119], 0.78182486613829916),
    ([-0.10486410203494109, 1.5816884917971534, -0.14742107552909986], [124.46917668244633, 69.401858643460898, 7.7689792435498788], 0.4734955237003905),
    ([-1.0357333597107039, 0.17257235338450785, -0.20465879549842889], [110.74310699847436, 133.64273216264033, 20.360682543253844], 0.53768040221471791),
    ([0.41197943964281025, 0.1283771844859978, 1.4261006179286919], [133.19039946972609, 162.36362850300662, 136.01918766151158], 0.70638797463523129),
    ([-0.31843088484427962, 1.0666161684704067, 0.32014392368567074], [118.9491297582625, 56.935066811086656, 18.36883890894568], 0.49021102813915507),
    ([0.085793631189916383, -0.51142258650772399, -1.4795391301898166], [70.731459018930124, 92.664485417551887, 25.889303515849914], 0.633982279244243),
    ([-0.40060266394038646, 0.7394609814125902, -0.086359998942551905], [3.2459794424867905, 100.4310222910344, 25.302488213040167], 0.56790221826229881),
    ([-1.0311455805632066, 1.1530446868169744, 0.03711063590844229], [114.31362555696003, 91.48665312641586, 177.02389692855499], 0.43834877745327328),
    ([0.26219725014402706, 0.99741305391269386, 1.0052351999543845], [45.140537131408287, 106.42272219863965, 112.34952913586082], 0.57787898204787869),
    ([-0.65836904757690884, -0.72760634516559242, -0.55427942453225398], [94.714189880505231, 0.86846058965310835, 6.3898941073976285], 0.56920676910500867),
]


def point_light(nodes):
    """lights.makePointLight: at the origin, intensity 2, falloff on, Otf TM from a
    256×128 spherical camera with 128 deep samples."""
    nodes["light"] = {"type": "PointLight", "params": {"position": [0, 0, 0], "intensity": 2.0, "falloff": True}}
    nodes["light_shadow"] = {"type": "OtfTransmittanceMapOccluder", "inputs": {"light": "light", "volume": "volume", "raymarcher": "raymarcher"},
                             "params": {"samples": 128, "resolution": [256, 128]}}
    return ["light_shadow"]


def trs(t, r, s):
    return {"translate": t, "rotate_radians": r, "scale": s}


def volume_scene(volumes, name, m=0.25, light_names=("key", "fill", "rim"), light_m=0.25, camera=None, pixel_samples=1, lights_fn=None):
    """A scene of ConstantVolumes (composited when there are several)."""
    nodes = {}
    ids = []
    for i, (transform, attrs) in enumerate(volumes):
        vid = f"cube{i}" if len(volumes) > 1 else "volume"
        nodes[vid] = {"type": "ConstantVolume", "params": {"transform": transform, "attributes": attrs}}
        ids.append(vid)
    if len(volumes) > 1:
        nodes["volume"] = {"type": "CompositeVolume", "inputs": {"volumes": ids}}
    nodes["camera"] = camera or std_camera(m)
    nodes["raymarcher"] = RAYMARCHER
    shadows = lights_fn(nodes) if lights_fn else lights(nodes, light_names, light_m, pixel_samples=pixel_samples)
    nodes["render"] = {"type": "Render", "inputs": {"camera": "camera", "volume": "volume", "lights": shadows, "raymarcher": "raymarcher"},
                       "params": {"pixel_samples": pixel_samples}}
    nodes["exr"] = {"type": "WriteImage", "inputs": {"image": "render"}, "params": {"path": f"out/{name}.exr"}}
    nodes["png"] = {"type": "WriteImage", "inputs": {"image": "render"}, "params": {"path": f"out/{name}.png"}}
    return {"format": "pvr-graph/1", "globals": {"fps": 24, "shutter": 0.5}, "nodes": nodes}


def phase_multiple():
    """Two non-pyroclastic puffs in their own frustum buffers, composited, one isotropic and
    one DoubleHenyeyGreenstein(0.5, 0, 0.2); three-point rig plus the behind light."""
    params = dict(PYRO, radius=0.6, orientation=[0.0, math.radians(5), math.radians(5)], pyroclastic=False, pyroclastic_2d=False)
    nodes = {"camera": std_camera(0.125), "raymarcher": RAYMARCHER}
    phases = [{"type": "Isotropic"}, {"type": "DoubleHenyeyGreenstein", "g1": 0.5, "g2": 0.0, "blend": 0.2}]
    for i, (x, phase) in enumerate(zip([-0.5, 0.5], phases), 1):
        nodes[f"points{i}"] = {"type": "Particles", "params": {"points": {"P": [[x, 0, 0]]}}}
        nodes[f"puff{i}"] = {"type": "PyroclasticPoint", "inputs": {"geometry": f"points{i}"}, "params": params}
        nodes[f"density{i}"] = {"type": "Modeler", "inputs": {"primitives": [f"puff{i}"], "camera": "camera"}, "params": fr(256, 194, 70)}
        nodes[f"volume{i}"] = {"type": "VoxelVolume", "inputs": {"buffer": f"density{i}"}, "params": {"attributes": {"scattering": [1, 1, 1]}, "phase": phase}}
    nodes["volume"] = {"type": "CompositeVolume", "inputs": {"volumes": ["volume1", "volume2"]}}
    shadows = lights(nodes, ("key", "fill", "rim", "behind"), 0.125)
    nodes["render"] = {"type": "Render", "inputs": {"camera": "camera", "volume": "volume", "lights": shadows, "raymarcher": "raymarcher"}}
    nodes["exr"] = {"type": "WriteImage", "inputs": {"image": "render"}, "params": {"path": "out/phase_multiple.exr"}}
    nodes["png"] = {"type": "WriteImage", "inputs": {"image": "render"}, "params": {"path": "out/phase_multiple.png"}}
    return {"format": "pvr-graph/1", "globals": {"fps": 24, "shutter": 0.5}, "nodes": nodes}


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
    out["precomp_occl/voxel"] = scene(pyro, fr(), "voxel", occluder="VoxelOccluder")
    out["precomp_occl/otf_voxel"] = scene(pyro, fr(), "otf_voxel", occluder="OtfVoxelOccluder")
    cube = trs([0, 0, 0], [5, 15, 5], 2)
    out["volumes/constant_volume"] = volume_scene([(cube, {"scattering": 10})], "constant_volume", light_names=("key",))
    out["volumes/multiple_constant_volumes"] = volume_scene([(trs(t, r, s), {"scattering": c}) for t, r, s, c in MULTIPLE], "multiple_constant_volumes", m=0.125, light_m=1.0)
    small = trs([0, 0, 1], [5, 15, 5], 1)
    out["rendering/holdout"] = volume_scene([(cube, {"scattering": 10}), (small, {"holdout": 10})], "holdout")
    out["rendering/holdout_inverse"] = volume_scene([(cube, {"holdout": 10}), (small, {"scattering": 10})], "holdout_inverse")
    out["rendering/holdout_together"] = volume_scene([(cube, {"scattering": 10}), (small, {"scattering": 10})], "holdout_together")
    moving = {"curve": [[0, trs([0, 0, 0], [0, 0, 0], 2)], [1, trs([0.5, 0, 0], [0, 0, math.radians(20)], 2)]]}
    out["rendering/mb_obj_xform"] = volume_scene([(moving, {"scattering": [4, 8, 16]})], "mb_obj_xform", light_names=("key",), pixel_samples=4)
    cam = std_camera(0.125)
    cam["params"]["position"] = {"curve": [[0, [0, 0, 10]], [1, [1, 0, 10]]]}
    cam["params"]["rotation"] = {"curve": [[0, [0, 0, 0]], [1, [0, 0, 22.5]]]}
    out["rendering/mb_cam_xform"] = volume_scene([(trs([0, 0, 0], [0, 0, 0], 2), {"scattering": [4, 8, 16]})], "mb_cam_xform", light_names=("key",), light_m=0.125, camera=cam, pixel_samples=4)
    sph = {"type": "SphericalCamera", "params": {"position": [0, 0, 0], "resolution": [512, 256]}}
    out["rendering/spherical_camera"] = volume_scene([(trs(t, r, s), {"scattering": 10}) for t, r, s in SPHERICAL], "spherical_camera", camera=sph, light_m=0.5)
    fc = {"format": "pvr-graph/1", "globals": {"fps": 24, "shutter": 0.5}, "nodes": {
        "volume": {"type": "FractalCloud", "params": {"noise": "perlin", "scale": 1.0, "octaves": 6.0, "octave_gain": 0.5, "lacunarity": 2.04, "density": 10.0}},
        "camera": std_camera(0.125), "raymarcher": RAYMARCHER}}
    shadows = lights(fc["nodes"], ("key", "fill", "rim"), 0.125)
    fc["nodes"]["render"] = {"type": "Render", "inputs": {"camera": "camera", "volume": "volume", "lights": shadows, "raymarcher": "raymarcher"}}
    fc["nodes"]["exr"] = {"type": "WriteImage", "inputs": {"image": "render"}, "params": {"path": "out/fractal_cloud.exr"}}
    fc["nodes"]["png"] = {"type": "WriteImage", "inputs": {"image": "render"}, "params": {"path": "out/fractal_cloud.png"}}
    out["volumes/fractal_cloud"] = fc
    cubes = [(trs(t, r, s), {"scattering": [4, 8, 16]}) for t, r, s in POINT_LIGHT] + [(trs([0, 0, 0], [0, 0, 0], 10), {"scattering": 0.1})]
    out["lights/point_light"] = volume_scene(cubes, "point_light", m=0.125, lights_fn=point_light)
    out["rendering/phase_multiple"] = phase_multiple()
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

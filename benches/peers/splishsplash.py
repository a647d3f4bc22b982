#!/usr/bin/env python3
"""SPlisHSPlasH side of the peer benchmark: the 2D dam break with DFSPH.

Writes a scene JSON (and a box OBJ for the tank walls) into a temporary
directory, runs the simulator headless through pysplishsplash's Python API
(Exec.SimulatorBase, useGui=False), runs runSimulation() to stopAt (a
time-step callback counts the steps; calling timeStepNoGUI() directly
segfaulted in 2.19.0), and prints one JSON object.

On Debian, `import pysplishsplash` segfaults unless the system
libGLdispatch.so.0 (package libglvnd0) is preloaded:
    LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libGLdispatch.so.0 python splishsplash.py
run.sh does that.
"""

import argparse
import json
import math
import os
import resource
import sys
import tempfile
import time

TANK_W, TANK_H, COL_W, COL_H = 4.0, 3.0, 1.0, 2.0

# A unit cube centred on the origin, triangulated (scaled to the tank below).
# In 2D SPlisHSPlasH samples the boundary on the z = 0 cross section.
BOX_OBJ = """v -0.5 -0.5 -0.5
v 0.5 -0.5 -0.5
v 0.5 0.5 -0.5
v -0.5 0.5 -0.5
v -0.5 -0.5 0.5
v 0.5 -0.5 0.5
v 0.5 0.5 0.5
v -0.5 0.5 0.5
f 1 3 2
f 1 4 3
f 5 6 7
f 5 7 8
f 1 2 6
f 1 6 5
f 4 8 7
f 4 7 3
f 1 5 8
f 1 8 4
f 2 3 7
f 2 7 6
"""


def cpu_seconds():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def scene(dx, until, xsph, boundary_method):
    r = 0.5 * dx
    return {
        "Configuration": {
            "pause": False,
            "sim2D": True,
            "stopAt": until,
            "particleRadius": r,
            "timeStepSize": 0.001,
            "simulationMethod": 4,  # DFSPH
            "boundaryHandlingMethod": boundary_method,  # 0: Akinci 2012 particles
            "kernel": 0,  # cubic spline
            "gradKernel": 0,
            "gravitation": [0.0, -9.81, 0.0],
            # SPlisHSPlasH's CFL step is cflFactor * 0.4 * (2r) / v_max; 1 gives
            # flot's DFSPH 0.4 * dx / v_max. Same 5 ms cap as flot's max_dt.
            "cflMethod": 1,
            "cflFactor": 1.0,
            "cflMaxTimeStepSize": 0.005,
            # Tolerances in percent: 0.1 % = flot's 1e-3 (density and divergence).
            "maxIterations": 100,
            "maxError": 0.1,
            "maxIterationsV": 100,
            "maxErrorV": 0.1,
            "enableDivergenceSolver": True,
            "enablePartioExport": False,
            "enableVTKExport": False,
            "numberOfStepsPerRenderUpdate": 1,
        },
        # Material of the fluid block (id "Fluid", the block's default id).
        "Materials": [
            {
                "id": "Fluid",
                "density0": 1000,
                # XSPH velocity smoothing, the same 0.1 as flot's DFSPH (fluid and walls).
                "viscosityMethod": 0,
                "xsph": xsph,
                "xsphBoundary": xsph,
            }
        ],
        "FluidBlocks": [
            {"denseMode": 0, "start": [0.0, 0.0, -0.5], "end": [COL_W, COL_H, 0.5]}
        ],
        "RigidBodies": [
            {
                "geometryFile": "box.obj",
                "translation": [0.5 * TANK_W, 0.5 * TANK_H, 0.0],
                "scale": [TANK_W, TANK_H, 1.0],
                "isDynamic": False,
                "isWall": True,
                "mapInvert": True,
                "mapThickness": 0.0,
                "mapResolution": [40, 30, 1],
                "samplingMode": 1,
            }
        ],
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--spacing", type=float, default=math.sqrt(2.0 / 10000))
    ap.add_argument("--until", type=float, default=0.5)
    ap.add_argument("--xsph", type=float, default=0.1)
    ap.add_argument("--boundary", type=int, default=0)
    a = ap.parse_args()

    import pysplishsplash as sph

    work = tempfile.mkdtemp(prefix="flot-peer-sps-")
    with open(os.path.join(work, "box.obj"), "w") as f:
        f.write(BOX_OBJ)
    path = os.path.join(work, "dam.json")
    with open(path, "w") as f:
        json.dump(scene(a.spacing, a.until, a.xsph, a.boundary), f, indent=1)

    base = sph.Exec.SimulatorBase()
    base.init(
        sceneFile=path,
        useCache=False,
        outputDir=os.path.join(work, "out"),
        initialPause=False,
        useGui=False,
        stopAt=a.until,
    )
    base.initSimulation()
    sim = sph.Simulation.getCurrent()
    tm = sph.TimeManager.getCurrent()
    fluid = sim.getFluidModel(0)
    n = fluid.numActiveParticles()
    # XSPH coefficients set through the API: the scene file's "xsph"/"xsphBoundary"
    # keys were not applied in this version (read back as 0). Read back to be sure.
    xsph = fluid.getXSPH()
    xsph.setValueFloat(sph.XSPH.FLUID_COEFFICIENT, a.xsph)
    xsph.setValueFloat(sph.XSPH.BOUNDARY_COEFFICIENT, a.xsph)
    xsph_read = [
        xsph.getValueFloat(sph.XSPH.FLUID_COEFFICIENT),
        xsph.getValueFloat(sph.XSPH.BOUNDARY_COEFFICIENT),
    ]
    x0 = [fluid.getPosition(i) for i in range(n)]
    print("initial fluid extent x %.5f..%.5f y %.5f..%.5f" % (
        min(p[0] for p in x0), max(p[0] for p in x0), min(p[1] for p in x0), max(p[1] for p in x0)),
        file=sys.stderr)

    steps = [0]

    def count(*_):
        steps[0] += 1

    base.setTimeStepCB(count)
    cpu0, t0 = cpu_seconds(), time.perf_counter()
    # Runs the steps up to stopAt (no GUI); the callback only counts them.
    base.runSimulation()
    wall = time.perf_counter() - t0
    steps = steps[0]
    cpu = cpu_seconds() - cpu0

    rho0 = fluid.getDensity0()
    xs, ys, rho_max = [], [], 0.0
    finite = True
    for i in range(n):
        p = fluid.getPosition(i)
        xs.append(float(p[0]))
        ys.append(float(p[1]))
        finite = finite and math.isfinite(xs[-1]) and math.isfinite(ys[-1])
        rho_max = max(rho_max, float(fluid.getDensity(i)))
    h = 0.5 * a.spacing
    inside = sum(1 for x, y in zip(xs, ys) if -h <= x <= TANK_W + h and -h <= y <= TANK_H + h)
    front = max(xs) + h
    # Water height at the left wall, column-integrated over a 0.1 m strip.
    height = sum(1 for x in xs if x < 0.1) * (COL_W * COL_H / n) / 0.1
    out = {
        "peer": "SPlisHSPlasH %s DFSPH (pysplishsplash)" % getattr(sph, "__version__", "2.19.0"),
        "particles": n,
        "spacing": a.spacing,
        "kernel_support": sim.getSupportRadius(),
        "simulated_seconds": tm.getTime(),
        "steps": steps,
        "wall_seconds": wall,
        "cpu_seconds": cpu,
        "front": front,
        "height_at_left_wall": height,
        "inside": inside,
        "finite": finite,
        "max_density_error": rho_max / rho0 - 1.0,
        "xsph_fluid_boundary": xsph_read,
        "threads": os.environ.get("OMP_NUM_THREADS", "all"),
    }
    base.cleanup()
    print(json.dumps(out))
    sys.stdout.flush()


if __name__ == "__main__":
    main()

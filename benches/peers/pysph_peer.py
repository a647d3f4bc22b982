#!/usr/bin/env python3
"""PySPH side of the peer benchmark: PySPH's own 2D dam break with its WCSPH scheme.

The WCSPH peer of flot's WCSPH: `pysph.examples.dam_break_2d` (1 m x 2 m column in a
4 m wide tank, WCSPH scheme of Gomez-Gesteira et al. 2010: continuity density, Tait
equation with c0 = 10 sqrt(2 g H), Monaghan artificial viscosity alpha 0.1, XSPH,
Wendland quintic kernel with h = 1.3 dx (support 2h = 2.6 dx, about 21 neighbours),
PEC integrator with one acceleration evaluation per step, adaptive time step), run
to --until seconds or --steps steps, the step loop alone timed, one JSON line printed.

One change to the example: it sets every particle's h and mass from its module-level
spacing (dx = 0.03) whatever `--dx` says, so at a finer spacing each particle had
hundreds of neighbours and many times its mass
(4.5x at the 10k spacing, 45x at the 100k one). Here h = 1.3 dx and m = rho0 dx^2 follow
the spacing asked for.
"""

import argparse
import json
import math
import resource
import sys
import tempfile
import time

# PySPH's own tank in dam_break_2d: 4 m x 4 m.
TANK_W, TANK_H = 4.0, 4.0


def cpu_seconds():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spacing", type=float, required=True, help="particle spacing dx (m)")
    ap.add_argument("--until", type=float, default=0.5, help="simulated time (s)")
    ap.add_argument("--steps", type=int, default=None, help="stop after this many steps instead")
    ap.add_argument("--threads", type=int, default=1, help="OpenMP threads (1: serial build)")
    args = ap.parse_args()

    from pysph.examples import dam_break_2d as db

    class DamBreak(db.DamBreak2D):
        def create_particles(self):
            fluid, boundary = super().create_particles()
            for pa in (fluid, boundary):
                pa.h[:] = self.h
                pa.m[:] = self.dx ** 2 * db.ro
            return [fluid, boundary]

    out = tempfile.mkdtemp(prefix="pysph-peer.")
    argv = ["--dx", repr(args.spacing), "--disable-output", "-q", "-d", out]
    argv += ["--tf", repr(args.until)]
    if args.steps is not None:
        argv += ["--max-steps", str(args.steps)]
    argv += ["--openmp"] if args.threads > 1 else ["--no-openmp"]
    app = DamBreak(fname="dam_break_2d")
    setup_start = time.time()
    app.setup(argv)
    setup_wall = time.time() - setup_start
    # One particle array per name; PySPH's own kernel support is 2h.
    arrays = {pa.name: pa for pa in app.particles}
    fluid, boundary = arrays["fluid"], arrays["boundary"]

    wall0, cpu0 = time.time(), cpu_seconds()
    app.solver.solve(False)
    wall, cpu = time.time() - wall0, cpu_seconds() - cpu0

    xs, ys = list(fluid.x), list(fluid.y)
    n = len(xs)
    dx = args.spacing
    h = 0.5 * dx
    result = {
        "peer": "PySPH 1.0b2 WCSPH",
        "particles": n,
        "wall_particles": len(boundary.x),
        "simulated_seconds": float(app.solver.t),
        "steps": int(app.solver.count),
        "wall_seconds": wall,
        "cpu_seconds": cpu,
        "setup_wall_seconds": setup_wall,
        "threads": args.threads,
        "kernel_support": 2.0 * app.h,
        # The same measures as flot's and the other peers' (summarize.py).
        "front": max(xs) + h,
        "height_at_left_wall": sum(1 for x in xs if x < 0.1) * (1.0 * 2.0 / n) / 0.1,
        "inside": sum(1 for x, y in zip(xs, ys) if -h <= x <= TANK_W + h and -h <= y <= TANK_H + h),
        "finite": all(math.isfinite(v) for v in xs + ys),
        "max_density_error": max(abs(r / db.ro - 1.0) for r in fluid.rho),
    }
    print(json.dumps(result))
    sys.stdout.flush()


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Table of the peer benchmark's results: `summarize.py OUT_DIR THREADS` (run.sh calls it),
and `summarize.py --rounds DIR...`: each round's DFSPH ratios, their median and the ratio of
each solver's fastest round (ROUNDS=N)."""

import csv
import json
import os
import statistics
import sys

TANK_W, TANK_H = 4.0, 3.0


def load(path):
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def flot_run(out, method):
    d = os.path.join(out, "flot-" + method)
    stats = list(csv.DictReader(open(os.path.join(d, "stats.csv"))))
    frames = list(csv.DictReader(open(os.path.join(d, "frames.csv"))))
    last = stats[-1]
    parts = list(csv.DictReader(open(os.path.join(d, frames[-1]["file"]))))
    xs = [float(p["x"]) for p in parts]
    ys = [float(p["y"]) for p in parts]
    scene = open(os.path.join(d, "scene.toml")).read()
    dx = float(next(l for l in scene.splitlines() if l.startswith("spacing")).split("=")[1])
    h = 0.5 * dx
    t = load(os.path.join(out, "flot-%s.time" % method)) or {}
    # run.json: flot's own timing of its stepping, as each peer times its loop.
    timing = load(os.path.join(d, "run.json")) or {}
    return {
        "peer": "flot %s" % method.upper(),
        "particles": int(last["particles"]),
        "simulated_seconds": float(last["t"]),
        "steps": int(last["step"]),
        # The stepping alone, as the peers' runners time theirs (setup and the two
        # CSV frames apart; before run.json, the whole process was charged).
        "wall_seconds": timing.get("stepping_wall_seconds"),
        "cpu_seconds": timing.get("stepping_cpu_seconds"),
        "process_wall": t.get("process_wall"),
        "front": max(xs) + h,
        # Column-integrated over a 0.1 m strip at the left wall (robust to lone particles).
        "height_at_left_wall": sum(1 for x in xs if x < 0.1) * (1.0 * 2.0 / len(xs)) / 0.1,
        "inside": sum(1 for x, y in zip(xs, ys) if -h <= x <= TANK_W + h and -h <= y <= TANK_H + h),
        "max_density_error": float(last["max_density_error"]),
        "finite": all(x == x for x in xs + ys),
    }


def fmt(v, spec):
    return "-" if v is None else format(v, spec)


def load_rows(out, quiet=False):
    """The results in `out`, one row per solver, with the derived rates."""
    rows = []
    for m in ("dfsph", "wcsph"):
        try:
            rows.append(flot_run(out, m))
        except (OSError, StopIteration, IndexError, KeyError) as e:
            if not quiet:
                print("flot %s: no result (%s)" % (m, e))
    for name in ("salva", "splishsplash", "pysph"):
        r = load(os.path.join(out, name + ".json"))
        if r is None:
            if not quiet:
                print("%s: no result (see %s/%s.*)" % (name, out, name))
            continue
        t = load(os.path.join(out, name + ".time")) or {}
        r["process_wall"] = t.get("process_wall")
        log = os.path.join(out, name + ".log")
        if os.path.exists(log):
            # SPlisHSPlasH's own statistics, printed at cleanup.
            for line in open(log):
                if line.startswith("Number of boundary particles:"):
                    r["wall_particles"] = int(line.split(":")[1])
                elif line.startswith("Average number: DFSPH - iterations:"):
                    r["mean_pressure_iterations"] = float(line.split(":")[-1])
                elif line.startswith("Average number: DFSPH - iterationsV:"):
                    r["mean_divergence_iterations"] = float(line.split(":")[-1])
        rows.append(r)
    for r in rows:
        w, c = r.get("wall_seconds"), r.get("cpu_seconds")
        r["sim_per_wall"] = r["simulated_seconds"] / w if w else None
        r["sim_per_cpu"] = r["simulated_seconds"] / c if c else None
        r["psteps_per_wall"] = r["particles"] * r["steps"] / w if w else None
        r["psteps_per_cpu"] = r["particles"] * r["steps"] / c if c else None
        r["sane"] = (
            r.get("finite", True)
            and r["inside"] >= 0.99 * r["particles"]
            and r["front"] > 1.5
            and r["height_at_left_wall"] < 1.95
        )
    return rows


def dfsph_ratios(rows):
    """flot DFSPH's simulated-time rate over each peer's: (peer's row, wall ratio, CPU ratio)."""
    flot = next((r for r in rows if r["peer"] == "flot DFSPH"), None)
    if not flot:
        return []
    out = []
    for r in rows:
        if r["peer"].startswith("flot"):
            continue
        rw = flot["sim_per_wall"] / r["sim_per_wall"] if r["sim_per_wall"] and flot["sim_per_wall"] else None
        rc = flot["sim_per_cpu"] / r["sim_per_cpu"] if r["sim_per_cpu"] and flot["sim_per_cpu"] else None
        out.append((r, rw, rc))
    return out


def rounds(dirs):
    """Each round's DFSPH ratios and their median: on a shared machine one round's
    ratio moves with the load of its minutes, a median over rounds much less.
    Then the ratio of each solver's fastest round: a stretch of load only ever
    slows a run, so each solver's fastest is the nearest to its unloaded speed
    (flot's run of about one second is hit harder by a short stretch than a
    peer's of ten)."""
    per_peer = {}
    best = {}
    print()
    print("flot DFSPH relative to each peer, per round (wall clock / CPU time):")
    for k, d in enumerate(dirs, 1):
        rows = load_rows(d, quiet=True)
        for r in rows:
            if r["peer"] == "flot WCSPH":
                continue
            b = best.setdefault(r["peer"], [None, None])
            for i, key in enumerate(("sim_per_wall", "sim_per_cpu")):
                if r[key] is not None and (b[i] is None or r[key] > b[i]):
                    b[i] = r[key]
        for r, rw, rc in dfsph_ratios(rows):
            per_peer.setdefault(r["peer"], []).append((rw, rc))
            print("  round %d  vs %-45s %sx / %sx" % (k, r["peer"], fmt(rw, ".2f"), fmt(rc, ".2f")))
    for peer, rs in per_peer.items():
        walls = [w for w, _ in rs if w is not None]
        cpus = [c for _, c in rs if c is not None]
        print("  median of %d rounds vs %-35s wall-clock %sx   CPU-time %sx"
              % (len(rs), peer, fmt(statistics.median(walls) if walls else None, ".2f"),
                 fmt(statistics.median(cpus) if cpus else None, ".2f")))
    flot = best.get("flot DFSPH")
    for peer in per_peer:
        ratio = [f / p if f and p else None for f, p in zip(flot or [None, None], best[peer])]
        print("  fastest round over fastest vs %-29s wall-clock %sx   CPU-time %sx"
              % (peer, fmt(ratio[0], ".2f"), fmt(ratio[1], ".2f")))


def main():
    if sys.argv[1] == "--rounds":
        rounds(sys.argv[2:])
        return
    out, threads = sys.argv[1], sys.argv[2]
    rows = load_rows(out)

    print()
    print("Dam break 1 m x 2 m in a 4 m x 3 m tank, %s thread(s); load avg %s"
          % (threads, open("/proc/loadavg").read().split()[0] if os.path.exists("/proc/loadavg") else "?"))
    head = ("solver", "N", "sim s", "steps", "wall s", "CPU s", "sim s/wall s", "sim s/CPU s",
            "Mpart-steps/wall s", "Mpart-steps/CPU s", "front m", "height m", "max dens err", "inside", "sane")
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        cells = (
            r["peer"], str(r["particles"]), fmt(r["simulated_seconds"], ".3f"), str(r["steps"]),
            fmt(r.get("wall_seconds"), ".1f"), fmt(r.get("cpu_seconds"), ".1f"),
            fmt(r["sim_per_wall"], ".4f"), fmt(r["sim_per_cpu"], ".4f"),
            fmt(r["psteps_per_wall"] and r["psteps_per_wall"] / 1e6, ".3f"),
            fmt(r["psteps_per_cpu"] and r["psteps_per_cpu"] / 1e6, ".3f"),
            fmt(r["front"], ".2f"), fmt(r["height_at_left_wall"], ".2f"),
            fmt(r.get("max_density_error"), ".3f"), "%d/%d" % (r["inside"], r["particles"]),
            "yes" if r["sane"] else "NO",
        )
        print("| " + " | ".join(cells) + " |")

    flot = next((r for r in rows if r["peer"] == "flot DFSPH"), None)
    if flot:
        print()
        print("flot DFSPH relative to each peer (simulated seconds per second; > 1: flot faster):")
        for r, rw, rc in dfsph_ratios(rows):
            print("  vs %-45s wall-clock %sx   CPU-time %sx   (front: flot %.2f m, peer %.2f m)"
                  % (r["peer"], fmt(rw, ".2f"), fmt(rc, ".2f"), flot["front"], r["front"]))
    wc, py = (next((r for r in rows if r["peer"] == p), None) for p in ("flot WCSPH", "PySPH 1.0b2 WCSPH"))
    if wc and py:
        print()
        print("flot WCSPH relative to PySPH WCSPH (> 1: flot faster):")
        for key, what in (("sim_per_wall", "simulated s per wall s"), ("sim_per_cpu", "simulated s per CPU s"),
                          ("psteps_per_wall", "particle-steps per wall s"),
                          ("psteps_per_cpu", "particle-steps per CPU s")):
            ratio = wc[key] / py[key] if wc[key] and py[key] else None
            print("  %-26s %sx" % (what, fmt(ratio, ".2f")))
    big_flot = load(os.path.join(out, "flot-bench-wcsph-big.json"))
    big_py = load(os.path.join(out, "pysph-big.json"))
    if big_flot and big_py:
        py_rate = big_py["particles"] * big_py["steps"] / big_py["wall_seconds"]
        py_cpu = big_py["particles"] * big_py["steps"] / big_py["cpu_seconds"]
        fl_rate = big_flot["particle_steps_per_second"]
        fl_cpu = (big_flot["particles"] * big_flot["steps"] / big_flot["cpu_seconds"]
                  if big_flot.get("cpu_seconds") else None)
        print()
        print("WCSPH at %d (flot) / %d (PySPH) particles, %d / %d steps from rest, %s thread(s):"
              % (big_flot["particles"], big_py["particles"], big_flot["steps"], big_py["steps"], threads))
        print("  flot  %.3f M particle-steps per wall s, %s per CPU s"
              % (fl_rate / 1e6, fmt(fl_cpu and fl_cpu / 1e6, ".3f")))
        print("  PySPH %.3f M particle-steps per wall s, %.3f per CPU s" % (py_rate / 1e6, py_cpu / 1e6))
        print("  flot / PySPH: %.2fx wall clock, %sx CPU time"
              % (fl_rate / py_rate, fmt(fl_cpu and fl_cpu / py_cpu, ".2f")))
    for r in rows:
        extra = {k: r[k] for k in ("wall_particles", "kernel_support", "mean_pressure_iterations",
                                   "mean_divergence_iterations", "process_wall") if r.get(k) is not None}
        if extra:
            print("  %s: %s" % (r["peer"], ", ".join("%s %s" % kv for kv in extra.items())))
    for name in ("flot-bench-wcsph", "flot-bench-dfsph"):
        b = load(os.path.join(out, name + ".json"))
        if b:
            cpu = b.get("cpu_seconds")
            print("%s: %.3f M particle-steps/s wall (%d particles, %d steps in %.2f s wall, %s s CPU), "
                  "%.4f simulated s per wall s"
                  % (name, b["particle_steps_per_second"] / 1e6, b["particles"], b["steps"],
                     b["wall_seconds"], fmt(cpu, ".2f"), b["simulated_seconds_per_wall_second"]))
    print("raw results:", out)


if __name__ == "__main__":
    main()

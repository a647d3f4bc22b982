//! salva2d side of the peer benchmark: the 2D dam break with `DFSPHSolver`.
//!
//! Usage: `salva-peer [--spacing DX] [--until T] [--smoothing S] [--alpha A]`.
//! Prints one JSON object (timings, substeps, particles, front, sanity numbers).

use nalgebra::{Point2, Vector2};
use salva2d::object::interaction_groups::InteractionGroups;
use salva2d::object::{Boundary, Fluid};
use salva2d::solver::{DFSPHSolver, DfsphParameters, XSPHViscosity};
use salva2d::LiquidWorld;
use std::time::Instant;

/// User + system CPU time of this process (Linux /proc/self/stat, 100 ticks/s).
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = stat.rsplit_once(')')?.1;
    let mut f = rest.split_whitespace().skip(11);
    let u: f64 = f.next()?.parse().ok()?;
    let s: f64 = f.next()?.parse().ok()?;
    Some((u + s) / 100.0)
}

fn arg(args: &[String], name: &str, default: f32) -> f32 {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map(|v| v.parse().expect("numeric argument"))
        .unwrap_or(default)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let dx = arg(&args, "--spacing", (2.0f32 / 10_000.0).sqrt());
    let until = arg(&args, "--until", 0.5);
    // Kernel support / spacing (flot's smoothing_ratio; salva: support = 2·r·factor, r = dx/2).
    let ratio = arg(&args, "--smoothing", 2.5);
    // XSPH coefficient ε, against fluid and walls (flot's DFSPH uses its
    // `artificial_viscosity` = 0.1 of the dam-break scene as exactly this).
    let xsph = arg(&args, "--xsph", 0.1);
    let max_dt = arg(&args, "--max-dt", 0.005);
    let (tank_w, tank_h, col_w, col_h) = (4.0f32, 3.0f32, 1.0f32, 2.0f32);
    let density0 = 1000.0;

    let r = dx / 2.0;
    // salva's errors: mean (ρ*/ρ₀ − 1) over the fluid, and mean |Dρ/Dt| below
    // max_divergence_error·0.01/dt; flot's tolerances are 1e-3 for both (ρ₀-relative).
    let params = DfsphParameters {
        max_density_error: 1e-3,
        max_divergence_error: 0.1,
        max_pressure_iter: 100,
        max_divergence_iter: 100,
        ..DfsphParameters::default()
    };
    let solver: DFSPHSolver = DFSPHSolver::with_parameters(params);
    let mut world = LiquidWorld::new(solver, r, ratio, 1.0);

    // Fluid: cell-centred lattice filling the 1 m × 2 m column exactly, as flot's
    // blocks do (round(w/Δx) × round(h/Δx) cells; 71 × 141 = 10 011 at N = 10 000).
    let (nx, ny) = ((col_w / dx).round() as usize, (col_h / dx).round() as usize);
    let (cx, cy) = (col_w / nx as f32, col_h / ny as f32);
    let mut fluid_pts = Vec::with_capacity(nx * ny);
    for j in 0..ny {
        for i in 0..nx {
            fluid_pts.push(Vector2::new((i as f32 + 0.5) * cx, (j as f32 + 0.5) * cy));
        }
    }
    let n = fluid_pts.len();
    let mut fluid = Fluid::new(fluid_pts, r, density0, InteractionGroups::default());
    fluid
        .nonpressure_forces
        .push(Box::new(XSPHViscosity::new(xsph, xsph)));
    let _ = world.add_fluid(fluid);

    // Walls: ceil(ratio) layers of particles at spacing dx outside all four walls.
    let layers = ratio.ceil() as usize;
    let t = layers as f32 * dx;
    let mut wall = Vec::new();
    let wx = ((tank_w + 2.0 * t) / dx).round() as usize;
    let wy = (tank_h / dx).round() as usize;
    for l in 0..layers {
        let off = (l as f32 + 0.5) * dx;
        for i in 0..wx {
            let x = -t + (i as f32 + 0.5) * dx;
            wall.push(Vector2::new(x, -off));
            wall.push(Vector2::new(x, tank_h + off));
        }
        for j in 0..wy {
            let y = (j as f32 + 0.5) * dx;
            wall.push(Vector2::new(-off, y));
            wall.push(Vector2::new(tank_w + off, y));
        }
    }
    let nwall = wall.len();
    let _ = world.add_boundary(Boundary::new(wall, InteractionGroups::default()));

    let gravity = Vector2::new(0.0, -9.81);
    // salva 0.11's TimestepManager::compute_substep returns the whole step (its CFL
    // code is commented out), so the runner chooses dt as flot's DFSPH does:
    // dt = min(max_dt, cfl·Δx/v_max), cfl = 0.4 (flot's DFSPH default, Bender &
    // Koschier's value), and stops exactly at `until`.
    let cfl = arg(&args, "--cfl", 0.4);
    let (mut substeps, mut time) = (0usize, 0.0f64);
    let cpu0 = cpu_seconds();
    let t0 = Instant::now();
    while time < until as f64 - 1e-9 {
        let vmax = world.fluids().as_slice()[0]
            .velocities
            .iter()
            .map(|v| v.norm())
            .fold(0.0f32, f32::max);
        let mut dt = max_dt;
        if vmax > 0.0 {
            dt = dt.min(cfl * dx / vmax);
        }
        dt = dt.min((until as f64 - time) as f32);
        world.step(dt, &gravity);
        substeps += world.counters.nsubsteps;
        time += dt as f64;
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let cpu = cpu0.and_then(|a| Some(cpu_seconds()? - a));

    let f = &world.fluids().as_slice()[0];
    let pos: Vec<Point2<f32>> = f.positions.iter().map(|p| Point2::from(*p)).collect();
    let finite = pos.iter().all(|p| p.x.is_finite() && p.y.is_finite());
    let inside = pos
        .iter()
        .filter(|p| {
            p.x >= -0.5 * dx
                && p.x <= tank_w + 0.5 * dx
                && p.y >= -0.5 * dx
                && p.y <= tank_h + 0.5 * dx
        })
        .count();
    let front = pos.iter().map(|p| p.x).fold(f32::MIN, f32::max) + 0.5 * dx;
    // Water height at the left wall, column-integrated over a 0.1 m strip (robust
    // to single particles left on the wall): count × particle area / strip width.
    let height = pos.iter().filter(|p| p.x < 0.1).count() as f32 * (col_w * col_h / n as f32) / 0.1;
    println!(
        "{{\"peer\":\"salva2d 0.11.0 DFSPHSolver\",\"particles\":{n},\"wall_particles\":{nwall},\
\"spacing\":{dx},\"kernel_support\":{},\"simulated_seconds\":{time},\"steps\":{substeps},\
\"wall_seconds\":{wall_s},\"cpu_seconds\":{},\"front\":{front},\"height_at_left_wall\":{height},\
\"inside\":{inside},\"finite\":{finite},\"threads\":{}}}",
        world.h(),
        cpu.map_or("null".to_string(), |c| format!("{c}")),
        std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "all".into()),
    );
}

//! Physics tests of the PIC/FLIP solver: each asserts something that could fail.

use super::*;
use crate::scene::Scene;

fn scene(name: &str, sets: &[(&str, &str)]) -> Scene {
    let mut s = Scene::builtin(name).expect("built-in scene");
    for (p, v) in sets {
        s.set_path(p, v).expect("valid override");
    }
    s
}

fn flip(scene: &Scene) -> FlipSolver {
    FlipSolver::new(scene).expect("scene builds")
}

/// A still tank: water 1 m deep at rest in a 1 m × 1.2 m box.
fn tank(sets: &[(&str, &str)]) -> Scene {
    let mut s = scene("hydrostatic", &[]);
    s.solver = SolverConfig::Flip(FlipParams {
        resolution: 40,
        ..FlipParams::default()
    });
    for (p, v) in sets {
        s.set_path(p, v).expect("valid override");
    }
    s.checked().expect("valid")
}

#[test]
fn still_water_stays_still() {
    let s = tank(&[]);
    let depth = s.fluid_height() as f64;
    let mut f = flip(&s);
    while f.time() < 2.0 {
        f.step(2.0 - f.time()).expect("stable");
    }
    let d = f.diagnostics();
    let limit = 0.01 * (9.81 * depth).sqrt();
    eprintln!(
        "still water: max speed after 2 s {:.2e} m/s (limit {limit:.2e}), area {:.4} of {:.4} m²",
        d.max_speed,
        f.fluid_area(),
        f.particle_area_total()
    );
    assert!(d.max_speed < limit, "max speed {}", d.max_speed);
    // Pressure at the bottom is ρ g H within one cell.
    let p = f.particles().expect("particles");
    let (h, rho) = (f.grid_size().2 as f64, 1000.0);
    for i in 0..p.len() {
        let exact = rho * 9.81 * (depth - p.position[i].y as f64);
        assert!(
            (p.pressure[i] as f64 - exact).abs() < rho * 9.81 * 1.5 * h,
            "particle at {}: pressure {} vs ρg(H − y) = {exact}",
            p.position[i],
            p.pressure[i]
        );
    }
}

/// Area (particle estimate) after `t` seconds of a sloshing dam break in a small tank.
fn area_loss(drift: &str, t: f64) -> (f64, f64) {
    let s = scene(
        "dam-break-flip",
        &[
            ("blocks.0.width", "0.6"),
            ("blocks.0.height", "1.0"),
            ("domain.width", "2.0"),
            ("domain.height", "1.5"),
            ("solver.resolution", "40"),
            ("solver.drift_compensation", drift),
        ],
    );
    let mut f = flip(&s);
    let a0 = f.particle_area_total();
    let mut worst = 0.0f64;
    while f.time() < t {
        f.step(t - f.time()).expect("stable");
        worst = worst.max(1.0 - f.fluid_area() / a0);
    }
    (1.0 - f.fluid_area() / a0, worst)
}

#[test]
fn drift_compensation_conserves_area() {
    let (with, with_worst) = area_loss("10", 10.0);
    let (without, without_worst) = area_loss("0", 10.0);
    eprintln!(
        "area loss after 10 s: {:.2} % with drift compensation (worst {:.2} %), {:.2} % without (worst {:.2} %)",
        100.0 * with,
        100.0 * with_worst,
        100.0 * without,
        100.0 * without_worst
    );
    assert!(
        with_worst < 0.05,
        "area lost with compensation {with_worst}"
    );
    assert!(
        without > 2.0 * with + 0.01,
        "without compensation {without} vs with {with}"
    );
}

/// Mechanical energy lost by t = 1.5 s in the small dam break, as a fraction of
/// the energy released (initial minus final potential at rest is not known, so
/// the kinetic energy plus the potential drop is compared with the initial value).
fn energy_left(ratio: &str) -> f64 {
    let s = scene(
        "dam-break-flip",
        &[
            ("blocks.0.width", "0.6"),
            ("blocks.0.height", "1.0"),
            ("domain.width", "2.0"),
            ("domain.height", "1.5"),
            ("solver.resolution", "40"),
            ("solver.flip_ratio", ratio),
        ],
    );
    let mut f = flip(&s);
    let e0 = {
        let d = f.diagnostics();
        d.kinetic_energy + d.potential_energy
    };
    let pe_min = {
        // Potential energy of the same area spread flat over the floor.
        let (w, a) = (s.domain.width as f64, f.particle_area_total());
        let depth = a / w;
        1000.0 * 9.81 * a * 0.5 * depth
    };
    while f.time() < 1.5 {
        f.step(1.5 - f.time()).expect("stable");
    }
    let d = f.diagnostics();
    (d.kinetic_energy + d.potential_energy - pe_min) / (e0 - pe_min)
}

#[test]
fn pic_dissipates_more_than_flip() {
    let pic = energy_left("0");
    let flip = energy_left("1");
    eprintln!(
        "available energy left at t = 1.5 s: PIC {:.1} %, FLIP {:.1} %",
        100.0 * pic,
        100.0 * flip
    );
    assert!(flip <= 1.02, "FLIP gained energy: {flip}");
    assert!(
        pic < 0.8 * flip,
        "PIC keeps {pic} of the available energy, FLIP {flip}"
    );
}

#[test]
fn tank_with_obstacle_keeps_particles_inside_and_out_of_the_solid() {
    let s = scene("flip-tank", &[("solver.resolution", "64")]);
    let mut f = flip(&s);
    let n = f.particles().expect("particles").len();
    let o = s_obstacle(&s);
    while f.time() < 1.0 {
        f.step(1.0 - f.time()).expect("stable");
        let p = f.particles().expect("particles");
        assert_eq!(p.len(), n, "particles are conserved");
        for x in p.position {
            assert!(
                x.x > 0.0 && x.y > 0.0 && x.x < s.domain.width && x.y < s.domain.height,
                "particle left the domain: {x}"
            );
            assert!(
                (*x - Vec2::from(o.center)).length() >= o.radius,
                "particle inside the obstacle: {x}"
            );
        }
    }
    let d = f.diagnostics();
    assert!(d.max_divergence * (f.grid_size().2 as f64) < 1e-3 * d.max_speed.max(1.0));
}

#[test]
fn dragged_obstacle_reaches_its_target_and_pushes_the_fluid_aside() {
    let s = scene("flip-tank", &[("solver.resolution", "48")]);
    let mut f = flip(&s);
    let start = Vec2::from(s_obstacle(&s).center);
    assert!(
        Solver::move_obstacle(&mut f, 3, Vec2::ZERO).is_err(),
        "no obstacle 3"
    );
    // Drag it a little each step, as the mouse does, across the tank.
    let target = start + Vec2::new(0.4, -0.2);
    for k in 1..=20 {
        let at = start + (target - start) * (k as f32 / 20.0);
        Solver::move_obstacle(&mut f, 0, at).expect("obstacle 0");
        f.step(1.0 / 60.0).expect("stable");
        let o = &Solver::obstacles(&f)[0];
        assert!(
            (Vec2::from(o.center) - at).length() < 1e-5,
            "at {:?}, wanted {at}",
            o.center
        );
        let p = f.particles().expect("particles");
        let inside = p
            .position
            .iter()
            .filter(|x| (**x - Vec2::from(o.center)).length() < o.radius)
            .count();
        assert_eq!(
            inside, 0,
            "step {k}: {inside} particles inside the moving obstacle"
        );
    }
    f.step(1.0 / 60.0).expect("stable");
    let still = Vec2::from(Solver::obstacles(&f)[0].center);
    assert!(
        (still - target).length() < 1e-5,
        "stops when no longer dragged: {still}"
    );
}

fn s_obstacle(s: &Scene) -> Obstacle {
    let SolverConfig::Flip(p) = &s.solver else {
        panic!("flip-tank is a FLIP scene")
    };
    p.obstacles[0].clone()
}

#[test]
fn runs_are_deterministic() {
    let run = || {
        let s = scene("flip-tank", &[("solver.resolution", "48")]);
        let mut f = flip(&s);
        while f.time() < 0.3 {
            f.step(0.3 - f.time()).expect("stable");
        }
        let p = f.particles().expect("particles");
        (
            p.position.to_vec(),
            p.velocity.to_vec(),
            p.pressure.to_vec(),
        )
    };
    let a = run();
    assert!(a == run(), "two runs differ");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    assert!(a == pool.install(run), "1-thread run differs");
}

#[test]
fn adding_and_removing_fluid() {
    let s = tank(&[]);
    let mut f = flip(&s);
    let n = f.particles().expect("particles").len();
    let added = f
        .add_fluid(Vec2::new(0.5, 1.1), 0.05, Vec2::ZERO)
        .expect("adds");
    assert!(added > 20, "added {added}");
    // Inside the existing water nothing is added: the spacing is already filled.
    assert_eq!(
        f.add_fluid(Vec2::new(0.5, 0.5), 0.05, Vec2::ZERO)
            .expect("adds"),
        0
    );
    let removed = f.remove_fluid(Vec2::new(0.5, 0.5), 0.1).expect("removes");
    assert!(removed > 100, "removed {removed}");
    assert_eq!(f.particles().expect("particles").len(), n + added - removed);
    f.step(0.01).expect("stable after editing");
}

#[test]
fn invalid_flip_values_name_their_field() {
    let cases: &[(&str, &str, &str)] = &[
        ("solver.flip_ratio", "1.5", "solver.flip_ratio"),
        ("solver.flip_ratio", "nan", "solver.flip_ratio"),
        (
            "solver.drift_compensation",
            "-1",
            "solver.drift_compensation",
        ),
        ("solver.resolution", "2", "solver.resolution"),
        ("solver.resolution", "100000", "solver.resolution"),
        ("solver.separation", "3", "solver.separation"),
        (
            "solver.separation_iterations",
            "1000",
            "solver.separation_iterations",
        ),
        ("solver.cfl", "0", "solver.cfl"),
        ("solver.max_dt", "5", "solver.max_dt"),
        ("solver.tolerance", "1", "solver.tolerance"),
        ("solver.density", "0", "solver.density"),
        (
            "solver.obstacles.0.radius",
            "-1",
            "solver.obstacles.0.radius",
        ),
        (
            "solver.obstacles.0.center.0",
            "9",
            "solver.obstacles.0.center.0",
        ),
        ("solver.spacing", "0.1", "spacing"),
    ];
    for (path, value, expect) in cases {
        let mut s = Scene::builtin("flip-tank").expect("built-in");
        let e = s
            .set_path(path, value)
            .expect_err(&format!("{path}={value} must fail"));
        let msg = e.to_string();
        assert!(
            msg.contains(expect),
            "{path}={value}: `{msg}` does not name `{expect}`"
        );
    }
}

#[test]
fn non_finite_values_are_reported_with_step_and_particle() {
    let mut f = flip(&tank(&[]));
    f.step(0.01).expect("stable");
    f.v[7] = Vec2::new(f32::NAN, 0.0);
    let msg = f.step(0.01).expect_err("NaN detected").to_string();
    assert!(msg.contains("step 1") && msg.contains("particle"), "{msg}");
}

/// Angular momentum left after 1 s of a vortex patch in a closed box full of
/// fluid, without gravity, as a fraction of the initial one.
fn rotational_energy_left(sets: &[(&str, &str)]) -> f64 {
    let mut all = vec![
        ("gravity", "[0.0, 0.0]"),
        ("blocks.0.height", "1.2"),
        ("solver.resolution", "32"),
    ];
    all.extend_from_slice(sets);
    let mut f = flip(&tank(&all));
    let c = Vec2::new(0.5, 0.6);
    for (x, v) in f.x.iter().zip(f.v.iter_mut()) {
        let r = *x - c;
        if r.length() < 0.4 {
            *v = 2.0 * r.perp();
        }
    }
    let energy = |f: &FlipSolver| -> f64 { f.v.iter().map(|v| v.length_squared() as f64).sum() };
    let e0 = energy(&f);
    while f.time() < 1.0 {
        f.step(1.0 - f.time()).expect("stable");
    }
    energy(&f) / e0
}

#[test]
fn apic_keeps_rotation_that_pic_loses() {
    // Kinetic energy, not angular momentum: PIC's smoothing spreads the vortex
    // like a viscosity, which conserves angular momentum in a free-slip tank.
    let pic = rotational_energy_left(&[("solver.flip_ratio", "0")]);
    let apic = rotational_energy_left(&[("solver.apic", "true")]);
    let flip = rotational_energy_left(&[("solver.flip_ratio", "1")]);
    eprintln!(
        "vortex patch, kinetic energy left after 1 s: PIC {:.1} %, APIC {:.1} %, FLIP {:.1} %",
        100.0 * pic,
        100.0 * apic,
        100.0 * flip
    );
    assert!(apic < 1.02, "APIC gained energy: {apic}");
    assert!(apic > pic + 0.2, "APIC {apic} vs PIC {pic}");
}

/// Release timings of the `flot bench flip` scene at 100k particles, on 1 and
/// 2 threads, with a checksum of the final state (equal checksums: bit-identical
/// runs): `cargo test --release -p flot flip_bench -- --ignored --nocapture`.
#[test]
#[ignore]
fn flip_bench() {
    let steps = 100;
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        pool.install(|| {
            let mut f = flip(&bench_scene(100_000).expect("bench scene"));
            for _ in 0..10 {
                f.step(f64::INFINITY).expect("stable");
            }
            f.counters_mut().reset();
            let (cpu0, mut iterations) = (cpu_seconds(), 0u64);
            let start = std::time::Instant::now();
            for _ in 0..steps {
                f.step(f64::INFINITY).expect("stable");
                iterations += f.iterations as u64;
            }
            let wall = start.elapsed().as_secs_f64();
            let cpu = cpu_seconds() - cpu0;
            let p = f.particles().expect("particles");
            let sum = p
                .position
                .iter()
                .chain(p.velocity)
                .fold(0u64, |h, v| {
                    (h ^ (v.x.to_bits() as u64) << 32 ^ v.y.to_bits() as u64)
                        .wrapping_mul(0x100000001b3)
                });
            let d = f.diagnostics();
            eprintln!(
                "{threads} thread(s), {} particles, {} cells: {:.1} steps/s, {:.2} ms CPU per step, {:.1} CG iterations per step, KE {:.6e}, checksum {sum:016x}",
                p.len(),
                f.g.nx * f.g.ny,
                steps as f64 / wall,
                1e3 * cpu / steps as f64,
                iterations as f64 / steps as f64,
                d.kinetic_energy
            );
            let c = f.counters();
            let phases: Vec<String> = c
                .names()
                .iter()
                .zip(c.total())
                .map(|(n, t)| format!("{n} {:.2}", 1e3 * t / steps as f64))
                .collect();
            eprintln!("    ms per step: {}", phases.join(", "));
        });
    }
}

/// User + system CPU seconds of this process (Linux /proc/self/stat, 100 ticks/s).
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").expect("Linux /proc");
    let rest = stat.rsplit_once(')').expect("stat format").1;
    let t: Vec<f64> = rest
        .split_whitespace()
        .skip(11)
        .take(2)
        .map(|f| f.parse().expect("tick count"))
        .collect();
    (t[0] + t[1]) / 100.0
}

/// Froude similarity (see `sph::tests::dam_break_obeys_froude_similarity`):
/// the FLIP dam break at half size, every dimensional parameter scaled, gives
/// the same front Z(T): 5e-7 apart in 41 steps each. With the drift
/// compensation (a rate, 1/s) left unscaled, 2.0e-3.
#[test]
fn dam_break_obeys_froude_similarity() {
    let base = scene("dam-break-flip", &[("solver.resolution", "50")]);
    let run = |s: f32| {
        let scene = crate::scene::froude_scaled(&base, s);
        crate::validation::dam_break::measure(
            crate::sim::Simulation::new(scene).expect("builds"),
            String::new(),
        )
        .expect("stable")
    };
    crate::validation::dam_break::assert_similar("flip", &run(1.0), &run(0.5), 1e-5);
}

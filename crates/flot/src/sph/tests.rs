//! Physics tests of the SPH solver: each asserts something that could fail.

use super::*;
use crate::scene::Scene;
use crate::sim::Simulation;

fn sim(name: &str, sets: &[(&str, &str)]) -> Simulation {
    let mut s = Scene::builtin(name).expect("built-in scene");
    for (p, v) in sets {
        s.set_path(p, v).expect("valid override");
    }
    Simulation::new(s).expect("scene builds")
}

/// Σ mᵢ in f64.
fn total_mass(p: &crate::sim::ParticleView) -> f64 {
    p.mass.iter().map(|&m| f64::from(m)).sum()
}

#[test]
fn uniform_flow_feels_no_viscosity() {
    // A uniformly moving block without gravity and walls far away: the seed's
    // Σ(vⱼ + vᵢ) term would accelerate it; velocity differences leave it alone.
    let mut s = sim(
        "hydrostatic",
        &[
            ("gravity", "[0.0, 0.0]"),
            ("solver.viscosity", "0.05"),
            ("solver.artificial_viscosity", "0.5"),
        ],
    );
    let mut scene = s.scene().clone();
    scene.blocks[0].velocity = [0.3, 0.0];
    scene.blocks[0].x = 0.3;
    scene.blocks[0].y = 0.3;
    scene.blocks[0].width = 0.3;
    scene.blocks[0].height = 0.3;
    s = Simulation::new(scene).expect("builds");
    s.advance_to(0.05).expect("stable");
    let p = s.particles().expect("particles");
    let mean: Vec2 = p.velocity.iter().copied().sum::<Vec2>() / p.len() as f32;
    assert!(
        (mean.x - 0.3).abs() < 3e-3 && mean.y.abs() < 3e-3,
        "mean velocity {mean}"
    );
}

#[test]
fn hydrostatic_tank_matches_rho_g_depth() {
    hydrostatic_tank(&[], crate::validation::hydrostatic::INSTANT);
}

#[test]
fn dfsph_hydrostatic_tank_matches_rho_g_depth() {
    // Read as DFSPH_READING says: the floor bin left out, the pressure averaged
    // over 0.1 s (the instantaneous L2 is 2–9% here, and more for a few steps
    // after a change of Δt). At Δx = 0.02 m, not the scene's 0.04 m: there the
    // profile is about 5% steeper than ρ₀g (L2 4.9–5.3%, on or over the 5%
    // limit), and the error halves with Δx (2.4–2.6% here), a discretisation
    // error.
    hydrostatic_tank(
        &[("solver.method", "\"dfsph\""), ("solver.spacing", "0.02")],
        crate::validation::hydrostatic::DFSPH_READING,
    );
}

#[test]
fn dfsph_tank_stays_at_rest_when_stepped_to_frames() {
    // Frames every 0.01 s (`flot run --every 0.01`) and frames of 34–37 ms (a
    // window at 28 FPS), past the settling of the first seconds. Full steps
    // then one or two shortened ones to land on each frame kept the tank
    // moving (0.25 m/s at 3 s with 0.01 s frames); equal steps per frame leave
    // it at rest, once each corrects the residual over itself, not over the
    // free step (the window's frames, over 3–10 s: 0.49 → 0.013 m/s).
    for (what, frames) in [
        ("0.01 s", &[0.01][..]),
        ("34–37 ms", &[0.034, 0.037, 0.0355, 0.0362, 0.0341][..]),
    ] {
        let mut s = sim("hydrostatic", &[("solver.method", "\"dfsph\"")]);
        let (mut t, mut fastest) = (0.0, 0.0f64);
        for dt in frames.iter().cycle() {
            t += dt;
            s.advance_to(t).expect("stable");
            if t > 3.0 {
                fastest = fastest.max(s.diagnostics().max_speed);
            }
            if t >= 6.0 {
                break;
            }
        }
        eprintln!("DFSPH tank, frames of {what}: fastest particle over 3–6 s {fastest:.4} m/s");
        assert!(fastest < 0.05, "frames of {what}: {fastest} m/s");
    }
}

/// A resting tank rests whatever the rounding, and its density solve needs
/// no more than its two sweeps a step: the hydrostatic first guess holds it
/// up. With half of the last step's κ as warm start instead, stepped to frames
/// of 0.01 s, ω = 0.80002 and 0.80003 (rounding away from the default's 0.8)
/// moved it in bursts of 0.20 and 0.27 m/s over 3–6 s, and the three took 2.75–3.23
/// iterations at the frames' last steps.
#[test]
fn dfsph_tank_rests_whatever_the_rounding() {
    for omega in ["0.8", "0.80002", "0.80003"] {
        let mut s = sim(
            "hydrostatic",
            &[("solver.method", "\"dfsph\""), ("solver.relaxation", omega)],
        );
        let (mut fastest, mut iterations, mut frames) = (0.0f64, 0u64, 0u64);
        for k in 1..=600 {
            s.advance_to(k as f64 * 0.01).expect("stable");
            let d = s.diagnostics();
            if k > 300 {
                fastest = fastest.max(d.max_speed);
                iterations += d.pressure_iterations;
                frames += 1;
            }
        }
        let per_step = iterations as f64 / frames as f64;
        eprintln!("DFSPH tank at ω = {omega}: {fastest:.4} m/s, {per_step:.2} iterations a step");
        assert!(fastest < 0.05, "ω = {omega}: {fastest} m/s");
        assert!(per_step < 2.2, "ω = {omega}: {per_step} iterations a step");
    }
}

/// A finer tank (Δx = 0.02 m, 50 rows) has a flow pressure of its own that the
/// hydrostatic guess misses; half the last step's correction carries it to the
/// next, and the density solve keeps to its two sweeps a step. From the guess
/// alone, over 2–3 s: 2.71 sweeps a step, 0.039 J of kinetic energy at most
/// (with the correction: 2.00, 0.0093 J).
#[test]
fn dfsph_finer_tank_rests_on_two_sweeps_a_step() {
    let mut s = sim(
        "hydrostatic",
        &[("solver.method", "\"dfsph\""), ("solver.spacing", "0.02")],
    );
    let (mut fastest, mut energy, mut iterations, mut frames) = (0.0f64, 0.0f64, 0u64, 0u64);
    for k in 1..=300 {
        s.advance_to(k as f64 * 0.01).expect("stable");
        let d = s.diagnostics();
        if k > 200 {
            fastest = fastest.max(d.max_speed);
            energy = energy.max(d.kinetic_energy);
            iterations += d.pressure_iterations;
            frames += 1;
        }
    }
    let per_step = iterations as f64 / frames as f64;
    eprintln!(
        "DFSPH tank at Δx = 0.02 m: {fastest:.4} m/s, {energy:.2e} J, {per_step:.2} iterations a step"
    );
    assert!(fastest < 0.1, "{fastest} m/s");
    assert!(energy < 0.02, "{energy} J");
    assert!(per_step < 2.2, "{per_step} iterations a step");
}

/// The Gauss–Seidel sweeps push each neighbour j by Δt(κᵢ/ρᵢ)mᵢ∇ᵢWᵢⱼ, the
/// reaction to particle i's own push: with particles of two masses (blocks of
/// two spacings, pressed into each other), no gravity and the walls out of
/// reach, the momentum stays zero. Pushing j by the gradient weighted with its
/// own mass, as the lists store it, leaves 0.13 of Σ m|v| (this: 9e-9).
#[test]
fn dfsph_sweeps_conserve_momentum_with_two_masses() {
    let mut scene = sim(
        "hydrostatic",
        &[
            ("solver.method", "\"dfsph\""),
            ("solver.spacing", "0.02"),
            ("gravity", "[0.0, 0.0]"),
        ],
    )
    .scene()
    .clone();
    let mut b = scene.blocks[0].clone();
    (b.x, b.y, b.width, b.height, b.spacing) = (0.3, 0.35, 0.2, 0.3, Some(0.03));
    scene.blocks[0].x = 0.49;
    scene.blocks[0].y = 0.35;
    scene.blocks[0].width = 0.2;
    scene.blocks[0].height = 0.3;
    scene.blocks.push(b);
    let mut s = Simulation::new(scene).expect("builds");
    let p = s.particles().expect("particles");
    let (lo, hi) = p
        .mass
        .iter()
        .fold((f32::MAX, 0.0f32), |(l, h), &m| (l.min(m), h.max(m)));
    assert!(hi > 2.0 * lo, "two masses: {lo} and {hi}");
    for _ in 0..10 {
        s.step().expect("stable");
    }
    let p = s.particles().expect("particles");
    let (mut total, mut size) = (glam::DVec2::ZERO, 0.0);
    for (v, &m) in p.velocity.iter().zip(p.mass.iter()) {
        total += v.as_dvec2() * f64::from(m);
        size += f64::from(v.length()) * f64::from(m);
    }
    let h = match &s.scene().solver {
        SolverConfig::Sph(p) => f64::from(p.support_radius()),
        _ => unreachable!("an SPH scene"),
    };
    let near_wall = p.position.iter().any(|x| {
        let x = x.as_dvec2();
        x.min_element() < h || 1.0 - x.x < h || 1.2 - x.y < h
    });
    assert!(!near_wall, "a particle came within h of a wall");
    assert!(size > 1e-3, "the blocks push each other: Σ m|v| = {size}");
    eprintln!(
        "DFSPH, two masses: |Σ m v| / Σ m|v| = {:.2e}",
        total.length() / size
    );
    assert!(
        total.length() < 1e-5 * size,
        "momentum {total} against {size}"
    );
}

/// The relaxation is a real knob: a higher ω reaches the same tolerance in
/// fewer iterations over the same dam break.
#[test]
fn dfsph_relaxation_trades_iterations() {
    let iterations = |omega: &str| {
        let mut s = sim(
            "dam-break",
            &[
                ("solver.method", "\"dfsph\""),
                ("solver.spacing", "0.04"),
                ("solver.relaxation", omega),
            ],
        );
        let mut total = 0;
        while s.time() < 0.3 {
            s.step().expect("stable");
            total += s.solver().iterations_last_step();
        }
        let d = s.diagnostics();
        assert!(
            d.mean_density_error < 0.01,
            "ω = {omega}: {}",
            d.mean_density_error
        );
        total
    };
    let (slow, fast) = (iterations("0.3"), iterations("0.8"));
    eprintln!("DFSPH iterations to 0.3 s: ω = 0.3 {slow}, ω = 0.8 {fast}");
    assert!(fast < slow, "ω = 0.8: {fast} iterations, ω = 0.3: {slow}");
}

/// The tank settles with binned pressure, read as `reading` says, within 5%
/// (L2) of ρg(H − y), density error below 1% and no flow.
fn hydrostatic_tank(sets: &[(&str, &str)], reading: crate::validation::hydrostatic::Reading) {
    let mut s = sim("hydrostatic", sets);
    let depth = s.scene().fluid_height();
    let err = crate::validation::hydrostatic::settled_profile(&mut s, reading)
        .expect("stable")
        .error;
    let d = s.diagnostics();
    assert!(
        d.max_density_error < 0.01,
        "max density error {}",
        d.max_density_error
    );
    let g = 9.81f64;
    eprintln!(
        "hydrostatic {sets:?}: binned pressure L2 error {err:.4}, max density error {:.4}, max speed {:.2e} m/s",
        d.max_density_error, d.max_speed
    );
    assert!(err < 0.05, "hydrostatic pressure L2 error {err}");
    // And the tank is at rest.
    assert!(
        d.max_speed < 0.05 * (g * depth as f64).sqrt(),
        "max speed {}",
        d.max_speed
    );
}

#[test]
fn violent_scene_stays_in_domain_finite_and_conserves_mass() {
    // The seed's random initialisation with a stiff fluid: overlapping particles
    // explode outwards. Nothing may escape, vanish or become non-finite.
    let mut s = sim("random", &[("solver.pressure_coefficient", "5e6")]);
    let n0 = s.diagnostics().particles;
    let m0 = total_mass(&s.particles().expect("particles"));
    let dom = s.scene().domain;
    for k in 1..=20 {
        s.advance_to(0.05 * k as f64).expect("stays stable");
        let p = s.particles().expect("particles");
        assert_eq!(p.len(), n0);
        for (i, x) in p.position.iter().enumerate() {
            assert!(
                x.is_finite() && p.velocity[i].is_finite(),
                "particle {i} non-finite"
            );
            assert!(
                x.x >= 0.0 && x.x <= dom.width && x.y >= 0.0 && x.y <= dom.height,
                "particle {i} left: {x}"
            );
        }
        assert_eq!(total_mass(&p), m0, "mass conserved");
    }
}

/// DFSPH on the seed's random start (particles overlapping up to 148%): the
/// leftover compression is corrected by at most `max_residual_correction` a
/// step. Sampled every 0.05 s: corrected at once (10, the paper's DFSPH), the
/// fastest particle reaches 511 m/s and 26 m/s are left after 3 s; with the
/// default, 15.9 m/s and 0.18 m/s.
#[test]
fn dfsph_relaxes_an_overlapping_start_without_exploding() {
    let run = |cap: &str| {
        let mut s = sim(
            "random",
            &[
                ("solver.method", "\"dfsph\""),
                ("solver.max_residual_correction", cap),
            ],
        );
        let mut peak = 0.0f64;
        for k in 1..=60 {
            s.advance_to(0.05 * k as f64).expect("stable");
            peak = peak.max(s.diagnostics().max_speed);
        }
        let d = s.diagnostics();
        eprintln!(
            "random scene, DFSPH, max_residual_correction {cap}: fastest {peak:.1} m/s over 3 s, {:.2} m/s at 3 s, max density error {:.4}",
            d.max_speed, d.max_density_error
        );
        (peak, d.max_speed, d.max_density_error)
    };
    let (peak, end, error) = run("0.02");
    // Free fall over the box's 15 m reaches 17 m/s.
    assert!(peak < 40.0, "fastest particle {peak} m/s");
    assert!(end < 1.0, "still moving at {end} m/s after 3 s");
    assert!(error < 0.01, "density error {error} after 3 s");
    let (peak_at_once, end_at_once, _) = run("10");
    assert!(
        peak_at_once > 3.0 * peak && end_at_once > 10.0 * end,
        "corrected at once: {peak_at_once} m/s, {end_at_once} m/s after 3 s"
    );
}

/// The neighbour list kept over several steps (`verlet`) must still hold every
/// pair closer than h: on each step that reuses it, every density, from the
/// list, equals the brute-force sum over all particle pairs and wall particles
/// at the same predicted positions. (Letting particles move 2·skin·h before a
/// rebuild, four times the limit, fails this at step 63.)
#[test]
fn neighbour_list_keeps_every_pair_between_rebuilds() {
    // The seed's random initialisation: overlapping particles fly apart, with
    // large relative velocities, then slosh. Checked: the summation density
    // (the fluid list and the walls) and the wall particles' extrapolated
    // pressure (their fluid candidates, and the rest state of the others).
    let scene = Scene::builtin("random").expect("built-in scene");
    let mut s = SphSolver::new(&scene).expect("builds");
    let k = CubicSpline::new(s.params.support_radius());
    let h = k.support();
    let (steps, mut checked, mut walls_pressed) = (1500, 0, 0);
    for step in 0..steps {
        let builds = s.verlet.builds;
        let g = s.gravity_now();
        s.try_step(f64::INFINITY).expect("stable");
        // Steps that rebuilt the list have nothing to prove; every third of the
        // others is checked (brute force is O(n²)).
        if s.verlet.builds != builds || step % 3 != 0 {
            continue;
        }
        let (x, m) = (&s.x_pred, &s.mass);
        let nb = s.boundary.x.len();
        let (bx, bm) = (&s.boundary.x, &s.boundary.lanes.m[..nb]);
        for i in 0..x.len() {
            let mut rho = 0.0f64;
            for (j, &xj) in x.iter().enumerate() {
                let r = (x[i] - xj).length();
                if r < h {
                    rho += (m[j] * k.w(r)) as f64;
                }
            }
            for (b, &xb) in bx.iter().enumerate() {
                let r = (x[i] - xb).length();
                if r < h {
                    rho += (bm[b] * k.w(r)) as f64;
                }
            }
            let err = (s.density[i] as f64 - rho).abs() / rho;
            assert!(
                err < 1e-5,
                "step {step}, particle {i}: list {} against brute force {rho}",
                s.density[i]
            );
        }
        // Adami et al. (2012, eq. 27) over every fluid particle, in f64.
        let p = &s.params;
        let (rho0, b, gamma) = (
            f64::from(p.rest_density),
            f64::from(p.stiffness()),
            f64::from(p.gamma),
        );
        let want: Vec<[f64; 2]> = bx
            .iter()
            .map(|&xb| {
                let (mut sw, mut spw, mut sg) = (0.0f64, 0.0f64, 0.0f64);
                for (j, &xj) in x.iter().enumerate() {
                    let r = (xb - xj).length();
                    if r < h {
                        let w = f64::from(k.w(r));
                        sw += w;
                        spw += f64::from(s.pressure[j]) * w;
                        sg += f64::from(g.dot(xb - xj)) * f64::from(s.density[j]) * w;
                    }
                }
                let pw = if sw > 0.0 {
                    ((spw + sg) / sw).max(0.0)
                } else {
                    0.0
                };
                let rho_b = rho0 * (pw / b + 1.0).powf(1.0 / gamma);
                [pw / (rho_b * rho_b), 1.0 / rho_b]
            })
            .collect();
        let scale = want.iter().map(|w| w[0]).fold(0.0, f64::max);
        for (w, want) in want.iter().enumerate() {
            let got = [
                f64::from(s.boundary.lanes.p_over_rho2[w]),
                f64::from(s.boundary.lanes.inv_rho[w]),
            ];
            assert!(
                (got[0] - want[0]).abs() <= 1e-4 * scale
                    && (got[1] - want[1]).abs() <= 1e-5 * want[1],
                "step {step}, wall particle {w}: p/ρ², 1/ρ {got:?} against brute force {want:?}"
            );
        }
        walls_pressed += usize::from(scale > 0.0);
        checked += 1;
    }
    assert!(checked >= 50, "only {checked} steps reused the list");
    assert!(
        walls_pressed >= 50,
        "only {walls_pressed} steps pressed on a wall"
    );
}

#[test]
fn staged_force_pass_matches_brute_force() {
    // The two-stage force pass (blocks of chunks, padding lanes, the scatter
    // into j) and the wall terms (each near-wall particle's listed wall
    // candidates) against every pair summed in f64, the wall particles' state
    // taken from their lanes. A smoothing ratio of 5 gives about 40 forward
    // neighbours: lists of several blocks of eight chunks.
    let mut scene = Scene::builtin("dam-break").expect("built-in scene");
    scene.set_path("solver.spacing", "0.04").expect("valid");
    scene
        .set_path("solver.smoothing_ratio", "5")
        .expect("valid");
    let mut s = SphSolver::new(&scene).expect("builds");
    for _ in 0..30 {
        s.try_step(f64::INFINITY).expect("stable");
    }
    let p = &s.params;
    let h = f64::from(p.support_radius());
    let k = CubicSpline::new(p.support_radius());
    let l = 0.5 * h;
    let (eta2, nu) = (0.01 * l * l, f64::from(p.viscosity));
    let half_alpha_c_l =
        0.5 * f64::from(p.artificial_viscosity) * f64::from(p.effective_sound_speed()) * l;
    let rec = &s.verlet.rec;
    let (bx, bl) = (&s.boundary.x, &s.boundary.lanes);
    let walls: Vec<Record> = (0..bx.len())
        .map(|b| {
            let (x, y) = (bx[b].x, bx[b].y);
            [
                x,
                y,
                bl.vx[b],
                bl.vy[b],
                bl.inv_rho[b],
                bl.p_over_rho2[b],
                bl.m[b],
                0.0,
            ]
        })
        .collect();
    let f = |r: &Record, k: usize| f64::from(r[k]);
    let (mut checked, mut near_walls, mut longest) = (0, 0, 0);
    for (i, me) in rec.iter().enumerate() {
        let (mut a, mut scale, mut pairs, mut wall_pairs) = ([0.0f64; 2], 0.0f64, 0, 0);
        for (j, nb) in rec.iter().chain(&walls).enumerate() {
            let (dx, dy) = (
                f(me, field::X) - f(nb, field::X),
                f(me, field::Y) - f(nb, field::Y),
            );
            let r2 = dx * dx + dy * dy;
            if j == i || r2 >= h * h {
                continue;
            }
            if j < rec.len() {
                pairs += 1;
            } else {
                wall_pairs += 1;
            }
            let r = r2.sqrt();
            let g = f64::from(k.dw(r as f32)) / r;
            let (vx, vy) = (
                f(me, field::VX) - f(nb, field::VX),
                f(me, field::VY) - f(nb, field::VY),
            );
            let irs = f(me, field::INV_RHO) + f(nb, field::INV_RHO);
            let mu = (vx * dx + vy * dy).min(0.0) / (r2 + eta2);
            let coef = g
                * (f(me, field::P_OVER_RHO2) + f(nb, field::P_OVER_RHO2)
                    - half_alpha_c_l * mu * irs);
            let visc = g * nu * irs * r2 / (r2 + eta2);
            let m = f(nb, field::M);
            let t = [m * (visc * vx - coef * dx), m * (visc * vy - coef * dy)];
            a[0] += t[0];
            a[1] += t[1];
            scale += t[0].abs() + t[1].abs();
        }
        longest = longest.max(pairs);
        let got = s.accel_sums[i];
        for d in 0..2 {
            // The pressure terms of a particle nearly cancel: the tolerance is
            // on the sum of their sizes (a pair missed or counted twice is
            // about 1/pairs of it).
            let err = (f64::from(got[d]) - a[d]).abs();
            assert!(
                err < 1e-4 * scale,
                "particle {i}, component {d}: pass {} against brute force {} (scale {scale})",
                got[d],
                a[d]
            );
        }
        checked += 1;
        near_walls += usize::from(wall_pairs > 0);
    }
    assert!(checked > 100, "only {checked} particles");
    assert!(near_walls > 50, "only {near_walls} particles near a wall");
    assert!(
        longest > 4 * 8 * 2,
        "{longest} neighbours: no list spans two blocks"
    );
}

#[test]
fn dfsph_lists_match_brute_force() {
    // The two-stage list build (the candidates compacted, then the kernel on
    // them in packs, the last one padded) against every pair in f64: the neighbours, their values, density and the factor α, on the
    // random scene's irregular start, with a smoothing ratio of 5 (about 80
    // neighbours, four times the usual) so that the scratch must grow.
    let mut scene = Scene::builtin("random").expect("built-in scene");
    scene.set_path("solver.method", "dfsph").expect("valid");
    scene
        .set_path("solver.smoothing_ratio", "5")
        .expect("valid");
    let mut s = SphSolver::new(&scene).expect("builds");
    let k = CubicSpline::new(s.params.support_radius());
    s.neighbourhood(&k);
    let n = s.x.len();
    let (h, m) = (f64::from(k.support()), &s.lanes.m[..n]);
    let l = 0.5 * h;
    let eta2 = 0.01 * l * l;
    let x: Vec<[f64; 2]> = (0..n)
        .map(|i| [f64::from(s.lanes.x[i]), f64::from(s.lanes.y[i])])
        .collect();
    let nb = s.boundary.x.len();
    let walls: Vec<([f64; 2], f64)> = (0..nb)
        .map(|b| {
            let p = s.boundary.x[b];
            (
                [f64::from(p.x), f64::from(p.y)],
                f64::from(s.boundary.lanes.m[b]),
            )
        })
        .collect();
    // Per pair: j, mW, m∇W (x, y), m(x·∇W)/(r² + η²).
    let values = |xi: [f64; 2], xj: [f64; 2], mj: f64| {
        let (dx, dy) = (xi[0] - xj[0], xi[1] - xj[1]);
        let r2 = dx * dx + dy * dy;
        let r = r2.sqrt();
        let g = if r2 > 1e-12 * h * h {
            mj * f64::from(k.dw(r as f32)) / r
        } else {
            0.0
        };
        (r2 < h * h).then(|| {
            [
                mj * f64::from(k.w(r as f32)),
                g * dx,
                g * dy,
                g * r2 / (r2 + eta2),
            ]
        })
    };
    let mut listed = vec![Vec::new(); n];
    s.lists.map(&mut listed, |i, p, _| {
        let all: Vec<_> = (0..p.j.len())
            .map(|q| (p.j[q], [p.w[q], p.g[2 * q], p.g[2 * q + 1], p.f[q]]))
            .collect();
        // The padding (W = 0: a real pair, closer than h, has W > 0) is
        // zeros, at i itself, and fewer than four pairs up to a multiple of four.
        let (real, pad): (Vec<_>, Vec<_>) = all.into_iter().partition(|e| e.1[0] != 0.0);
        assert_eq!(p.j.len() % 4, 0, "particle {i}: a list of {}", p.j.len());
        assert!(pad.len() < 4, "particle {i}: {} padding pairs", pad.len());
        for e in &pad {
            assert_eq!(*e, (i as u32, [0.0; 4]), "particle {i}: padding");
        }
        real
    });
    let mut most = 0;
    for i in 0..n {
        let mut want: Vec<(u32, [f64; 4])> = (0..n)
            .filter(|&j| j != i)
            .filter_map(|j| values(x[i], x[j], f64::from(m[j])).map(|v| (j as u32, v)))
            .collect();
        let mut got = listed[i].clone();
        got.sort_by_key(|e| e.0);
        want.sort_by_key(|e| e.0);
        most = most.max(got.len());
        let (gj, wj): (Vec<u32>, Vec<u32>) = (
            got.iter().map(|e| e.0).collect(),
            want.iter().map(|e| e.0).collect(),
        );
        assert_eq!(gj, wj, "particle {i}: neighbours");
        let scale = want
            .iter()
            .map(|e| e.1[0].abs() + e.1[1].abs() + e.1[2].abs())
            .fold(0.0, f64::max);
        for (g, w) in got.iter().zip(&want) {
            for c in 0..4 {
                assert!(
                    (f64::from(g.1[c]) - w.1[c]).abs() < 1e-4 * scale,
                    "particle {i}, pair {}, value {c}: {} against {}",
                    g.0,
                    g.1[c],
                    w.1[c]
                );
            }
        }
        // Density and α (Bender & Koschier 2017, eq. 11), walls included.
        let (mut rho, mut grad, mut sq) = (f64::from(m[i]) * f64::from(k.w(0.0)), [0.0f64; 2], 0.0);
        for (_, v) in &want {
            rho += v[0];
            grad = [grad[0] + v[1], grad[1] + v[2]];
            sq += v[1] * v[1] + v[2] * v[2];
        }
        for &(xb, mb) in &walls {
            if let Some(v) = values(x[i], xb, mb) {
                rho += v[0];
                grad = [grad[0] + v[1], grad[1] + v[2]];
            }
        }
        let alpha = rho / (grad[0] * grad[0] + grad[1] * grad[1] + sq);
        let rel = |a: f32, b: f64| (f64::from(a) - b).abs() / b.abs();
        assert!(
            rel(s.density[i], rho) < 1e-5,
            "particle {i}: density {} against {rho}",
            s.density[i]
        );
        assert!(
            rel(s.alpha[i], alpha) < 1e-3,
            "particle {i}: α {} against {alpha}",
            s.alpha[i]
        );
    }
    assert!(most > 60, "at most {most} neighbours");
}

#[test]
fn same_seed_gives_identical_output() {
    let run = || {
        let mut s = sim("random", &[]);
        s.advance_to(0.2).expect("stable");
        let p = s.particles().expect("particles");
        (p.position.to_vec(), p.velocity.to_vec(), p.density.to_vec())
    };
    let a = run();
    let b = run();
    assert!(a == b, "two runs of the same scene differ");
    // Thread count does not change the result either: the pair passes add in an
    // order fixed by the bands, not by the threads.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let c = pool.install(run);
    assert!(a == c, "1-thread run differs");
}

#[test]
fn dfsph_tank_stays_at_rest_through_a_sliver_step() {
    // A step of a few nanoseconds (a caller asking for a time just past the
    // current one) must not correct the whole standing density error within
    // itself: that took velocities ∝ 1/Δt (6e3 m/s here before the fix).
    let mut s = sim("hydrostatic", &[("solver.method", "\"dfsph\"")]);
    s.advance_to(0.5).expect("stable");
    let calm = s.diagnostics().max_speed;
    s.advance_to(0.5 + 3e-9).expect("stable");
    let after = s.diagnostics();
    assert!(
        after.step > 0 && after.time > 0.5,
        "the sliver step was taken"
    );
    for _ in 0..5 {
        s.step().expect("stable");
    }
    let later = s.diagnostics().max_speed;
    eprintln!(
        "max speed: {calm:.3e} before, {:.3e} after the sliver, {later:.3e} five steps on",
        after.max_speed
    );
    let bound = 2.0 * calm.max(0.01);
    assert!(
        after.max_speed < bound,
        "max speed {} after the sliver",
        after.max_speed
    );
    assert!(later < bound, "max speed {later} five steps on");
}

#[test]
fn dfsph_is_identical_across_runs_and_thread_counts() {
    // Its neighbour-list sweeps only gather, each sum in list order.
    let run = || {
        let mut s = sim(
            "dam-break",
            &[("solver.method", "\"dfsph\""), ("solver.spacing", "0.04")],
        );
        s.advance_to(0.3).expect("stable");
        let p = s.particles().expect("particles");
        (
            p.position.to_vec(),
            p.velocity.to_vec(),
            p.pressure.to_vec(),
        )
    };
    let pool = |n| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .expect("pool")
    };
    let a = pool(2).install(run);
    assert!(
        a == pool(2).install(run),
        "two runs of the same scene differ"
    );
    assert!(a == pool(1).install(run), "1-thread run differs");
}

#[test]
fn runaway_is_reported_with_step_and_particle() {
    // A far too large fixed dt with a stiff fluid must be caught, not produce NaN silently.
    let mut s = sim(
        "dam-break",
        &[
            ("solver.fixed_dt", "0.01"),
            ("solver.spacing", "0.05"),
            ("solver.max_density_ratio", "1.1"),
        ],
    );
    let err = (0..200)
        .find_map(|_| s.step().err())
        .expect("instability detected");
    let msg = err.to_string();
    assert!(msg.contains("step") && msg.contains("particle"), "{msg}");
}

#[test]
fn recovery_rolls_back_and_halves_dt() {
    // With continuity density the rollback restores the integrated density too.
    for density in ["\"summation\"", "\"continuity\""] {
        let mut s = sim(
            "dam-break",
            &[
                ("solver.density_method", density),
                ("solver.cfl", "1.0"),
                ("solver.spacing", "0.05"),
                ("solver.recover", "true"),
                ("solver.max_density_ratio", "1.05"),
            ],
        );
        s.advance_to(0.3).expect("recovery keeps the run going");
        assert!(s.diagnostics().max_density_error < 0.05 + 1e-6, "{density}");
    }
}

#[test]
fn dfsph_dam_break_front_matches_martin_moyce_in_far_fewer_steps() {
    // 20%: free-slip walls and no Π, so DFSPH's front runs ahead of the
    // experiment as the converged inviscid one does (17–20% at Δx = 0.04, 0.02,
    // 0.01 m, `flot validate --only dam-break-dfsph`).
    let dfsph = dam_break_front(&[("solver.method", "\"dfsph\"")], 0.20);
    let wcsph = sim("dam-break", &[("solver.spacing", "0.04")])
        .advance_to(0.2)
        .expect("stable");
    let dfsph_02 = sim(
        "dam-break",
        &[("solver.spacing", "0.04"), ("solver.method", "\"dfsph\"")],
    )
    .advance_to(0.2)
    .expect("stable");
    eprintln!("dam break (DFSPH): {dfsph} steps; to t = 0.2 s: WCSPH {wcsph}, DFSPH {dfsph_02}");
    // The point of DFSPH: the step follows the flow speed, not the sound speed.
    assert!(
        dfsph_02 * 5 < wcsph,
        "DFSPH {dfsph_02} steps vs WCSPH {wcsph}"
    );
}

/// A DFSPH column 0.2 m wide and 2 m (200 particles) tall at Δx = 0.01 m, at
/// rest with p = 0, in the dam-break tank, with `sets` applied.
fn tall_column(sets: &[(&str, &str)]) -> Simulation {
    let mut all = vec![("solver.method", "\"dfsph\""), ("solver.spacing", "0.01")];
    all.extend_from_slice(sets);
    let mut scene = sim("dam-break", &all).scene().clone();
    scene.blocks[0].width = 0.2;
    Simulation::new(scene).expect("builds")
}

#[test]
fn dfsph_bounds_the_peak_density_error_of_a_tall_column() {
    // Its compressed bottom rows are too few to lift the mean error over its
    // 0.1% tolerance while the column falls into them. With the mean alone
    // (peak tolerance 1) the full 1 m dam-break column at this Δx fell for 15
    // steps, then the solve could not stop it (6% error, 46 m/s); the peak
    // criterion holds it from the start.
    let peak = |tolerance: &str| {
        let mut s = tall_column(&[("solver.peak_density_tolerance", tolerance)]);
        let mut worst = 0.0f64;
        for _ in 0..16 {
            s.step().expect("stable");
            worst = worst.max(s.diagnostics().max_density_error);
        }
        worst
    };
    let (bounded, mean_only) = (peak("0.0075"), peak("1"));
    eprintln!("tall column, largest density error: {bounded:.4} bounded, {mean_only:.4} mean only");
    // The solve bounds the predicted density; the one summed after the step's
    // advection can read more: 1.25% here with 5 ms steps, 0.75% with the fall
    // bound on the step (`dfsph_fall_dt`).
    assert!(bounded < 0.01, "bounded: {bounded}");
    assert!(
        mean_only > 3.0 * bounded,
        "the mean-only solve: {mean_only}"
    );
}

#[test]
fn dfsph_reports_a_density_solve_cut_off_by_its_cap() {
    // The tall column's first steps need more than three iterations: with a cap
    // of 3 the solve stops short of its tolerances, which is an error naming the
    // knobs, not a compressed column left to run on.
    let mut s = tall_column(&[("solver.max_iterations", "3")]);
    let err = (0..20)
        .find_map(|_| s.step().err())
        .expect("the cut-off solve is reported");
    let msg = err.to_string();
    assert!(
        matches!(err, SimError::NotConverged { iterations: 3, .. })
            && msg.contains("solver.max_iterations")
            && msg.contains("solver.max_dt"),
        "{msg}"
    );
}

/// Runs the dam break at Δx = 0.04 m (the WCSPH run is `flot validate`'s
/// `dam-break-sph`) and checks the surge front against Martin & Moyce (1952)
/// n² = 2 within `tolerance` for T ≤ 2.5; returns the steps taken.
fn dam_break_front(sets: &[(&str, &str)], tolerance: f64) -> u64 {
    let mut all = vec![("solver.spacing", "0.04")];
    all.extend_from_slice(sets);
    let run = crate::validation::dam_break::measure(sim("dam-break", &all), String::new())
        .expect("stable");
    eprintln!(
        "dam break {sets:?}: surge front max relative error {:.4} (T <= 2.5), height {:.4}",
        run.front_error, run.height_error
    );
    assert!(
        run.front_error < tolerance,
        "surge front max relative error {}",
        run.front_error
    );
    // The column behind drains as the experiment's does: DFSPH's wall
    // smoothing of the whole velocity held a film on the back wall (31%).
    assert!(
        run.height_error < 0.10,
        "residual height max relative error {}",
        run.height_error
    );
    run.steps
}

/// The built-in periodic channel at Δx = d/10 with `sets` applied.
fn channel(sets: &[(&str, &str)]) -> Simulation {
    let mut all = vec![("solver.spacing", "1e-4")];
    all.extend_from_slice(sets);
    sim("poiseuille", &all)
}

#[test]
fn periodic_seam_conserves_particles_mass_and_momentum() {
    // A uniform stream, two box widths in 0.2 s, between clamp walls (no wall
    // friction): every pair force is antisymmetric, across the seam too, so the
    // x-momentum stays put while every particle crosses the seam twice.
    let mut s = channel(&[
        ("gravity", "[0.0, 0.0]"),
        ("solver.walls", "\"clamp\""),
        ("solver.sound_speed", "0.1"),
    ]);
    let mut scene = s.scene().clone();
    scene.blocks[0].velocity = [0.01, 0.0];
    s.set_scene(scene).expect("valid");
    s.reset().expect("rebuilds");
    let count = |s: &Simulation| s.particles().expect("particles").len();
    let totals = |s: &Simulation| {
        let p = s.particles().expect("particles");
        let mass: f64 = p.mass.iter().map(|&m| f64::from(m)).sum();
        let mom: f64 = p
            .mass
            .iter()
            .zip(p.velocity)
            .map(|(&m, v)| f64::from(m * v.x))
            .sum();
        (mass, mom)
    };
    let (n0, (m0, p0)) = (count(&s), totals(&s));
    let width = s.scene().domain.width;
    let mut ids_seen = std::collections::BTreeSet::new();
    while s.time() < 0.2 {
        let t = s.time() + 0.02;
        s.advance_to(t).expect("stable");
        let p = s.particles().expect("particles");
        assert_eq!(p.len(), n0);
        assert!(
            p.position.iter().all(|x| (0.0..width).contains(&x.x)),
            "left the box in x"
        );
        ids_seen.clear();
        ids_seen.extend(p.id.iter().copied());
        assert_eq!(ids_seen.len(), n0, "ids stay unique");
    }
    let (m1, p1) = totals(&s);
    assert_eq!(m0, m1, "mass");
    assert!((p1 - p0).abs() < 1e-4 * p0.abs(), "x-momentum {p0} -> {p1}");
}

#[test]
fn periodic_density_is_uniform_across_the_seam() {
    // A lattice filling the channel: with images and periodic wall copies no
    // particle, at the seam or not, misses neighbours.
    let s = channel(&[]);
    let mut s = s;
    s.step().expect("one step");
    let p = s.particles().expect("particles");
    let rho0 = p.rest_density;
    let worst = p
        .density
        .iter()
        .map(|&r| ((r - rho0) / rho0).abs())
        .fold(0.0f32, f32::max);
    assert!(worst < 2e-3, "max |ρ − ρ₀|/ρ₀ = {worst}");
}

#[test]
fn periodic_x_is_validated() {
    let mut s = Scene::builtin("poiseuille").expect("built-in");
    let err = s
        .set_path("solver.method", "\"dfsph\"")
        .expect_err("periodic DFSPH is not supported");
    assert!(err.to_string().contains("solver.periodic_x"), "{err}");
}

#[test]
fn extrapolated_wall_velocity_puts_no_slip_on_the_wall() {
    // Steady Poiseuille flow at Δx = d/10: with wall particles at rest the fluid
    // slips to the wall layers' middle and runs fast; with Adami's extrapolated
    // wall velocity the parabola vanishes at the plates.
    let steady_error = |wall: &str| {
        let mut s = channel(&[("solver.wall_velocity", wall)]);
        s.advance_to(1.0).expect("stable");
        let (f, nu, d) = (1e-4f64, 1e-6f64, 1e-3f64);
        let u_max = f * d * d / (8.0 * nu);
        let p = s.particles().expect("particles");
        p.position
            .iter()
            .zip(p.velocity)
            .map(|(x, v)| {
                let y = f64::from(x.y);
                (f64::from(v.x) - f / (2.0 * nu) * y * (d - y)).abs() / u_max
            })
            .fold(0.0, f64::max)
    };
    let (zero, extrapolated) = (steady_error("\"zero\""), steady_error("\"extrapolated\""));
    assert!(extrapolated < 0.03, "extrapolated: {extrapolated}");
    assert!(
        zero > 3.0 * extrapolated,
        "zero {zero} vs extrapolated {extrapolated}"
    );
}

const CONTINUITY: (&str, &str) = ("solver.density_method", "\"continuity\"");

#[test]
fn continuity_rate_is_minus_rho_times_divergence() {
    // A block expanding as v = ε(x − c), without gravity or walls near: ∇·v = 2ε,
    // so Dρ/Dt = −2ερ inside it. Both density methods start the step from the
    // same summation at x*; continuity then adds dt·Dρ/Dt. The seed's sum of
    // velocities instead of their differences would give +2·Σ (vᵢ)… ≠ −2ερ here.
    let mut scene = Scene::builtin("hydrostatic").expect("built-in scene");
    scene.gravity = [0.0, 0.0];
    let b = &mut scene.blocks[0];
    (b.x, b.y, b.width, b.height) = (0.3, 0.3, 0.4, 0.4);
    scene.set_path("solver.fixed_dt", "1e-5").expect("valid");
    scene.set_path("solver.spacing", "0.01").expect("valid");
    let (eps, dt) = (0.5f32, 1e-5f32);
    let run = |method: &str| {
        let mut sc = scene.clone();
        sc.set_path("solver.density_method", method).expect("valid");
        // Continuity's start raises a summation below ρ₀ to ρ₀ under the
        // clamp; the expanded block is below it.
        sc.set_path("solver.negative_pressure", "\"allow\"")
            .expect("valid");
        let mut s = SphSolver::new(&sc).expect("builds");
        let c = Vec2::new(0.5, 0.5);
        for (x, v) in s.x.iter().zip(s.v.iter_mut()) {
            *v = eps * (*x - c);
        }
        s.try_step(f64::INFINITY).expect("stable");
        let h = s.params.support_radius();
        // Interior: a full kernel neighbourhood of fluid.
        let mut rho: Vec<(u32, f32)> =
            s.id.iter()
                .zip(s.x_pred.iter().zip(&s.density))
                .filter(|(_, (x, _))| (**x - c).abs().max_element() < 0.2 - 1.5 * h)
                .map(|(&id, (_, &r))| (id, r))
                .collect();
        rho.sort_by_key(|&(id, _)| id);
        rho
    };
    let (sum, cont) = (run("\"summation\""), run("\"continuity\""));
    assert!(sum.len() > 100, "{} interior particles", sum.len());
    for ((ia, rs), (ib, rc)) in sum.iter().zip(&cont) {
        assert_eq!(ia, ib);
        let rate = (rc - rs) / dt;
        let expected = -2.0 * eps * rs;
        assert!(
            (rate - expected).abs() < 0.03 * expected.abs(),
            "particle {ia}: Dρ/Dt {rate} kg/m³/s, expected {expected}"
        );
    }
}

#[test]
fn continuity_hydrostatic_tank_matches_rho_g_depth() {
    hydrostatic_tank(&[CONTINUITY], crate::validation::hydrostatic::INSTANT);
}

#[test]
fn continuity_dam_break_front_matches_martin_moyce() {
    // The tolerance of `flot validate`'s quick summation run (see its note).
    dam_break_front(&[CONTINUITY], 0.15);
}

#[test]
fn continuity_is_identical_across_runs_and_thread_counts_and_conserves_mass() {
    let run = || {
        let mut s = sim("dam-break", &[CONTINUITY, ("solver.spacing", "0.04")]);
        s.advance_to(0.2).expect("stable");
        let p = s.particles().expect("particles");
        let m = total_mass(&p);
        (
            p.position.to_vec(),
            p.velocity.to_vec(),
            p.density.to_vec(),
            m,
        )
    };
    let a = run();
    assert!(a == run(), "two runs of the same scene differ");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    assert!(a == pool.install(run), "1-thread run differs");
    let m0 = total_mass(
        &sim("dam-break", &[("solver.spacing", "0.04")])
            .particles()
            .expect("particles"),
    );
    assert_eq!(a.3, m0, "mass conserved");
}

#[test]
fn dfsph_refuses_clamp_walls() {
    // DFSPH needs the wall particles' reaction in its pressure solve: with the
    // clamp alone, the drop scene's density solve ran to its cap at t = 0.07 s.
    let mut s = Scene::builtin("drop").expect("built-in");
    s.set_path("solver.walls", "\"clamp\"")
        .expect("WCSPH takes clamp walls");
    let err = s
        .set_path("solver.method", "\"dfsph\"")
        .expect_err("DFSPH needs wall particles");
    let msg = err.to_string();
    assert!(
        msg.contains("solver.walls") && msg.contains("particles"),
        "{msg}"
    );
}

#[test]
fn continuity_density_is_validated() {
    let mut s = Scene::builtin("dam-break").expect("built-in");
    s.set_path("solver.method", "\"dfsph\"").expect("valid");
    let err = s
        .set_path("solver.density_method", "\"continuity\"")
        .expect_err("DFSPH has its own density");
    assert!(err.to_string().contains("solver.density_method"), "{err}");
    let err = s
        .set_path("solver.density_diffusion", "-0.1")
        .expect_err("negative diffusion");
    assert!(
        err.to_string().contains("solver.density_diffusion"),
        "{err}"
    );
}

#[test]
fn density_diffusion_damps_grid_scale_density_noise() {
    // A block at rest without gravity whose integrated density is given a
    // ±1% checkerboard: the noise δ-SPH is for. After 100 steps, the interior's
    // RMS departure from its mean must fall as δ grows (a wrong sign in the
    // diffusion would grow it instead).
    let noise = |delta: &str| {
        let mut scene = Scene::builtin("hydrostatic").expect("built-in scene");
        scene.gravity = [0.0, 0.0];
        let b = &mut scene.blocks[0];
        (b.x, b.y, b.width, b.height) = (0.3, 0.3, 0.4, 0.4);
        for (p, v) in [
            ("solver.spacing", "0.01"),
            ("solver.fixed_dt", "2e-5"),
            ("solver.density_diffusion", delta),
            // The re-initialisation would reset the checkerboard.
            ("solver.density_reinit", "0"),
            CONTINUITY,
        ] {
            scene.set_path(p, v).expect("valid");
        }
        let mut s = SphSolver::new(&scene).expect("builds");
        s.try_step(f64::INFINITY).expect("stable");
        let dx = s.params.spacing;
        for (x, rho) in s.x.iter().zip(s.density.iter_mut()) {
            let parity = ((x.x / dx).round() + (x.y / dx).round()) as i64 % 2;
            *rho *= if parity == 0 { 1.01 } else { 0.99 };
        }
        let start = interior_rms(&s);
        for _ in 0..100 {
            s.try_step(f64::INFINITY).expect("stable");
        }
        (start, interior_rms(&s))
    };
    let (start, none) = noise("0");
    let (_, some) = noise("0.1");
    let (_, strong) = noise("0.5");
    eprintln!(
        "density noise: start {start:.2e}, after 100 steps δ = 0: {none:.2e}, 0.1: {some:.2e}, 0.5: {strong:.2e}"
    );
    assert!(start > 5e-3, "the checkerboard is there: {start}");
    assert!(some < 0.8 * none, "δ = 0.1: {some} against δ = 0: {none}");
    assert!(
        strong < 0.5 * none,
        "δ = 0.5: {strong} against δ = 0: {none}"
    );
}

/// RMS of ρ/ρ̄ − 1 over the particles farther than 1.5h from the block's edges.
fn interior_rms(s: &SphSolver) -> f64 {
    let h = s.params.support_radius();
    let c = Vec2::new(0.5, 0.5);
    let rho: Vec<f64> =
        s.x.iter()
            .zip(&s.density)
            .filter(|(x, _)| (**x - c).abs().max_element() < 0.2 - 1.5 * h)
            .map(|(_, &r)| f64::from(r))
            .collect();
    let mean = rho.iter().sum::<f64>() / rho.len() as f64;
    (rho.iter().map(|r| (r / mean - 1.0).powi(2)).sum::<f64>() / rho.len() as f64).sqrt()
}

#[test]
fn continuity_runaway_points_to_summation() {
    // The seed's random scene flies apart faster than sound: without its
    // re-initialisation the integrated density drifts up until the check stops
    // it (at step 567), and says what to change.
    let mut s = sim("random", &[CONTINUITY, ("solver.density_reinit", "0")]);
    let err = (0..2000)
        .find_map(|_| s.step().err())
        .expect("runaway detected");
    let msg = err.to_string();
    assert!(msg.contains("solver.density_method"), "{msg}");
    assert!(msg.contains("solver.density_reinit"), "{msg}");
}

#[test]
fn continuity_reinit_keeps_the_random_scene_bounded() {
    // The same scene with the default re-initialisation (every 20 steps) runs
    // past that runaway, in the domain, with its mass, and with a max density
    // error no worse than summation's over the same steps (1.1% here at step
    // 1500; summation 1.3–1.5% around it; both about 0.7% at t = 5 s).
    let mut s = sim("random", &[CONTINUITY]);
    let m0 = total_mass(&s.particles().expect("particles"));
    for _ in 0..1500 {
        s.step().expect("bounded with re-initialisation");
    }
    let p = s.particles().expect("particles");
    assert_eq!(total_mass(&p), m0, "mass conserved");
    let dom = s.scene().domain;
    assert!(
        p.position
            .iter()
            .all(|x| (0.0..=dom.width).contains(&x.x) && (0.0..=dom.height).contains(&x.y)),
        "a particle left the domain"
    );
    let d = s.diagnostics();
    eprintln!(
        "random scene, re-initialised: max density error {:.4} after 1500 steps",
        d.max_density_error
    );
    assert!(
        d.max_density_error < 0.02,
        "max density error {}",
        d.max_density_error
    );
}

#[test]
fn continuity_reinit_returns_a_drifted_density_to_the_summation() {
    // A tank whose integrated density has drifted 3% above its particles'
    // spacing (what a long run accumulates slowly) is brought back by the next
    // re-initialisation; without it the drift stays.
    let run = |reinit: &str, drift: f32| {
        let mut scene = Scene::builtin("hydrostatic").expect("built-in scene");
        for (p, v) in [CONTINUITY, ("solver.density_reinit", reinit)] {
            scene.set_path(p, v).expect("valid");
        }
        let mut s = SphSolver::new(&scene).expect("builds");
        for _ in 0..5 {
            s.try_step(f64::INFINITY).expect("stable");
        }
        for rho in &mut s.density {
            *rho *= 1.0 + drift;
        }
        // Steps 5 to 10: the one that starts at step 10 re-initialises.
        for _ in 5..11 {
            s.try_step(f64::INFINITY).expect("stable");
        }
        s.density.iter().map(|&r| f64::from(r)).sum::<f64>() / s.density.len() as f64
    };
    let (reference, reinit, none) = (run("10", 0.0), run("10", 0.03), run("0", 0.03));
    let (with, without) = (reinit / reference - 1.0, none / reference - 1.0);
    eprintln!("mean density after a 3% drift: re-initialised {with:.2e}, not {without:.2e}");
    assert!(with.abs() < 3e-3, "re-initialised: {with}");
    assert!(without > 0.02, "not re-initialised: {without}");
}

#[test]
fn the_start_shows_its_hydrostatic_pressure_before_any_step() {
    // What is read or written before the first step (frame 0, the app's first
    // picture) is the initial state: a tank at hydrostatic pressure, with its
    // neighbours counted, not p = 0 and ρ₀ everywhere.
    let s = sim("hydrostatic", &[]);
    assert_eq!(s.diagnostics().step, 0);
    let depth = s.scene().fluid_height();
    let view = s.particles().expect("particles");
    let err =
        crate::validation::hydrostatic::binned_pressure(&view, f64::from(depth), 9.81, 0).error;
    // 10%, not the settled tank's 5%: within h of the surface the summation
    // misses neighbours and the clamp gives p = 0 until the fluid settles
    // (7.0% here; p = 0 everywhere would be 100%).
    assert!(err < 0.1, "pressure L2 error at t = 0: {err}");
    let d = s.diagnostics();
    assert!(
        d.neighbours_per_particle > 15.0,
        "{}",
        d.neighbours_per_particle
    );
    assert!(
        d.max_density_error > 1e-3,
        "no hydrostatic compression: {}",
        d.max_density_error
    );
}

/// Froude similarity, the check of unit consistency: the dam break at half
/// size, with every dimensional parameter scaled as a gravity-driven flow
/// requires ([`crate::scene::froude_scaled`]), must give the same
/// nondimensional front Z(T) in the same number of steps. A constant with
/// units hidden in a solver (an absolute length, speed or time) breaks it:
/// with the sound speed left at the full size's, the half-size WCSPH run took
/// 4 085 steps instead of 2 945 and its front moved by 1.7%.
#[test]
fn dam_break_obeys_froude_similarity() {
    let run = |method: &str, s: f32| {
        let mut scene = Scene::builtin("dam-break").expect("built-in");
        scene.set_path("solver.method", method).expect("valid");
        scene.set_path("solver.spacing", "0.04").expect("valid");
        let scene = crate::scene::froude_scaled(&scene, s);
        crate::validation::dam_break::measure(
            Simulation::new(scene).expect("builds"),
            String::new(),
        )
        .expect("stable")
    };
    // Measured: 1.2e-5 (WCSPH, 2 945 steps each) and 3.0e-4 (DFSPH, 227).
    for (method, tolerance) in [("\"wcsph\"", 1e-4), ("\"dfsph\"", 2e-3)] {
        let (full, half) = (run(method, 1.0), run(method, 0.5));
        crate::validation::dam_break::assert_similar(method, &full, &half, tolerance);
    }
}

#[test]
fn a_non_finite_particle_is_reported_by_its_index() {
    // The checks run two particles at a time (the last alone): a bad value in
    // either lane, or in the last particle, is found, the lowest index first,
    // with what was bad.
    let scene = Scene::builtin("hydrostatic").expect("built-in scene");
    let mut s = SphSolver::new(&scene).expect("builds");
    s.try_step(f64::INFINITY).expect("stable");
    let n = s.x.len();
    assert!(
        n % 2 == 1,
        "{n} particles: no lone last particle (pick another scene)"
    );
    let cases: [(&[usize], &str, usize); 5] = [
        (&[6], "velocity", 6),
        (&[7], "velocity", 7),
        (&[n - 1], "velocity", n - 1),
        (&[11, 10], "velocity", 10),
        (&[9], "density", 9),
    ];
    for (bad, field, want) in cases {
        let mut t = s.clone();
        for &i in bad {
            if field == "density" {
                t.density[i] = f32::NAN;
            } else {
                t.v[i].y = f32::NAN;
            }
        }
        match t.walls_and_checks(5, Integrate::Nothing) {
            Err(SimError::NonFinite {
                index, field: got, ..
            }) => assert_eq!((index, got), (want, field), "bad {bad:?}"),
            other => panic!("bad {bad:?}: {other:?}"),
        }
    }
    s.walls_and_checks(5, Integrate::Nothing)
        .expect("the untouched state passes");
}

#[test]
fn wall_candidate_lists_hold_every_pair_in_reach() {
    // The wall lists are built at a build for the steps until the next: each
    // must hold every pair that can come within h before then, those closer
    // than h plus half the skin at the build (each side moves at most half the
    // skin; the walls do not move). Checked at every build over the seed's
    // random scene (particles off any lattice), both ways: each wall
    // particle's fluid candidates and each near-wall particle's wall
    // candidates.
    let scene = Scene::builtin("random").expect("built-in scene");
    let mut s = SphSolver::new(&scene).expect("builds");
    let (mut checked, mut pairs) = (0, 0);
    for _ in 0..400 {
        let builds = s.verlet.builds;
        s.try_step(f64::INFINITY).expect("stable");
        if s.verlet.builds == builds {
            continue;
        }
        let v = &s.verlet;
        let reach = s.params.support_radius() + s.half_skin();
        let (x, bx) = (&s.x_pred, &s.boundary.x);
        for (b, &xb) in bx.iter().enumerate() {
            let listed = &v.wall_j[v.wall_start[b] as usize..v.wall_start[b + 1] as usize];
            for (j, &xj) in x.iter().enumerate() {
                if (xj - xb).length() < reach {
                    pairs += 1;
                    assert!(
                        listed.contains(&(j as u32)),
                        "wall {b}: fluid {j} not listed"
                    );
                    let q = v.near_wall.binary_search(&(j as u32));
                    let q = q.unwrap_or_else(|_| panic!("fluid {j} near wall {b} not near_wall"));
                    let walls = &v.near_j[v.near_start[q] as usize..v.near_start[q + 1] as usize];
                    assert!(
                        walls.contains(&(b as u32)),
                        "fluid {j}: wall {b} not listed"
                    );
                }
            }
        }
        checked += 1;
    }
    assert!(checked >= 3, "only {checked} builds");
    assert!(pairs > 1000, "only {pairs} fluid–wall pairs in reach");
}

//! Dam break against Martin & Moyce (1952), column width a, height 2a (n² = 2).

use super::reference::{martin_moyce_height, martin_moyce_surge};
use super::{
    CaseReport, Fidelity, Metric, Plot, Series, ValidationError, max_relative_error, scene,
};
use crate::sim::{ParticleView, Simulation};

/// Compared up to T = t·√(2g/a) = 2.5, as in the issue; the residual height over
/// the same physical time, τ = T/√2 ≤ 1.77.
const T_MAX: f64 = 2.5;

/// Surge front (m), measured from the wall behind the column at x = 0: the
/// largest x reached by the fluid, the foremost particle's centre plus half a
/// particle spacing (the fluid a particle stands for extends that far; at
/// t = 0 this gives the column's width exactly).
pub fn surge_front(particles: &ParticleView<'_>) -> f32 {
    let tip = particles.position.iter().map(|p| p.x).fold(0.0, f32::max);
    tip + 0.5 * particles.spacing
}

/// Residual column height at the wall behind the column (m): the highest
/// particle within three particle spacings of x = 0, plus half a spacing. (One
/// spacing samples too few particles: wall models keep the first layer about
/// half a spacing off the wall, and the height read from it jitters.)
pub fn residual_height(particles: &ParticleView<'_>) -> f32 {
    let band = 3.0 * particles.spacing;
    let top = particles
        .position
        .iter()
        .filter(|p| p.x < band)
        .map(|p| p.y)
        .fold(0.0, f32::max);
    top + 0.5 * particles.spacing
}

/// One run's curves and errors.
pub(crate) struct Run {
    label: String,
    /// Solver steps taken.
    pub(crate) steps: u64,
    /// (T, Z) at the reference instants.
    pub(crate) front: Vec<[f64; 2]>,
    column: Vec<[f64; 2]>,
    /// Surge front, max relative error.
    pub(crate) front_error: f64,
    /// Residual height, max relative error.
    pub(crate) height_error: f64,
    /// The mean compression error max(ρ/ρ₀ − 1, 0) over the particles, largest
    /// at the sample instants.
    pub(crate) mean_density_error: f64,
    /// The largest single particle's, at the same instants.
    pub(crate) max_density_error: f64,
}

/// For the tests of Froude similarity: two runs of one dam break at two
/// sizes have the same front Z(T) within `tolerance` (relative) and steps
/// within 1%.
#[cfg(test)]
pub(crate) fn assert_similar(what: &str, full: &Run, scaled: &Run, tolerance: f64) {
    let gap = full
        .front
        .iter()
        .zip(&scaled.front)
        .map(|(a, b)| ((a[1] - b[1]) / a[1]).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "{what}: steps {} / {}, front Z(T) largest relative gap {gap:.2e}",
        full.steps, scaled.steps
    );
    assert!(full.front.len() > 5 && full.front.len() == scaled.front.len());
    assert!(
        gap < tolerance,
        "{what}: Z(T) differs by {gap} between sizes"
    );
    assert!(
        full.steps.abs_diff(scaled.steps) * 100 <= full.steps,
        "{what}: {} against {} steps",
        full.steps,
        scaled.steps
    );
}

/// Runs `sim` through the reference times, measuring Z(T) and H(τ).
pub(crate) fn measure(mut sim: Simulation, label: String) -> Result<Run, ValidationError> {
    let a = f64::from(sim.scene().blocks[0].width);
    let g = f64::from(-sim.scene().gravity[1]);
    let t_of_tau = |tau: f64| tau / (g / a).sqrt();
    let t_of_big_t = |big_t: f64| big_t / (2.0 * g / a).sqrt();
    let surge = martin_moyce_surge();
    let height = martin_moyce_height();
    // One pass in time over both tables' sample instants.
    let mut events: Vec<(f64, bool)> = surge
        .points
        .iter()
        .filter(|p| p[0] <= T_MAX)
        .map(|p| (t_of_big_t(p[0]), true))
        .chain(
            height
                .points
                .iter()
                .filter(|p| p[0] <= T_MAX / 2f64.sqrt())
                .map(|p| (t_of_tau(p[0]), false)),
        )
        .collect();
    events.sort_by(|x, y| x.0.total_cmp(&y.0));
    let (mut front, mut column) = (Vec::new(), Vec::new());
    let mut steps = 0;
    let (mut mean_density_error, mut max_density_error) = (0.0f64, 0.0f64);
    for (t, is_front) in events {
        steps += sim.advance_to(t)?;
        let d = sim.diagnostics();
        mean_density_error = mean_density_error.max(d.mean_density_error);
        max_density_error = max_density_error.max(d.max_density_error);
        let p = sim
            .particles()
            .expect("dam-break cases are particle scenes");
        if is_front {
            let z = f64::from(surge_front(&p)) / a;
            front.push([t * (2.0 * g / a).sqrt(), z]);
        } else {
            let h = f64::from(residual_height(&p)) / (2.0 * a);
            column.push([t * (g / a).sqrt(), h]);
        }
    }
    let paired = |sim: &[[f64; 2]], table: &[[f64; 2]]| {
        max_relative_error(sim.iter().zip(table).map(|(s, r)| (s[1], r[1])))
    };
    Ok(Run {
        front_error: paired(&front, &surge.points),
        height_error: paired(&column, &height.points),
        mean_density_error,
        max_density_error,
        label,
        steps,
        front,
        column,
    })
}

/// Builds the metrics and plots of a dam-break case from runs ordered coarse
/// to fine, each with its tolerances; for three runs, adds self-convergence.
/// `density`: the particles carry their own density (SPH; FLIP's carry the rest
/// density), whose errors are then reported too.
fn report<T>(case: &str, runs: &[(Run, &Plan<T>)], density: bool) -> CaseReport {
    let mut metrics = Vec::new();
    for (run, plan) in runs {
        if density {
            metrics.push(
                Metric::new(
                    format!(
                        "density error, mean over the particles, largest at the samples, {}",
                        run.label
                    ),
                    run.mean_density_error,
                    DENSITY_TOLERANCE,
                )
                .with_note(DENSITY_NOTE),
            );
            metrics.push(Metric::new(
                format!(
                    "density error, largest single particle at the samples, {}",
                    run.label
                ),
                run.max_density_error,
                DENSITY_TOLERANCE,
            ));
        }
        metrics.push(
            Metric::new(
                format!(
                    "surge front Z(T), max relative error, {} (T ≤ 2.5)",
                    run.label
                ),
                run.front_error,
                plan.front,
            )
            .with_note(plan.note),
        );
        metrics.push(Metric::new(
            format!(
                "residual height H(τ), max relative error, {} (τ ≤ 1.77)",
                run.label
            ),
            run.height_error,
            plan.height,
        ));
    }
    // Convergence of the discretisation: the front moves less from the middle
    // to the finest resolution than from the coarsest to the middle. (Against
    // the experiment, the error need not fall: the model is inviscid and
    // free-slip, see the README.)
    if let [(coarse, _), (mid, _), (fine, _)] = runs {
        let change = |a: &Run, b: &Run| {
            max_relative_error(a.front.iter().zip(&b.front).map(|(p, q)| (p[1], q[1])))
        };
        metrics.push(Metric::new(
            format!(
                "self-convergence: front change {} → {} over {} → {}",
                mid.label, fine.label, coarse.label, mid.label
            ),
            change(fine, mid) / change(mid, coarse),
            1.0,
        ));
    }
    let surge = martin_moyce_surge();
    let height = martin_moyce_height();
    let curves = |pick: fn(&Run) -> &Vec<[f64; 2]>| -> Vec<Series> {
        runs.iter()
            .map(|(r, _)| {
                Series::simulation(
                    format!("flot, {} ({} steps)", r.label, r.steps),
                    pick(r).clone(),
                )
            })
            .collect()
    };
    let window = |t: &crate::validation::reference::Table, max: f64| -> Vec<[f64; 2]> {
        t.points.iter().copied().filter(|p| p[0] <= max).collect()
    };
    let mut front_series = vec![Series::reference(
        "Martin & Moyce (1952)",
        window(&surge, T_MAX),
    )];
    front_series.extend(curves(|r| &r.front));
    let mut height_series = vec![Series::reference(
        "Martin & Moyce (1952)",
        window(&height, T_MAX / 2f64.sqrt()),
    )];
    height_series.extend(curves(|r| &r.column));
    CaseReport {
        metrics,
        plots: vec![
            Plot {
                name: format!("{case}-front"),
                title: "Dam break, n² = 2: surge front".into(),
                x_label: "T = t·√(2g/a)".into(),
                y_label: "Z = x/a".into(),
                series: front_series,
            },
            Plot {
                name: format!("{case}-height"),
                title: "Dam break, n² = 2: residual column height".into(),
                x_label: "τ = t·√(g/a)".into(),
                y_label: "H = h/(2a)".into(),
                series: height_series,
            },
        ],
    }
}

/// Why the surge-front tolerance is above the 5% target (the rule: a
/// tolerance changes only with a written reason in the report).
const FRONT_NOTE: &str = "the 5% target is not met and the tolerance is 20%. The model is \
inviscid with free-slip walls (SPH's artificial viscosity α = 0.1 vanishes as Δx → 0). WCSPH, \
DFSPH and FLIP all converge (self-convergence below 1) to fronts 15–20% ahead of the experiment \
around T ≈ 1.2–1.6, and run parallel to it after T ≈ 1.6: the gap is \
the model's, not the discretisation's. Outside the model: the gate's opening, which holds back \
the early front (the experiment advances only 0.1 a between T = 0.41 and 0.84), and floor \
friction and surface tension at the experiment's a = 57 mm. Tuning a friction term until the \
number passes would hide that; the error is reported at three resolutions instead. FLIP's \
front also depends on the time step, since its PIC share dissipates once per step: shorter \
steps slow it (100 cells: 12.5% at max_dt = 2 ms, 7.5% at 0.5 ms), while pure FLIP, which \
converges in the step, stays 16–17% ahead (docs/flip-notes.md).";

/// DFSPH's quick run's reason.
const DFSPH_QUICK_FRONT_NOTE: &str = "coarse run for CI, tolerance 20%: see the full case's \
note on the 5% target. DFSPH has no Π to dissipate at the coarse resolution (its XSPH smoothing \
and laminar viscosity do little), so its coarse front already runs as far ahead as the converged \
one (17–20% at Δx = 0.04, 0.02 and 0.01 m).";

/// The quick run's reason.
const QUICK_FRONT_NOTE: &str = "coarse run for CI, tolerance 15%: see the full case's note \
on the 5% target; the coarse front is slowed by numerical dissipation and sits nearer the \
experiment than the converged one.";

/// The density errors' tolerance, mean and single particle.
const DENSITY_TOLERANCE: f64 = 0.01;

/// What the density errors are.
const DENSITY_NOTE: &str = "compression max(ρ/ρ₀ − 1, 0), as the diagnostics report it (free-surface \
particles under-read by construction); at the instants of the front and height samples, T ≤ 2.5. \
The 1% target is issue 7's for DFSPH and the usual one of weakly compressible SPH (Monaghan 1994, \
c = 10 v_max).";

/// Tolerances and notes of one resolution.
struct Plan<T> {
    resolution: T,
    front: f64,
    height: f64,
    note: &'static str,
}

const fn plan<T>(resolution: T, front: f64, note: &'static str) -> Plan<T> {
    Plan {
        resolution,
        front,
        height: 0.10,
        note,
    }
}

/// SPH: Δx = 0.04 m quick; 0.04, 0.02, 0.01 m full.
pub(super) fn sph(fidelity: Fidelity) -> Result<CaseReport, ValidationError> {
    sph_with(
        fidelity,
        "dam-break-sph",
        &[],
        plan(0.04, 0.15, QUICK_FRONT_NOTE),
    )
}

/// WCSPH with continuity density, at the same resolutions and tolerances.
pub(super) fn sph_continuity(fidelity: Fidelity) -> Result<CaseReport, ValidationError> {
    sph_with(
        fidelity,
        "dam-break-sph-continuity",
        &[("solver.density_method", "\"continuity\"".into())],
        plan(0.04, 0.15, QUICK_FRONT_NOTE),
    )
}

/// DFSPH, at the same resolutions and tolerances but the quick front's.
pub(super) fn dfsph(fidelity: Fidelity) -> Result<CaseReport, ValidationError> {
    sph_with(
        fidelity,
        "dam-break-dfsph",
        &[("solver.method", "\"dfsph\"".into())],
        plan(0.04, 0.20, DFSPH_QUICK_FRONT_NOTE),
    )
}

/// The SPH case `name` with the overrides `sets` and the plan of its quick run.
fn sph_with(
    fidelity: Fidelity,
    name: &str,
    sets: &[(&str, String)],
    quick: Plan<f32>,
) -> Result<CaseReport, ValidationError> {
    let plans: &[Plan<f32>] = match fidelity {
        Fidelity::Quick => std::slice::from_ref(&quick),
        Fidelity::Full => &[
            plan(0.04, 0.20, FRONT_NOTE),
            plan(0.02, 0.20, FRONT_NOTE),
            plan(0.01, 0.20, FRONT_NOTE),
        ],
    };
    let mut runs = Vec::new();
    for p in plans {
        let dx = p.resolution;
        let mut all = vec![("solver.spacing", format!("{dx}"))];
        all.extend_from_slice(sets);
        let s = scene("dam-break", &all)?;
        runs.push((measure(Simulation::new(s)?, format!("Δx = {dx} m"))?, p));
    }
    Ok(report(name, &runs, true))
}

/// FLIP: 60 cells across the 5 m tank quick; 60, 100, 160 full.
pub(super) fn flip(fidelity: Fidelity) -> Result<CaseReport, ValidationError> {
    let plans: &[Plan<u32>] = match fidelity {
        Fidelity::Quick => &[plan(60, 0.15, QUICK_FRONT_NOTE)],
        Fidelity::Full => &[
            plan(60, 0.20, FRONT_NOTE),
            plan(100, 0.20, FRONT_NOTE),
            plan(160, 0.20, FRONT_NOTE),
        ],
    };
    let mut runs = Vec::new();
    for p in plans {
        let n = p.resolution;
        let s = scene("dam-break-flip", &[("solver.resolution", n.to_string())])?;
        runs.push((measure(Simulation::new(s)?, format!("{n} cells"))?, p));
    }
    Ok(report("dam-break-flip", &runs, false))
}

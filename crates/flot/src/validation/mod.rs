//! Validation cases: flot against published experiments and analytic solutions.
//!
//! Each [`Case`] runs one or more simulations at a [`Fidelity`] and returns a
//! [`CaseReport`]: metrics with their tolerances (every metric is an error, it
//! passes when `value ≤ tolerance`) and plots as plain data series. The core
//! knows nothing of files or images: `flot validate` writes the report and draws
//! the plots, the app overlays the same reference data live, and the tests run
//! the quick cases.
//!
//! The reference data live in `validation/` at the repository root, each file
//! with its source in a header comment; see [`reference`].

pub(crate) mod cavity;
pub(crate) mod dam_break;
pub(crate) mod hydrostatic;
mod poiseuille;
pub mod reference;
mod taylor_green;

pub use dam_break::{residual_height, surge_front};

use crate::error::{SceneError, SimError};
use crate::scene::Scene;

/// How thoroughly a case is run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fidelity {
    /// Coarse resolutions for CI (seconds per case), with their own documented tolerances.
    Quick,
    /// The resolutions and targets of the validation report (minutes per case).
    Full,
}

/// One measured error and the tolerance it must stay under.
#[derive(Debug, Clone, PartialEq)]
pub struct Metric {
    /// What is measured, e.g. "surge front Z(T), max relative error, Δx = 0.02 m".
    pub name: String,
    /// The measured error.
    pub value: f64,
    /// The largest value that passes.
    pub tolerance: f64,
    /// Why the tolerance differs from the target, where it does.
    pub note: Option<String>,
}

impl Metric {
    /// A metric without a note.
    pub fn new(name: impl Into<String>, value: f64, tolerance: f64) -> Self {
        Metric {
            name: name.into(),
            value,
            tolerance,
            note: None,
        }
    }

    /// The same metric with the reason for its tolerance.
    pub fn with_note(mut self, note: impl Into<String>) -> Self {
        self.note = Some(note.into());
        self
    }

    /// Whether the error is finite and within tolerance.
    pub fn passed(&self) -> bool {
        self.value.is_finite() && self.value <= self.tolerance
    }
}

/// How a series is drawn: reference data as markers, simulations as lines.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeriesKind {
    /// Published or analytic data.
    Reference,
    /// flot's result.
    Simulation,
}

/// A labelled list of (x, y) points.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// How to draw it.
    pub kind: SeriesKind,
    /// The points, in drawing order.
    pub points: Vec<[f64; 2]>,
}

impl Series {
    /// A reference series.
    pub fn reference(label: impl Into<String>, points: Vec<[f64; 2]>) -> Self {
        Series {
            label: label.into(),
            kind: SeriesKind::Reference,
            points,
        }
    }

    /// A simulation series.
    pub fn simulation(label: impl Into<String>, points: Vec<[f64; 2]>) -> Self {
        Series {
            label: label.into(),
            kind: SeriesKind::Simulation,
            points,
        }
    }
}

/// One figure: simulation overlaid on reference.
#[derive(Debug, Clone, PartialEq)]
pub struct Plot {
    /// File stem and caption, e.g. "dam-break-sph-front".
    pub name: String,
    /// Title drawn above the plot.
    pub title: String,
    /// Horizontal axis label.
    pub x_label: String,
    /// Vertical axis label.
    pub y_label: String,
    /// The series drawn.
    pub series: Vec<Series>,
}

/// What a case measured.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CaseReport {
    /// Errors and tolerances.
    pub metrics: Vec<Metric>,
    /// Figures.
    pub plots: Vec<Plot>,
}

impl CaseReport {
    /// Whether every metric passed.
    pub fn passed(&self) -> bool {
        !self.metrics.is_empty() && self.metrics.iter().all(Metric::passed)
    }
}

/// Why a case could not produce a report.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ValidationError {
    /// The case's scene did not build.
    #[error("scene: {0}")]
    Scene(#[from] SceneError),
    /// The simulation went unstable.
    #[error("simulation: {0}")]
    Sim(#[from] SimError),
}

/// A validation case.
#[derive(Debug, Clone, Copy)]
pub struct Case {
    /// Short name used by `--only`, e.g. "dam-break-sph".
    pub name: &'static str,
    /// Solver family and method, e.g. "SPH (WCSPH)".
    pub solver: &'static str,
    /// The built-in scene the case starts from.
    pub scene: &'static str,
    /// One line: what is compared with what.
    pub description: &'static str,
    /// Runs the case.
    pub run: fn(Fidelity) -> Result<CaseReport, ValidationError>,
}

/// Every validation case, in report order.
pub fn cases() -> &'static [Case] {
    &[
        Case {
            name: "hydrostatic-sph",
            solver: "SPH (WCSPH)",
            scene: "hydrostatic",
            description: "still tank: binned pressure vs ρg(H − y), L2 relative error",
            run: hydrostatic::sph,
        },
        Case {
            name: "hydrostatic-dfsph",
            solver: "SPH (DFSPH)",
            scene: "hydrostatic",
            description: "still tank: binned pressure (0.1 s average) vs ρg(H − y), L2 relative error",
            run: hydrostatic::dfsph,
        },
        Case {
            name: "hydrostatic-flip",
            solver: "FLIP",
            scene: "hydrostatic",
            description: "still tank: binned pressure vs ρg(H − y), L2 relative error",
            run: hydrostatic::flip,
        },
        Case {
            name: "dam-break-sph",
            solver: "SPH (WCSPH)",
            scene: "dam-break",
            description: "Martin & Moyce (1952) n² = 2: surge front Z(T) and residual height H(τ)",
            run: dam_break::sph,
        },
        Case {
            name: "dam-break-sph-continuity",
            solver: "SPH (WCSPH, continuity density)",
            scene: "dam-break",
            description: "Martin & Moyce (1952) n² = 2: surge front Z(T) and residual height H(τ)",
            run: dam_break::sph_continuity,
        },
        Case {
            name: "dam-break-dfsph",
            solver: "SPH (DFSPH)",
            scene: "dam-break",
            description: "Martin & Moyce (1952) n² = 2: surge front Z(T) and residual height H(τ)",
            run: dam_break::dfsph,
        },
        Case {
            name: "dam-break-flip",
            solver: "FLIP",
            scene: "dam-break-flip",
            description: "Martin & Moyce (1952) n² = 2: surge front Z(T) and residual height H(τ)",
            run: dam_break::flip,
        },
        Case {
            name: "lid-cavity",
            solver: "grid (MAC, PCG)",
            scene: "lid-cavity",
            description: "Re = 100: centreline u(y) and v(x) vs Ghia, Ghia & Shin (1982), max abs error",
            run: cavity::run,
        },
        Case {
            name: "taylor-green",
            solver: "grid (MAC, PCG)",
            scene: "taylor-green",
            description: "periodic Taylor–Green vortex: kinetic-energy decay rate vs E₀e^(−16π²νt)",
            run: taylor_green::run,
        },
        Case {
            name: "poiseuille",
            solver: "SPH (WCSPH)",
            scene: "poiseuille",
            description: "start-up Poiseuille flow: u(y, t) vs the series of Morris, Fox & Zhu (1997), max error / u_max",
            run: poiseuille::run,
        },
    ]
}

/// The case called `name`, or an error listing the available names.
pub fn case(name: &str) -> Result<&'static Case, String> {
    cases().iter().find(|c| c.name == name).ok_or_else(|| {
        let names: Vec<_> = cases().iter().map(|c| c.name).collect();
        format!("unknown case `{name}`; cases: {}", names.join(", "))
    })
}

/// A built-in scene with `path = value` overrides applied.
fn scene(name: &str, sets: &[(&str, String)]) -> Result<Scene, SceneError> {
    let mut s = Scene::builtin(name)?;
    for (path, value) in sets {
        s.set_path(path, value)?;
    }
    s.checked()
}

/// The error at the finest over the coarsest of (cells across, error) runs, in
/// plan order, as a metric that passes when the error fell; none for one run.
fn convergence(errors: &[(u32, f64)], what: &str) -> Option<Metric> {
    match (errors.first(), errors.last()) {
        (Some(&(n0, e0)), Some(&(n1, e1))) if errors.len() > 1 => Some(Metric::new(
            format!("convergence: {what} {n1}² / {n0}²"),
            e1 / e0,
            1.0,
        )),
        _ => None,
    }
}

/// Largest relative error |sim − ref| / |ref| over paired values.
fn max_relative_error(pairs: impl IntoIterator<Item = (f64, f64)>) -> f64 {
    pairs
        .into_iter()
        .map(|(sim, reference)| (sim - reference).abs() / reference.abs())
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests;

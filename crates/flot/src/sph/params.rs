//! Parameters of the SPH solver, with their schema.

use crate::error::SceneError;
use crate::kernels::KernelKind;
use crate::params::{ParamSpec, join, validate_all};
use serde::{Deserialize, Serialize};

/// Which SPH pressure solver runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SphMethod {
    /// Weakly compressible SPH with the Tait equation (Monaghan 1994; Becker & Teschner 2007).
    #[default]
    Wcsph,
    /// Divergence-free SPH (Bender & Koschier 2015, 2017): incompressible, with a
    /// constant-density and a divergence-free solve each step, so the time step
    /// follows the flow speed, not the sound speed.
    Dfsph,
}

impl SphMethod {
    /// The default Courant number. DFSPH takes 0.4, as Bender & Koschier
    /// (2017) do: its steps are bounded by the flow speed, and a longer step
    /// costs pressure iterations rather than stability (the 10k dam break to
    /// 0.5 s: 499 steps at 0.3, 397 at 0.4, the largest density error 0.42%
    /// and 0.37%; `flot validate`'s dam-break-dfsph fronts within 0.1% of
    /// each other).
    pub fn default_cfl(self) -> f32 {
        match self {
            SphMethod::Wcsph => 0.3,
            SphMethod::Dfsph => 0.4,
        }
    }
}

/// How WCSPH gets each particle's density.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DensityMethod {
    /// ρᵢ = Σⱼ mⱼWᵢⱼ every step, in a pass of its own (the seed's; Monaghan
    /// 1992): exact mass–density consistency, but deficient at a free surface.
    #[default]
    Summation,
    /// The continuity equation Dρᵢ/Dt = ρᵢ Σⱼ Vⱼ vᵢⱼ·∇ᵢWᵢⱼ (Colagrossi &
    /// Landrini 2003), integrated in time and summed in the force pass (one
    /// pair pass per step instead of two, but on re-initialisation steps),
    /// with δ-SPH density diffusion against its pressure noise (Molteni &
    /// Colagrossi 2009; see `density_diffusion`), as DualSPHysics does, and
    /// re-initialised from the summation every `density_reinit` steps. WCSPH
    /// only. Without the re-initialisation it drifts: slowly over a long run,
    /// and in flows near or beyond the sound speed (the seed's random scene)
    /// until the run stops with a runaway-density error.
    Continuity,
}

/// What to do with negative Tait pressure (tension) where ρ < ρ₀.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum NegativePressure {
    /// p = max(p, 0): no tension, so free surfaces do not clump (the seed's intent:
    /// "ce modèle évite les pressions négatives", which the formula alone does not do).
    #[default]
    Clamp,
    /// Keep negative pressure (tension; needs a well-resolved surface).
    Allow,
}

/// How the domain walls act on the fluid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum WallMode {
    /// Layers of fixed boundary particles outside the box that contribute density and
    /// mirrored pressure (Akinci et al. 2012, eqs. 5 and 10), plus the damped clamp as a
    /// last guard. Passes the hydrostatic test; the default.
    #[default]
    Particles,
    /// The seed's damped clamp-and-reflect only: density is deficient near walls.
    Clamp,
}

/// SPH solver parameters. Every numeric field has a schema entry in
/// [`SphParams::specs`] giving its unit, range and documentation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SphParams {
    /// Pressure solver. Default `wcsph`.
    pub method: SphMethod,
    /// Smoothing kernel. Default `cubic-spline`.
    pub kernel: KernelKind,
    /// Initial particle spacing Δx (m), 1e-5 ..= 10. Default 0.02.
    pub spacing: f32,
    /// Kernel support radius h over Δx, 1.2 ..= 5. Default 2.5 (≈ 20 neighbours).
    pub smoothing_ratio: f32,
    /// Rest density ρ₀ (kg/m³), 1 ..= 1e5. Default 1000.
    pub rest_density: f32,
    /// Numerical sound speed c (m/s), 1e-4 ..= 1e4; Tait B = ρ₀c²/γ.
    /// Default: 10·√(2gH), H the highest fluid block top (Monaghan 1994),
    /// written into the scene when it is loaded; while it is still that value
    /// it follows later `--set` edits of gravity and of the blocks
    /// ([`crate::scene::Scene::set_path`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sound_speed: Option<f32>,
    /// The seed's "pressure coefficient" k (Pa), 1e-3 ..= 1e12: when set, B = k
    /// and the sound speed is derived from it, √(γk/ρ₀). Default unset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pressure_coefficient: Option<f32>,
    /// Tait exponent γ, 1 ..= 10. Default 7.
    pub gamma: f32,
    /// Kinematic viscosity ν (m²/s), 0 ..= 100, Morris et al. 1997 laminar term.
    /// Default 1e-6 (water).
    pub viscosity: f32,
    /// Monaghan artificial viscosity α, 0 ..= 2. Default 0.02.
    pub artificial_viscosity: f32,
    /// Treatment of negative pressure. Default `clamp`.
    pub negative_pressure: NegativePressure,
    /// WCSPH: how density is found, summed or integrated. Default `summation`.
    pub density_method: DensityMethod,
    /// WCSPH with `density_method = "continuity"`: δ of the δ-SPH density diffusion
    /// 2δℓc Σⱼ (ρⱼ − ρᵢ)(xⱼᵢ·∇ᵢWᵢⱼ)/rᵢⱼ² Vⱼ (Molteni & Colagrossi 2009; ℓ = h/2),
    /// 0 ..= 1; 0 turns it off. Default 0.1 (their value).
    pub density_diffusion: f32,
    /// WCSPH with `density_method = "continuity"`: steps between
    /// re-initialisations of the integrated density from the summation (raised
    /// to ρ₀ where pressure is clamped; Colagrossi & Landrini 2003 periodically
    /// re-initialise theirs with a moving-least-squares interpolant), 0 ..=
    /// 100000; 0 never. Without it the integrated density drifts away from the
    /// particles' spacing over a long run, and runs away in flows beyond the
    /// sound speed. Default 20.
    pub density_reinit: u32,
    /// Wall model. Default `particles`; DFSPH takes `particles` only.
    pub walls: WallMode,
    /// Fraction of the normal velocity kept when a particle bounces off a wall, 0 ..= 1.
    /// Default 0.5.
    pub collision_damping: f32,
    /// Courant number on Δx/(c + |v|max), 0.01 ..= 1. Default unset, filled
    /// when the scene is checked with the method's: 0.3 for WCSPH, 0.4 for
    /// DFSPH (Bender & Koschier 2017's value; see [`SphParams::courant`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cfl: Option<f32>,
    /// Fixed time step (s), 1e-7 ..= 0.1; unset: adaptive. Default unset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fixed_dt: Option<f32>,
    /// Largest adaptive time step (s), 1e-7 ..= 0.1. Default 0.005. DFSPH's
    /// step is also bounded by the fall under the largest non-pressure
    /// acceleration a, ½√(ε Δx / a) with ε = `peak_density_tolerance` (under
    /// gravity alone and the default ε: 0.98 ms at Δx = 0.005 m, 2.8 ms at
    /// 0.04 m, this cap from Δx = 0.13 m).
    pub max_dt: f32,
    /// ρ/ρ₀ above which the run is declared unstable, 1.01 ..= 1000. Default 5.
    pub max_density_ratio: f32,
    /// On instability, roll back to the last good state and halve dt. Default false.
    pub recover: bool,
    /// Time over which gravity is smoothly ramped from 0 to its full value (s),
    /// 0 ..= 100; 0 = full gravity at once. A quasi-static start removes the
    /// acoustic sloshing of a tank initialised at ρ₀ (Adami et al. 2012, sec. 4.1).
    /// Default 0.
    pub gravity_ramp: f32,
    /// DFSPH: mean density error the constant-density solve iterates down to,
    /// as a fraction of ρ₀, 1e-6 ..= 0.1. Default 1e-3 (0.1%).
    pub density_tolerance: f32,
    /// DFSPH: largest single-particle density error (fraction of ρ₀) the
    /// constant-density solve also iterates down to, 1e-4 ..= 1. Default 0.0075:
    /// the mean alone let a tall column fall through its bottom rows (see
    /// `sph::dfsph`); with 0.75% the dam break's largest error stays under 1%
    /// at Δx = 0.04, 0.02 and 0.01 m while the front runs (T ≤ 2.5; single
    /// particles reach 3% later, in the breaking waves). 1 leaves the mean
    /// alone, as in the paper. It also sets DFSPH's bound on the step (see
    /// `max_dt`): a step's fall moves a particle by a quarter of ε·Δx at most.
    pub peak_density_tolerance: f32,
    /// DFSPH: mean |Dρ/Dt|·dt/ρ₀ the divergence-free solve iterates down to,
    /// 1e-6 ..= 0.1. Default 1e-3.
    pub divergence_tolerance: f32,
    /// DFSPH: most iterations of each solve per step, 1 ..= 10000. Default 1000:
    /// a column at rest with p = 0 needs more than 100 to carry its weight to
    /// the floor in its first steps at Δx = 0.01 m (the dam break's front then
    /// ran 23% ahead of Martin & Moyce instead of 20%); most later steps take 2–14.
    pub max_iterations: u32,
    /// DFSPH: relaxation ω of both solves' Gauss–Seidel updates,
    /// κ = ω·e·α/Δt², 0.1 ..= 1. Default 0.8. With the density solve's
    /// hydrostatic first guess, ω hardly changes the iterations (dam break,
    /// 10k, 397 steps: 3.5 a step at 0.8, 3.6 at 0.9 and 1), and the resting
    /// tank stays at rest at ω = 0.7–0.9 (fastest particle over 3–6 s
    /// 0.018–0.034 m/s at Δx = 0.04 and 0.03 m; 0.035–0.042 at 0.02 m up to
    /// ω = 0.8, 0.056 at 0.9). With the last step's κ as warm start, 0.9 and 1
    /// moved it in bursts, and at 0.75–0.8 rounding decided whether a burst
    /// came (docs/sph-perf-notes.md, 2026-12-23 night and 2026-12-24).
    pub relaxation: f32,
    /// DFSPH: largest part of a particle's density error left by earlier
    /// steps (ρ − ρ₀, a fraction of ρ₀) that one step's density solve
    /// corrects, 1e-3 ..= 10; the rest waits for the next steps. Default 0.02:
    /// above what a converged step leaves (`peak_density_tolerance`), so that
    /// only overlapping starts, pours and splashes meet it. Corrected at once
    /// (10, as in the paper), the seed's random scene (up to 148% compressed
    /// where particles overlap) was thrown apart at 1.9 km/s and still moved
    /// at 27 m/s after 3 s; with 0.02, at up to 26 m/s (free fall over its
    /// 15 m reaches 17 m/s), 0.18 m/s after 3 s.
    pub max_residual_correction: f32,
    /// Periodic in x: a particle leaving through x = width re-enters at x = 0, and
    /// particles interact across that seam; wall particles line the floor and the
    /// ceiling only. WCSPH only. Default false.
    pub periodic_x: bool,
    /// Velocity of the wall particles in the viscous terms. Default `zero`.
    pub wall_velocity: WallVelocity,
    /// WCSPH: skin of the neighbour list, as a fraction of h, 0 ..= 1: the list
    /// holds the pairs closer than h(1 + skin) and is rebuilt (with the sort by
    /// cell) only once a particle has moved skin·h/2 since the last build; 0
    /// rebuilds it every step. Default 0.1.
    pub neighbour_skin: f32,
}

/// The velocity wall particles carry into the viscous terms (laminar and Π).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum WallVelocity {
    /// The wall's own velocity, zero: the no-slip point sits inside the wall layers.
    #[default]
    Zero,
    /// Adami, Hu & Adams (2012, eqs. 22–23): v_b = 2v_w − ṽ_b with ṽ_b the Shepard
    /// average of the fluid velocity around b, so that the velocity extrapolates to
    /// v_w on the wall surface (no slip where the wall is).
    Extrapolated,
}

impl Default for SphParams {
    fn default() -> Self {
        SphParams {
            method: SphMethod::Wcsph,
            kernel: KernelKind::CubicSpline,
            spacing: 0.02,
            smoothing_ratio: 2.5,
            rest_density: 1000.0,
            sound_speed: None,
            pressure_coefficient: None,
            gamma: 7.0,
            viscosity: 1e-6,
            artificial_viscosity: 0.02,
            negative_pressure: NegativePressure::Clamp,
            density_method: DensityMethod::Summation,
            density_diffusion: 0.1,
            density_reinit: 20,
            walls: WallMode::Particles,
            collision_damping: 0.5,
            cfl: None,
            fixed_dt: None,
            max_dt: 0.005,
            max_density_ratio: 5.0,
            recover: false,
            gravity_ramp: 0.0,
            density_tolerance: 1e-3,
            peak_density_tolerance: 0.0075,
            max_iterations: 1000,
            divergence_tolerance: 1e-3,
            relaxation: 0.8,
            max_residual_correction: 0.02,
            periodic_x: false,
            wall_velocity: WallVelocity::Zero,
            neighbour_skin: 0.1,
        }
    }
}

impl SphParams {
    /// Schema of every numeric parameter.
    pub fn specs() -> &'static [ParamSpec<SphParams>] {
        use crate::param;
        static S: [ParamSpec<SphParams>; 23] = [
            param!(
                SphParams,
                spacing,
                "particle spacing Δx",
                "m",
                1e-5,
                10.0,
                "Initial distance between particles; sets particle mass and, with the smoothing ratio, h.",
                log
            ),
            param!(
                SphParams,
                smoothing_ratio,
                "smoothing radius h/Δx",
                "",
                1.2,
                5.0,
                "Kernel support radius over particle spacing; 2.5 gives about 20 neighbours."
            ),
            param!(
                SphParams,
                rest_density,
                "rest density ρ₀",
                "kg/m³",
                1.0,
                1e5,
                "Density of the fluid at rest.",
                log
            ),
            param!(
                SphParams,
                sound_speed,
                "sound speed c",
                "m/s",
                1e-4,
                1e4,
                "Numerical sound speed; stiffness B = ρ₀c²/γ. Ten times the fastest flow keeps density errors near 1%.",
                opt
            ),
            param!(
                SphParams,
                pressure_coefficient,
                "pressure coefficient k",
                "Pa",
                1e-3,
                1e12,
                "The seed's stiffness: B = k when set (overrides the sound speed).",
                opt
            ),
            param!(
                SphParams,
                gamma,
                "Tait exponent γ",
                "",
                1.0,
                10.0,
                "Exponent of the Tait equation p = B((ρ/ρ₀)^γ − 1)."
            ),
            param!(
                SphParams,
                viscosity,
                "viscosity ν",
                "m²/s",
                0.0,
                100.0,
                "Kinematic viscosity (Morris et al. 1997 laminar term); water is 1e-6."
            ),
            param!(
                SphParams,
                artificial_viscosity,
                "artificial viscosity α",
                "",
                0.0,
                2.0,
                "Monaghan (1992) artificial viscosity; damps noise, 0.01–0.1 typical."
            ),
            param!(
                SphParams,
                density_diffusion,
                "continuity: diffusion δ",
                "",
                0.0,
                1.0,
                "WCSPH, continuity density: δ-SPH diffusion of density (Molteni & Colagrossi 2009) against pressure noise; 0.1 typical, 0 off."
            ),
            param!(
                SphParams,
                density_reinit,
                "continuity: re-init every",
                "steps",
                0.0,
                100000.0,
                "WCSPH, continuity density: steps between re-initialisations from the summation, against drift; 0 never.",
                int
            ),
            param!(
                SphParams,
                collision_damping,
                "collision damping",
                "",
                0.0,
                1.0,
                "Fraction of the normal velocity kept when bouncing off a wall."
            ),
            crate::params::ParamSpec {
                log: false,
                ..param!(
                    SphParams,
                    cfl,
                    "CFL number",
                    "",
                    0.01,
                    1.0,
                    "Time step = CFL·Δx/(c + |v|max), also bounded by viscous and force limits. Default 0.3 (WCSPH), 0.4 (DFSPH).",
                    opt
                )
            },
            param!(
                SphParams,
                fixed_dt,
                "fixed dt",
                "s",
                1e-7,
                0.1,
                "Fixed time step instead of the adaptive one.",
                opt
            ),
            param!(
                SphParams,
                neighbour_skin,
                "neighbour skin",
                "h",
                0.0,
                1.0,
                "WCSPH: the neighbour list holds pairs within h(1 + skin) and is rebuilt once a particle has moved skin·h/2; 0 rebuilds it every step."
            ),
            param!(
                SphParams,
                max_dt,
                "max dt",
                "s",
                1e-7,
                0.1,
                "Largest adaptive time step. DFSPH's step is also bounded by ½√(ε Δx / a), ε the peak density tolerance, a the largest non-pressure acceleration.",
                log
            ),
            param!(
                SphParams,
                max_density_ratio,
                "max ρ/ρ₀",
                "",
                1.01,
                1000.0,
                "Density ratio above which the run is declared unstable.",
                log
            ),
            param!(
                SphParams,
                gravity_ramp,
                "gravity ramp",
                "s",
                0.0,
                100.0,
                "Time over which gravity ramps up smoothly from zero (quasi-static start)."
            ),
            param!(
                SphParams,
                density_tolerance,
                "DFSPH density tolerance",
                "",
                1e-6,
                0.1,
                "DFSPH: mean density error (fraction of ρ₀) the constant-density solve reaches.",
                log
            ),
            param!(
                SphParams,
                peak_density_tolerance,
                "DFSPH peak density tolerance",
                "",
                1e-4,
                1.0,
                "DFSPH: largest single-particle density error (fraction of ρ₀) the constant-density solve also reaches; it also bounds the step, ½√(ε Δx / a).",
                log
            ),
            param!(
                SphParams,
                divergence_tolerance,
                "DFSPH divergence tolerance",
                "",
                1e-6,
                0.1,
                "DFSPH: mean |Dρ/Dt|·dt/ρ₀ the divergence-free solve reaches.",
                log
            ),
            param!(
                SphParams,
                relaxation,
                "DFSPH relaxation ω",
                "",
                0.1,
                1.0,
                "DFSPH: relaxation of the pressure solves' Gauss–Seidel updates; higher converges in fewer iterations, above 0.8 with overshoot (a tank at rest keeps moving)."
            ),
            param!(
                SphParams,
                max_residual_correction,
                "DFSPH residual per step",
                "",
                1e-3,
                10.0,
                "DFSPH: largest part of a particle's leftover density error (fraction of ρ₀) one step corrects; overlapping starts relax over several steps instead of exploding.",
                log
            ),
            param!(
                SphParams,
                max_iterations,
                "DFSPH max iterations",
                "",
                1.0,
                10000.0,
                "DFSPH: most iterations of each pressure solve per step.",
                int
            ),
        ];
        &S
    }

    /// Checks every field; `prefix` is the dotted path of the table.
    pub fn validate(&self, prefix: &str) -> Result<(), SceneError> {
        validate_all(Self::specs(), prefix, self)?;
        if self.method != SphMethod::Wcsph {
            if self.density_method != DensityMethod::Summation {
                return Err(SceneError::invalid(
                    join(prefix, "density_method"),
                    "`continuity` is supported by method = \"wcsph\" only (DFSPH solves for its density); allowed with dfsph: `summation`",
                ));
            }
            if self.periodic_x {
                return Err(SceneError::invalid(
                    join(prefix, "periodic_x"),
                    "is supported by method = \"wcsph\" only",
                ));
            }
            // DFSPH predicts each particle's motion from its pressure and needs
            // the walls' reaction in that prediction; the clamp moves particles
            // after it. The built-in drop scene with clamp walls ran its density
            // solve to the 1000-iteration cap at t = 0.07 s (one floor particle
            // 15% compressed, pushed by its neighbours into the clamp).
            if self.walls != WallMode::Particles {
                return Err(SceneError::invalid(
                    join(prefix, "walls"),
                    "`clamp` is supported by method = \"wcsph\" only (DFSPH's pressure solve needs the wall particles' reaction); allowed with dfsph: `particles`",
                ));
            }
            if self.wall_velocity != WallVelocity::Zero {
                return Err(SceneError::invalid(
                    join(prefix, "wall_velocity"),
                    "`extrapolated` is supported by method = \"wcsph\" only; allowed with dfsph: `zero`",
                ));
            }
        }
        Ok(())
    }

    /// Kernel support radius h = smoothing_ratio · spacing (m).
    pub fn support_radius(&self) -> f32 {
        self.smoothing_ratio * self.spacing
    }

    /// Radius of the fluid's neighbour grid (m): h, widened by the WCSPH
    /// neighbour list's skin (DFSPH builds its own lists every step).
    pub fn search_radius(&self) -> f32 {
        match self.method {
            SphMethod::Wcsph => self.support_radius() * (1.0 + self.neighbour_skin),
            SphMethod::Dfsph => self.support_radius(),
        }
    }

    /// The Courant number: `cfl`, or when unset the method's
    /// ([`SphMethod::default_cfl`]).
    pub fn courant(&self) -> f32 {
        self.cfl.unwrap_or(self.method.default_cfl())
    }

    /// Fills the Courant number ([`SphParams::courant`]) and the sound speed:
    /// derived from k = pressure_coefficient when that is set (k wins), else
    /// `automatic` ([`SphParams::automatic_sound_speed`] of the scene) when unset.
    pub fn resolve(&mut self, automatic: f32) {
        self.cfl = Some(self.courant());
        if let Some(k) = self.pressure_coefficient {
            self.sound_speed = Some((self.gamma * k / self.rest_density).sqrt());
        } else if self.sound_speed.is_none() {
            self.sound_speed = Some(automatic);
        }
    }

    /// The default sound speed, 10·√(2gH) (m/s, at least 1): ten times the
    /// speed of a fall from the fluid's top (Monaghan 1994), for a density
    /// error of about 1%.
    pub fn automatic_sound_speed(gravity: f32, fluid_height: f32) -> f32 {
        (10.0 * (2.0 * gravity * fluid_height).sqrt()).max(1.0)
    }

    /// Tait stiffness B (Pa).
    pub fn stiffness(&self) -> f32 {
        match (self.pressure_coefficient, self.sound_speed) {
            (Some(k), _) => k,
            (None, Some(c)) => self.rest_density * c * c / self.gamma,
            (None, None) => self.rest_density * 100.0 / self.gamma,
        }
    }

    /// The sound speed implied by the stiffness, c = √(γB/ρ₀) (m/s).
    pub fn effective_sound_speed(&self) -> f32 {
        (self.gamma * self.stiffness() / self.rest_density).sqrt()
    }
}

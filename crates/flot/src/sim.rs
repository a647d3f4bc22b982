//! The [`Simulation`] facade and the [`Solver`] trait every solver family implements.

use crate::counters::Counters;
use crate::diagnostics::Diagnostics;
use crate::error::{SceneError, SimError};
use crate::flip::FlipSolver;
use crate::grid::{GridSolver, GridView, Obstacle};
use crate::scene::{Scene, SolverConfig};
use crate::sph::SphSolver;
use glam::Vec2;

/// Read-only view of particle fields, in the solver's current storage order
/// (particles are reordered by cell; `id` gives each one's stable identity).
#[derive(Debug, Clone, Copy)]
pub struct ParticleView<'a> {
    /// Positions (m).
    pub position: &'a [Vec2],
    /// Velocities (m/s).
    pub velocity: &'a [Vec2],
    /// Densities (kg/m³).
    pub density: &'a [f32],
    /// Pressures (Pa).
    pub pressure: &'a [f32],
    /// Masses (kg per metre of depth).
    pub mass: &'a [f32],
    /// Stable particle identifiers.
    pub id: &'a [u32],
    /// Rest density ρ₀ (kg/m³).
    pub rest_density: f32,
    /// Particle spacing (m), for drawing radii.
    pub spacing: f32,
}

impl ParticleView<'_> {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.position.len()
    }

    /// Whether there are no particles.
    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }
}

/// An external acceleration field around a point (mouse interaction, stirring).
/// Acceleration on a particle at distance r < radius: strength·(1 − r/radius)
/// towards the centre (positive strength attracts, negative repels), plus a drag
/// that makes the particles follow the pointer rather than orbit it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointForce {
    /// Centre (m).
    pub center: Vec2,
    /// Radius of influence (m).
    pub radius: f32,
    /// Peak acceleration (m/s²); negative repels.
    pub strength: f32,
}

impl PointForce {
    /// Acceleration at position `x` for velocity `v`.
    #[inline]
    pub fn accel(&self, x: Vec2, v: Vec2) -> Vec2 {
        let d = self.center - x;
        let r = d.length();
        if r >= self.radius || self.radius <= 0.0 {
            return Vec2::ZERO;
        }
        let fall = 1.0 - r / self.radius;
        let dir = if r > 1e-9 { d / r } else { Vec2::ZERO };
        // Drag rate chosen so that the pull reaches a terminal speed of order
        // √(strength·radius) instead of accelerating without bound.
        let drag = (self.strength.abs() / self.radius).sqrt();
        fall * (self.strength * dir - drag * v)
    }
}

/// What every solver family provides to the app, the CLI and the tests.
pub trait Solver: Send {
    /// Solver kind (`sph`, `grid`, …).
    fn kind(&self) -> &'static str;
    /// Simulated time (s).
    fn time(&self) -> f64;
    /// Steps taken.
    fn step_count(&self) -> u64;
    /// Takes one step of at most `dt_limit` seconds.
    fn step(&mut self, dt_limit: f64) -> Result<(), SimError>;
    /// Particle fields, for particle-based solvers.
    fn particles(&self) -> Option<ParticleView<'_>>;
    /// Grid fields, for grid-based solvers.
    fn grid(&self) -> Option<GridView<'_>> {
        None
    }
    /// The grid solver itself, for its interaction methods (painting, smoke).
    fn grid_mut(&mut self) -> Option<&mut GridSolver> {
        None
    }
    /// The obstacles at their current positions (none for solvers without any).
    fn obstacles(&self) -> &[Obstacle] {
        &[]
    }
    /// Moves obstacle `index` so that its centre reaches `target` (clamped to
    /// the domain) at the end of the next step, at the velocity that takes it
    /// there (mouse drag).
    fn move_obstacle(&mut self, index: usize, _target: Vec2) -> Result<(), SimError> {
        Err(SimError::Unsupported(format!(
            "{} has no obstacle {index}",
            self.kind()
        )))
    }
    /// Summary numbers.
    fn diagnostics(&self) -> Diagnostics;
    /// Per-phase timings.
    fn counters(&self) -> &Counters;
    /// Mutable access to the timings (to reset them).
    fn counters_mut(&mut self) -> &mut Counters;
    /// Neighbour pairs evaluated in the last step (0 if not meaningful).
    fn pairs_last_step(&self) -> u64 {
        0
    }
    /// Builds of a neighbour list kept over several steps since the solver
    /// started (WCSPH's list with a skin); `None` where the solver has none.
    fn neighbour_list_builds(&self) -> Option<u64> {
        None
    }
    /// Pressure-solve iterations of the last step, as in [`Diagnostics`], without
    /// the passes over every particle that a full diagnostics read takes (a
    /// benchmark reads it between the steps it times).
    fn iterations_last_step(&self) -> u64 {
        self.diagnostics().pressure_iterations
    }
    /// Replaces the external point forces applied from the next step on.
    fn set_forces(&mut self, forces: &[PointForce]);
    /// Adds fluid in a disc; returns how many particles were added.
    fn add_fluid(
        &mut self,
        _center: Vec2,
        _radius: f32,
        _velocity: Vec2,
    ) -> Result<usize, SimError> {
        Err(SimError::Unsupported(format!(
            "{} cannot add fluid",
            self.kind()
        )))
    }
    /// Removes fluid in a disc; returns how many particles were removed.
    fn remove_fluid(&mut self, _center: Vec2, _radius: f32) -> Result<usize, SimError> {
        Err(SimError::Unsupported(format!(
            "{} cannot remove fluid",
            self.kind()
        )))
    }
    /// Applies changed parameters of `scene` without rebuilding, if possible.
    /// Returns false when the change needs a rebuild (resolution, geometry).
    fn apply_scene(&mut self, scene: &Scene) -> bool;
    /// A copy of the whole solver state (scratch buffers included), behind a
    /// new box: [`Simulation`] is `Clone` through it.
    fn boxed_clone(&self) -> Box<dyn Solver>;
}

impl Clone for Simulation {
    fn clone(&self) -> Self {
        Simulation {
            scene: self.scene.clone(),
            solver: self.solver.boxed_clone(),
        }
    }
}

/// A scene being simulated.
pub struct Simulation {
    scene: Scene,
    solver: Box<dyn Solver>,
}

impl std::fmt::Debug for Simulation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Simulation")
            .field("scene", &self.scene.name)
            .field("solver", &self.solver.kind())
            .field("time", &self.solver.time())
            .finish()
    }
}

fn build_solver(scene: &Scene) -> Result<Box<dyn Solver>, SceneError> {
    Ok(match &scene.solver {
        SolverConfig::Sph(_) => Box::new(SphSolver::new(scene)?),
        SolverConfig::Grid(_) => Box::new(GridSolver::new(scene)?),
        SolverConfig::Flip(_) => Box::new(FlipSolver::new(scene)?),
    })
}

impl Simulation {
    /// Builds the solver for a scene (validated again here).
    pub fn new(scene: Scene) -> Result<Self, SceneError> {
        let scene = scene.checked()?;
        let solver = build_solver(&scene)?;
        Ok(Simulation { scene, solver })
    }

    /// The scene being run (resolved: automatic values filled).
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Replaces the scene: parameter changes apply live when the solver
    /// allows it, otherwise the simulation restarts. Returns whether it
    /// restarted. Unlike [`Scene::set_path`], a live edit leaves the other
    /// values as they are: the app's gravity field does not move its sound
    /// speed slider (at g = 0 the automatic value would drop to 1 m/s under a
    /// mouse tool of 60 m/s²).
    pub fn set_scene(&mut self, scene: Scene) -> Result<bool, SceneError> {
        let scene = scene.checked()?;
        let same_kind =
            scene.solver.kind() == self.scene.solver.kind() && scene.blocks == self.scene.blocks;
        if same_kind && self.solver.apply_scene(&scene) {
            self.scene = scene;
            Ok(false)
        } else {
            self.solver = build_solver(&scene)?;
            self.scene = scene;
            Ok(true)
        }
    }

    /// Restarts from the scene's initial state.
    pub fn reset(&mut self) -> Result<(), SceneError> {
        self.solver = build_solver(&self.scene)?;
        Ok(())
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.solver.time()
    }

    /// One solver step (adaptive dt).
    pub fn step(&mut self) -> Result<(), SimError> {
        self.solver.step(f64::INFINITY)
    }

    /// Steps until the simulated time reaches `t` exactly (the last step is
    /// shortened). Returns the number of steps taken.
    pub fn advance_to(&mut self, t: f64) -> Result<u64, SimError> {
        let mut n = 0;
        // Stop within a relative 1e-9 of the target to absorb rounding.
        while self.solver.time() < t - 1e-9 * t.abs().max(1.0) {
            self.solver.step(t - self.solver.time())?;
            n += 1;
        }
        Ok(n)
    }

    /// Particle fields (particle solvers).
    pub fn particles(&self) -> Option<ParticleView<'_>> {
        self.solver.particles()
    }

    /// Grid fields (grid solvers).
    pub fn grid(&self) -> Option<GridView<'_>> {
        self.solver.grid()
    }

    /// Summary numbers.
    pub fn diagnostics(&self) -> Diagnostics {
        self.solver.diagnostics()
    }

    /// The solver, read-only.
    pub fn solver(&self) -> &dyn Solver {
        self.solver.as_ref()
    }

    /// The solver, for interaction (forces, adding and removing fluid).
    pub fn solver_mut(&mut self) -> &mut dyn Solver {
        self.solver.as_mut()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bit patterns of everything a view shows: positions and velocities of
    /// the particles, or the grid's face velocities and pressure.
    fn fingerprint(s: &Simulation) -> Vec<u32> {
        let mut out = vec![s.solver().step_count() as u32];
        if let Some(p) = s.particles() {
            for (x, v) in p.position.iter().zip(p.velocity) {
                out.extend([x.x, x.y, v.x, v.y].map(f32::to_bits));
            }
        }
        if let Some(g) = s.grid() {
            out.extend(g.u.iter().chain(g.v).chain(g.pressure).map(|x| x.to_bits()));
        }
        out
    }

    #[test]
    fn a_clone_continues_exactly_like_the_original() {
        let cases: [(&str, &[(&str, &str)]); 4] = [
            ("dam-break", &[("solver.spacing", "0.05")]),
            (
                "dam-break",
                &[("solver.spacing", "0.05"), ("solver.method", "\"dfsph\"")],
            ),
            ("dam-break-flip", &[("solver.resolution", "40")]),
            ("lid-cavity", &[("solver.resolution", "24")]),
        ];
        for (name, sets) in cases {
            let mut scene = Scene::builtin(name).expect("built-in scene");
            for (p, v) in sets {
                scene.set_path(p, v).expect("valid override");
            }
            let mut a = Simulation::new(scene).expect("scene builds");
            for _ in 0..5 {
                a.step().expect("stable");
            }
            let mut b = a.clone();
            for _ in 0..10 {
                a.step().expect("stable");
                b.step().expect("stable");
            }
            assert!(a.solver().step_count() == 15 && a.time() > 0.0, "{name}");
            assert_eq!(fingerprint(&a), fingerprint(&b), "{name} {sets:?}");
        }
    }
}

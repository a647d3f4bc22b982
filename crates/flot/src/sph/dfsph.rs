//! Divergence-free SPH (Bender & Koschier 2015, "Divergence-free smoothed particle
//! hydrodynamics"; 2017, "Divergence-free SPH for incompressible and viscous
//! fluids", IEEE TVCG 23(3), Algorithms 1–3).
//!
//! Incompressibility is enforced by two pressure solves per step instead of a
//! stiff equation of state, so the time step follows the flow speed (CFL on
//! |v|max) rather than the sound speed, typically 10–30 times larger than WCSPH:
//! 1. non-pressure forces (gravity, interaction, viscosity) give v*;
//! 2. constant-density solve: iterate until the density predicted at the end of
//!    the step, ρ*ᵢ = ρᵢ + Δt Σⱼ mⱼ (v*ᵢ − v*ⱼ)·∇Wᵢⱼ, is within `density_tolerance`
//!    of ρ₀ on average and within `peak_density_tolerance` everywhere (the paper
//!    has the mean only; see `solve`); of the error left by earlier steps,
//!    ρᵢ − ρ₀, at most `max_residual_correction`·ρ₀ is corrected per step (the
//!    paper corrects all of it: an overlapping start explodes);
//! 3. positions x ← x + Δt v*, neighbours, density and the factor αᵢ at the new x;
//! 4. divergence-free solve: iterate until Dρ/Dt = Σⱼ mⱼ (vᵢ − vⱼ)·∇Wᵢⱼ is within
//!    `divergence_tolerance` (as |Dρ/Dt|·Δt/ρ₀) on average. Its first check
//!    also takes the next step's pair sums of step 1, which are used when it
//!    needs no iteration (`SphSolver::non_pressure`).
//!
//! Both solves share one update: κᵢ = ω eᵢ αᵢ (eᵢ the density or divergence error
//! over Δt² or Δt), vᵢ ← vᵢ − Δt Σⱼ mⱼ (κᵢ/ρᵢ + κⱼ/ρⱼ)∇Wᵢⱼ − Δt Σ_b m_b (κᵢ/ρᵢ)∇W_ib,
//! with αᵢ = ρᵢ / (|Σⱼ mⱼ∇Wᵢⱼ|² + Σⱼ |mⱼ∇Wᵢⱼ|²) (2017, eqs. 9–11). Wall particles
//! take part as in Akinci et al. (2012): in density, in α's first sum, in ρ* with zero
//! velocity, and they push with the particle's own κᵢ. Only compression is
//! corrected (eᵢ ≥ 0), so free surfaces are not pulled together.
//!
//! Departure from the paper: the density solve starts from the hydrostatic
//! pressure of the particles' cell columns plus half the last step's
//! correction to it, not from the last step's κ, and
//! its update is projected, so that it can take back where that guess is too
//! high ([`SphSolver::hydrostatic_guess`], [`Residual::update`]).
//!
//! Departure from the paper: the update is swept in Gauss–Seidel order, not as
//! Jacobi iterations. Each particle in turn takes its error at the velocities
//! the particles before it left, and applies its κᵢ at once, to itself,
//! vᵢ ← vᵢ − Δt(κᵢ/ρᵢ)(Σⱼ mⱼ∇Wᵢⱼ + Σ_b m_b∇W_ib), and to each neighbour,
//! vⱼ ← vⱼ + Δt(κᵢ/ρᵢ) mᵢ∇ᵢWᵢⱼ: over a sweep, the same sums as the update above.
//! Particles are visited band by band of cell rows, bottom to top, even bands in
//! parallel, then odd ones ([`super::pairs::PairLists::sweep_in_place`]): the
//! result does not depend on the thread count. One sweep (a gather and a scatter
//! per pair) costs about 1.1 times a Jacobi iteration's two gather sweeps, and
//! carries a correction through the whole band: on the 10k dam break at the
//! Courant number 0.3, 3.5 iterations a step instead of 5.4 (Jacobi, ω = 0.5),
//! at the same tolerances.

use super::pairs::{Pairs, Sums, gather_dot, gather_scale, scatter, viscous_sums};
use super::{Integrate, MIN_CHUNK, SphSolver};
use crate::error::SimError;
use crate::kernels::{CubicSpline, Kernel, KernelKind, Spiky, WendlandC2};
use crate::lanes::split_ranges;
use glam::Vec2;
use rayon::prelude::*;

/// Phase names of a DFSPH step, in step order.
pub(super) const PHASES: &[&str] = &[
    "guess + external forces",
    "viscosity",
    "density solve",
    "integrate + walls + checks",
    "neighbours",
    "density + factor",
    "divergence solve",
];

/// The fraction of the previous step's κ that each solve starts from (as
/// SPlisHSPlasH's DFSPH does). A power of two, so that halving the gathered sum
/// equals gathering the halves, bit for bit (see `non_pressure`).
const WARM_FRACTION: f32 = 0.5;

/// What the last DFSPH step's solves did.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct SolveStats {
    /// Iterations of the constant-density solve.
    pub density_iterations: u32,
    /// Iterations of the divergence-free solve.
    pub divergence_iterations: u32,
}

/// Which error a solve drives to zero.
#[derive(Clone, Copy, PartialEq)]
enum Target {
    /// ρ* − ρ₀ (constant density), with the weight of the current error ρ − ρ₀
    /// in it (1 for a full step, see `try_step_dfsph`).
    Density(f32),
    /// Dρ/Dt (divergence-free).
    Divergence,
}

/// Each solve's first guess of κᵢ/ρᵢ per particle (sorted with the particles),
/// in the units that do not depend on Δt: as is for the density solve (its
/// error, from forces over the step, is O(Δt²), so κ ∝ e/Δt² is not), times Δt
/// for the divergence solve (its error e = Δt·Dρ/Dt is O(Δt), so κ is O(1/Δt)).
/// The divergence solve's is the previous step's Σκᵢ/ρᵢ·Δt; the density solve's
/// is the hydrostatic pressure under gravity along −y plus half the last
/// step's correction to it (`hydrostatic_guess`), else the previous step's Σκᵢ/ρᵢ.
#[derive(Debug, Clone, Default)]
pub(super) struct WarmStart {
    /// Constant-density solve: κᵢ/ρᵢ.
    pub density: Vec<f32>,
    /// The part of `density` that the density solve applies: 1 for the
    /// hydrostatic guess, `WARM_FRACTION` for the last step's κ.
    pub density_fraction: f32,
    /// Divergence-free solve: Σκᵢ/ρᵢ·Δt.
    pub divergence: Vec<f32>,
    /// The step and the gravity that the hydrostatic guess in `density` was
    /// made for, after the sort of the step before ([`SphSolver::hydrostatic_guess`]).
    pub guess_for: Option<(u64, Vec2)>,
    /// The next step's non-pressure sums, taken by the last step's divergence
    /// check (see [`SphSolver::non_pressure`]).
    pub next: Vec<NextSums>,
    /// The step `next` holds the sums of: set when the divergence solve
    /// needed no iteration, so the check saw the step's final velocities.
    pub next_for: Option<u64>,
    /// Whether `next`'s warm-start sum is of `density` (there was one).
    pub next_warm: bool,
    /// `WARM_FRACTION` of the last step's density-solve correction to its
    /// hydrostatic guess (Σ of its iterations' κᵢ/ρᵢ), which the next guess
    /// adds; empty when that step made no hydrostatic guess or was shortened.
    pub correction: Vec<f32>,
}

impl WarmStart {
    /// Forgets the previous step (particles added, removed or rolled back).
    pub fn clear(&mut self) {
        self.density.clear();
        self.divergence.clear();
        self.correction.clear();
        self.forget_ahead();
    }

    /// Forgets what was made ahead for the next step: its hydrostatic guess
    /// and its non-pressure sums.
    pub fn forget_ahead(&mut self) {
        self.guess_for = None;
        self.next_for = None;
    }
}

/// One particle's sums of the non-pressure pass ([`SphSolver::non_pressure`],
/// [`viscous_sums`]), with the divergence check's error, taken in one pass.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct NextSums {
    /// Σⱼ fₖ(1/ρᵢ + 1/ρⱼ)(vᵢ − vⱼ).
    visc: Vec2,
    /// Σⱼ wₖ(1/ρᵢ + 1/ρⱼ)(vᵢ − vⱼ).
    smooth: Vec2,
    /// Σⱼ mⱼ(κⱼ/ρⱼ)∇Wᵢⱼ of the density solve's warm start.
    scaled: Vec2,
    /// The divergence error eᵢ ≥ 0.
    error: f32,
}

impl SphSolver {
    /// One DFSPH step (Bender & Koschier 2017, Algorithm 1).
    pub(super) fn try_step_dfsph(&mut self, dt_limit: f64) -> Result<(), SimError> {
        self.counters.begin_step();
        let h = self.params.support_radius();
        self.ensure_lists();
        let (dt, advance) = self.choose_dt(dt_limit);
        self.dt = dt;
        // A step much shorter than the free one (down to a rounding sliver, to
        // land on a requested time) corrects the density error left by earlier
        // steps over τ = max(Δt, half the free step), not over itself: ρ* − ρ₀
        // taken as (ρ − ρ₀)·Δt/τ + Δt·Dρ/Dt. Correcting it all within the sliver
        // needs velocities ∝ 1/Δt (6e3 m/s in a tank at rest after a 2e-9 s
        // step, before this). Steps of at least half the free one correct it
        // over themselves: with τ the free step for every step, a resting tank
        // stepped to frames of 34–37 ms (a window's, 28 FPS) reached 0.49 m/s
        // where frames of a constant 1/28 s left it at 0.02 m/s; with this,
        // 0.013 m/s.
        let free = self.free_dt();
        let tau = dt.max(0.5 * free);
        // Nor is a sliver's κ (∝ 1/Δt for the residual it corrects) a guess
        // for the next step.
        let full_step = dt >= 0.5 * free;
        let hydrostatic = self.hydrostatic_guess();
        self.non_pressure(dt);
        // The hydrostatic guess is made anew each step: nothing to keep.
        let keep_warm = full_step && !hydrostatic;
        let (iterations, left) = self.solve(dt, Target::Density(dt / tau), keep_warm, 2);
        let warm = &mut self.warm;
        warm.correction.clear();
        if hydrostatic {
            if full_step {
                // What the iterations added to the guess (κ/ρ applied, less
                // the guess), halved: see `hydrostatic_guess`.
                let (applied, guess) = (&self.scratch_b, &warm.density);
                warm.correction.par_extend(
                    applied
                        .par_iter()
                        .zip(guess.par_iter())
                        .with_min_len(MIN_CHUNK)
                        .map(|(&a, &g)| WARM_FRACTION * (a - g)),
                );
            }
            warm.density.clear();
            warm.forget_ahead();
        }
        self.stats.density_iterations = iterations;
        // A density solve cut off by its cap leaves the fluid compressed and
        // the next steps worse: a column 400 particles tall at Δx = 0.005 m,
        // in 5 ms steps, hit the 1000 cap at step 7 and ran to 770 m/s
        // unreported. No validation run, scene or peer run hits it.
        if let Some([mean, peak]) = left {
            let p = &self.params;
            return Err(SimError::NotConverged {
                step: self.step,
                time: self.time,
                solve: "DFSPH's density solve",
                iterations,
                mean: f64::from(mean),
                peak: f64::from(peak),
                mean_tolerance: f64::from(p.density_tolerance),
                peak_tolerance: f64::from(p.peak_density_tolerance),
                remedy: "lower solver.max_dt or raise solver.max_iterations",
            });
        }
        self.walls_and_checks(3, Integrate::Positions(dt))?;
        with_kernel!(self.params.kernel, h, |k| self.neighbourhood(&k));
        self.time += advance;
        self.step += 1;
        // The next step's guess, made now (it needs only this sort and the
        // densities), so that the divergence check can take the next step's
        // non-pressure sums with it.
        self.hydrostatic_guess();
        // The divergence solve's residual is corrected by the next density solve.
        self.stats.divergence_iterations = self.solve(dt, Target::Divergence, keep_warm, 6).0;
        // A divergence solve that iterated moved the velocities; otherwise the
        // largest speed is the walls pass's.
        if self.stats.divergence_iterations > 0 {
            self.max_speed = self
                .v
                .par_iter()
                .with_min_len(MIN_CHUNK)
                .map(|v| v.length_squared())
                .reduce(|| 0.0, f32::max)
                .sqrt();
        }
        Ok(())
    }

    /// The density solve's first guess, κᵢ/ρᵢ = p_hᵢ/ρᵢ² + ½cᵢ, where gravity
    /// points along −y: the hydrostatic pressure p_hᵢ = |g|·(mᵢ/2 + the mass
    /// above particle i in its cell column)/(the column's width), the cells
    /// those of the last sort, and cᵢ what the last step's iterations added to
    /// its own guess (Σ of their κᵢ/ρᵢ, [`WarmStart::correction`]; none after a
    /// shortened step or one without this guess). Returns whether it made one;
    /// otherwise (gravity with an x part, or none) the warm start stays half
    /// the last step's κ. Made at the end of the step before, after its sort,
    /// for the step it is for ([`WarmStart::guess_for`]); made again only if
    /// something changed since.
    ///
    /// Departure from Bender & Koschier (2017), who warm-start with the last
    /// step's κ (SPlisHSPlasH with half of it). That guess feeds each step's
    /// correction into the next, an integrator: in a resting tank the fluid
    /// settled at the mean tolerance's compression, and whether it stayed at
    /// rest depended on rounding (over 3–6 s the fastest particle moved at
    /// 0.03 or at 0.11–0.27 m/s as ω moved by 1e-5; more than half of the last
    /// κ made it move at 0.26–2.4 m/s in every run). This guess depends on the
    /// positions alone: the tank rests (0.018–0.042 m/s at Δx = 0.04–0.02 m,
    /// at the solve's two sweeps a step at 0.04 m), and the 10k dam break
    /// takes 3.5 sweeps a step instead of 5.3, plus the check after the last
    /// (docs/sph-perf-notes.md).
    ///
    /// The half correction carries the flow's own pressure, which the column's
    /// weight does not give (the last step's κ was 1.27–1.33 times the guess
    /// late in the dam break), from step to step. It is the last correction
    /// alone, not the last κ: what one step adds is not added up over steps,
    /// so it is no integrator. The 10k dam break takes 2.84 sweeps a step
    /// instead of 3.55 (2.72–2.84 against 3.55–3.72 with ω moved by up to 5e-5);
    /// the tank at Δx = 0.02 m takes two a step instead of 2.4–3.0, with 0.003
    /// instead of 0.02 J of kinetic energy over 6–10 s.
    fn hydrostatic_guess(&mut self) -> bool {
        let g = self.gravity_now();
        let n = self.x.len();
        let s = &mut *self;
        if g.x != 0.0 || g.y >= 0.0 || n == 0 {
            s.warm.density_fraction = WARM_FRACTION;
            return false;
        }
        s.warm.density_fraction = 1.0;
        if s.warm.guess_for == Some((s.step, g)) && s.warm.density.len() == n {
            return true;
        }
        // A new guess: the sums taken with the old one are not the next step's.
        s.warm.guess_for = Some((s.step, g));
        s.warm.next_for = None;
        s.counters.time(0, || {
            let (grid, x, mass) = (&s.grid, &s.x, &s.mass);
            let (nx, ny) = grid.dims();
            let starts = grid.cell_starts();
            let cell = |c: usize| starts[c] as usize..starts[c + 1] as usize;
            // The mass of each cell, then the mass above each cell in its
            // column: from the top row down, a row at a time.
            let cells = &mut s.scratch_cells;
            cells.clear();
            cells.resize(2 * nx * ny, 0.0);
            let (cell_mass, above) = cells.split_at_mut(nx * ny);
            let uniform = s.lists.uniform_mass.then(|| mass[0]);
            cell_mass
                .par_chunks_mut(nx)
                .enumerate()
                .for_each(|(cy, row)| {
                    for (cx, m) in row.iter_mut().enumerate() {
                        let r = cell(cy * nx + cx);
                        *m = match uniform {
                            Some(m0) => r.len() as f32 * m0,
                            None => mass[r].iter().sum(),
                        };
                    }
                });
            for cy in (0..ny.saturating_sub(1)).rev() {
                let (lo, hi) = above.split_at_mut((cy + 1) * nx);
                let (row, up) = (&mut lo[cy * nx..], &hi[..nx]);
                let up_mass = &cell_mass[(cy + 1) * nx..(cy + 2) * nx];
                for ((a, &u), &m) in row.iter_mut().zip(up).zip(up_mass) {
                    *a = u + m;
                }
            }
            let (above, scale, inv_rho) = (&*above, -g.y / grid.cell_size(), &s.lanes.inv_rho);
            let correction = (s.warm.correction.len() == n).then_some(&s.warm.correction);
            let warm = &mut s.warm.density;
            warm.clear();
            warm.resize(n, 0.0);
            // Rows hold consecutive particles: each row's part of the guess.
            let rows = split_ranges(warm, (0..ny).map(|cy| grid.row_range(cy, 0, nx - 1)));
            rows.into_par_iter().enumerate().for_each(|(cy, out)| {
                let first = starts[cy * nx] as usize;
                let row = cy * nx..(cy + 1) * nx;
                for (c, &above) in row.clone().zip(&above[row]) {
                    let r = cell(c);
                    for i in r.clone() {
                        let yi = x[i].y;
                        let within: f32 = x[r.clone()]
                            .iter()
                            .zip(&mass[r.clone()])
                            .map(|(xj, &m)| if xj.y > yi { m } else { 0.0 })
                            .sum();
                        let p = scale * (above + within + 0.5 * mass[i]);
                        let last = correction.map_or(0.0, |c| c[i]);
                        out[i - first] = p * inv_rho[i] * inv_rho[i] + last;
                    }
                }
            });
        });
        true
    }

    /// The neighbour lists, density and α of the current positions, made if
    /// they are not.
    fn ensure_lists(&mut self) {
        let h = self.params.support_radius();
        if !self.dfsph_ready {
            with_kernel!(self.params.kernel, h, |k| self.neighbourhood(&k));
        } else if !self.lists.built {
            // A clone: the order and what the last step took ahead for this
            // one hold, the lists only are to be made again.
            with_kernel!(self.params.kernel, h, |k| self.build_lists(&k));
        }
    }

    /// Sorts by cell at the current positions, then the neighbour lists with
    /// their kernel values, density and the factor α (Bender & Koschier 2017,
    /// eq. 11) in one pass ([`super::pairs::PairLists::build`]).
    pub(super) fn neighbourhood<K: Kernel>(&mut self, k: &K) {
        self.sort_by_cell(4);
        self.build_lists(k);
        self.dfsph_ready = true;
    }

    /// The neighbour lists of the sorted particles, with the density and α
    /// they give (see [`super::pairs::PairLists::build`]).
    fn build_lists<K: Kernel>(&mut self, k: &K) {
        let n = self.x.len();
        let s = &mut *self;
        s.counters.time(5, || {
            s.lists.build(
                k,
                &s.grid,
                &s.boundary,
                &mut s.lanes,
                &mut s.density,
                &mut s.alpha,
            );
            s.fluid_pairs = s.lists.fluid_pairs / 2;
            s.pairs = s.lists.fluid_pairs + n as u64 + s.lists.wall_pairs;
        });
    }

    /// Gravity and the interaction forces, then the non-pressure
    /// accelerations, explicit on the velocities after them:
    /// laminar viscosity (Morris et al. 1997, eq. 8),
    /// aᵢ = ν Σⱼ mⱼ (1/ρᵢ + 1/ρⱼ) (xᵢⱼ·∇Wᵢⱼ)/(r² + η²) vᵢⱼ, walls at rest with ρ₀,
    /// and XSPH smoothing (Monaghan 1989; 1992, eq. 4.3),
    /// Δvᵢ = ε Σⱼ (mⱼ/ρ̄ᵢⱼ)(vⱼ − vᵢ)Wᵢⱼ with ε = `artificial_viscosity`: the
    /// artificial viscosity of DFSPH, where Monaghan's Π (scaled by a sound speed)
    /// would be unstable at incompressible time steps. 1/ρ̄ᵢⱼ is taken as
    /// ½(1/ρᵢ + 1/ρⱼ), as in the WCSPH force pass. Against walls it smooths the
    /// velocity *into* them (along Σ_b m_b∇ᵢW_ib) towards zero: like Π against
    /// walls in WCSPH, it acts only on approach. Smoothing the whole velocity
    /// towards the walls' zero, as before, was a wall friction that held a film
    /// of fluid on the back wall: the dam break's residual column height
    /// 31–58% above Martin & Moyce's (`flot validate --only dam-break-dfsph`),
    /// 2–3% with the approach only.
    ///
    /// The same pass applies the constant-density solve's warm start (see
    /// [`SphSolver::solve`]): its κᵢ/ρᵢ (the hydrostatic guess, or ½ of the
    /// last step's), for every particle,
    /// vᵢ −= Δt (κᵢ/ρᵢ Σⱼ mⱼ∇Wᵢⱼ + Σⱼ mⱼ(κⱼ/ρⱼ)∇Wᵢⱼ), walls included in the
    /// first sum. It depends on the lists and κ only, not on v, so it adds to
    /// the viscous update exactly as a sweep of its own after it did (which
    /// was 0.2 ms of a 2.9 ms step on two threads).
    ///
    /// The pair sums of this pass are taken by the last step's divergence
    /// check, in its pass over the pairs, when that solve needed no iteration
    /// (its velocities are then this step's, up to gravity, which moves every
    /// particle alike and leaves vᵢ − vⱼ as it was) and no interaction force
    /// acts; this pass is then a pass over the particles only. On the 10k dam
    /// break, every step but the first (docs/sph-perf-notes.md).
    fn non_pressure(&mut self, dt: f32) {
        let (nu, eps) = (self.params.viscosity, self.params.artificial_viscosity);
        let inv_rho0 = 1.0 / self.params.rest_density;
        let n = self.x.len();
        let s = &mut *self;
        let ahead = s.warm.next_for == Some(s.step)
            && s.warm.next.len() == n
            && s.warm.next_warm == (s.warm.density.len() == n)
            && s.forces.is_empty();
        // Gravity (and the interaction forces) first: in the pass over the
        // particles itself when the sums are taken ahead (one pass less),
        // otherwise before the pass over the pairs, which needs them.
        let g = s.gravity_now();
        if !ahead {
            s.external_forces(dt);
        }
        // Scaling by a power of two is exact: fraction·Σ w is the sum of
        // the scaled terms, bit for bit.
        let warm = (s.warm.density.len() == n).then_some(&s.warm.density);
        let fraction = s.warm.density_fraction;
        let (inv_rho, sums) = (&s.lanes.inv_rho, &s.lists.sums);
        // vᵢ and aᵢ from particle i's pair sums.
        let update = |i: usize, vi: Vec2, (visc, smooth, scaled): (Vec2, Vec2, Vec2)| {
            let (iri, ws) = (inv_rho[i], &sums[i]);
            let (visc, smooth) = (visc + ws.f * (iri + inv_rho0) * vi, -smooth);
            let wall = (0.5 * eps * ws.w * (iri + inv_rho0)).min(1.0);
            let approach = ws.into_walls * vi.dot(ws.into_walls).max(0.0);
            let a = nu * visc;
            let v = vi + a * dt + 0.5 * eps * smooth - wall * approach;
            match warm {
                Some(w) => {
                    let push = (ws.grad_total * w[i] + scaled) * fraction;
                    (v - push * dt, a)
                }
                None => (v, a),
            }
        };
        s.counters.time(1, || {
            if ahead {
                let next = &s.warm.next;
                s.v.par_iter_mut()
                    .zip(s.accel.par_iter_mut())
                    .enumerate()
                    .with_min_len(MIN_CHUNK)
                    .for_each(|(i, (v, a))| {
                        let t = &next[i];
                        (*v, *a) = update(i, *v + g * dt, (t.visc, t.smooth, t.scaled));
                    });
                return;
            }
            let out = &mut s.scratch_vv;
            out.resize(n, (Vec2::ZERO, Vec2::ZERO));
            let v = &s.v;
            s.lists.map(out, |i, p, _| {
                let vi = v[i];
                let (visc, smooth, scaled, _) = match warm {
                    Some(w) => viscous_sums::<true, false>(&p, vi, inv_rho[i], v, inv_rho, w),
                    None => viscous_sums::<false, false>(&p, vi, inv_rho[i], v, inv_rho, &[]),
                };
                update(i, vi, (visc, smooth, scaled))
            });
            s.v.par_iter_mut()
                .zip(s.accel.par_iter_mut())
                .zip(out.par_iter())
                .with_min_len(MIN_CHUNK)
                .for_each(|((v, a), o)| (*v, *a) = *o);
        });
    }

    /// The shared iteration of both solves (Bender & Koschier 2017, Algorithms 2
    /// and 3, swept in Gauss–Seidel order: see the module documentation) on the
    /// step's neighbour lists; returns the number of iterations and, when it
    /// stopped at `max_iterations` short of its tolerances, the mean and largest
    /// errors left (fractions of ρ₀), as each particle's error was when visited.
    ///
    /// Warm start (Bender & Koschier 2017 warm-start both solves with the last
    /// step's κ): the density solve starts, for every particle, from the
    /// hydrostatic guess ([`SphSolver::hydrostatic_guess`]; without gravity
    /// along −y, from half the last step's κ, as SPlisHSPlasH's DFSPH does),
    /// applied already with the viscosity ([`SphSolver::non_pressure`]); the
    /// divergence solve from half its last κ, for the particles its first error
    /// sweep finds diverging (see [`WarmStart`] for the Δt scaling). Then the
    /// iterations correct the rest: the density solve's may also take pressure
    /// back ([`Residual::update`]), and it stops on errors checked after its
    /// last sweep. A shortened step (`keep_warm` false) uses the guess but
    /// keeps it for the next.
    fn solve(
        &mut self,
        dt: f32,
        target: Target,
        keep_warm: bool,
        phase: usize,
    ) -> (u32, Option<[f32; 2]>) {
        let n = self.x.len();
        let p = &self.params;
        let (rho0, relaxation) = (p.rest_density, p.relaxation);
        let peak_tol = p.peak_density_tolerance;
        let residual_cap = p.max_residual_correction * rho0;
        let (tol, max_iter) = match target {
            Target::Density(_) => (p.density_tolerance, p.max_iterations),
            Target::Divergence => (p.divergence_tolerance, p.max_iterations),
        };
        // κ·scale is independent of Δt (see `WarmStart`).
        let scale = match target {
            Target::Density(_) => 1.0,
            Target::Divergence => dt,
        };
        let s = &mut *self;
        // p = κρ summed over both solves' iterations: together they hold the fluid up.
        if matches!(target, Target::Density(_)) {
            s.pressure.clear();
            s.pressure.resize(n, 0.0);
        }
        let fraction = s.warm.density_fraction;
        // The divergence check also applies the next step's density guess,
        // if there is one (see `non_pressure`).
        let (warm, guess) = match target {
            Target::Density(_) => (&mut s.warm.density, None),
            Target::Divergence => (
                &mut s.warm.divergence,
                (s.warm.density.len() == n).then_some(&s.warm.density),
            ),
        };
        let has_warm = warm.len() == n;
        let (kappa, applied) = (&mut s.scratch_a, &mut s.scratch_b);
        kappa.resize(n, 0.0);
        applied.clear();
        applied.resize(n, 0.0);
        let iterations = s.counters.time(phase, || {
            let density = &s.density;
            let residual = Residual {
                target,
                rho0,
                residual_cap,
                dt,
            };
            // The mean and largest error of a sweep (fractions of ρ₀), and
            // whether both are within the tolerances. The mean alone (the
            // paper's and SPlisHSPlasH's criterion) let a tall column fall
            // through its own bottom rows: at Δx = 0.01 m the dam-break
            // column's compressed rows were so few that the mean stayed under
            // 0.1% for 15 steps of free fall, and the solve could not stop it
            // after (6% error, 46 m/s). The density solve also bounds the
            // largest error.
            let judge = |(total, peak): (f64, f64)| {
                let error = (total / n.max(1) as f64 / rho0 as f64) as f32;
                let peak = (peak / f64::from(rho0)) as f32;
                let peak_ok = match target {
                    Target::Density(_) => peak <= peak_tol,
                    Target::Divergence => true,
                };
                (error, peak, error <= tol && peak_ok)
            };
            if target == Target::Divergence {
                // Often no iteration is needed at all, which only a sweep that
                // changes nothing can tell. The same pass over the pairs takes
                // the next step's non-pressure sums (see `non_pressure`).
                let (v, inv_rho) = (&s.v, &s.lanes.inv_rho);
                let next = &mut s.warm.next;
                next.resize(n, NextSums::default());
                let sums = s.lists.map_sum(next, |i, p, ws| {
                    let (vi, iri) = (v[i], inv_rho[i]);
                    let (visc, smooth, scaled, dot) = match guess {
                        Some(w) => viscous_sums::<true, true>(&p, vi, iri, v, inv_rho, w),
                        None => viscous_sums::<false, true>(&p, vi, iri, v, inv_rho, &[]),
                    };
                    let rate = ws.grad_total.dot(vi) - dot;
                    let error = residual.error(i, rate, density).max(0.0);
                    let t = NextSums {
                        visc,
                        smooth,
                        scaled,
                        error,
                    };
                    (t, error as f64)
                });
                if judge(sums).2 {
                    s.warm.next_for = Some(s.step);
                    s.warm.next_warm = guess.is_some();
                    return (0, None);
                }
                s.warm.next_for = None;
                kappa
                    .par_iter_mut()
                    .zip(s.warm.next.par_iter())
                    .with_min_len(MIN_CHUNK)
                    .for_each(|(k, t)| *k = t.error);
            }
            // κᵢ/ρᵢ = gainᵢ·eᵢ (after the check: a solve that needs no iteration
            // needs no gain), the factor taken out of the iterations: a division
            // per particle and iteration was 7% of the density solve. ω
            // under-relaxes the update (see `SphParams::relaxation`).
            let gain = &mut s.scratch_f;
            gain.resize(n, 0.0);
            let gain_of = |a: f32, rho: f32| relaxation * a / (dt * dt * rho);
            let (alpha, pressure) = (&s.alpha, &mut s.pressure);
            if has_warm && matches!(target, Target::Density(_)) {
                // The density solve's, every particle (a sweep to pick the
                // compressed ones first cost more than it saved: dam break,
                // 10k, 3.7 -> 3.4 ms per step in the solve), was applied
                // with the viscosity (`non_pressure`): p = κρ² and the κ/ρ
                // applied, from it, in the gains' pass.
                gain.par_iter_mut()
                    .zip(pressure.par_iter_mut().zip(applied.par_iter_mut()))
                    .zip(
                        alpha
                            .par_iter()
                            .zip(density.par_iter())
                            .zip(warm.par_iter()),
                    )
                    .with_min_len(MIN_CHUNK)
                    .for_each(|((g, (p, a)), ((&al, &rho), &w))| {
                        *g = gain_of(al, rho);
                        let k = fraction * w;
                        *p += k * rho * rho;
                        *a += k;
                    });
            } else {
                gain.par_iter_mut()
                    .zip(alpha.par_iter().zip(density.par_iter()))
                    .with_min_len(MIN_CHUNK)
                    .for_each(|(g, (&al, &rho))| *g = gain_of(al, rho));
            }
            let gain = &*gain;
            if has_warm && matches!(target, Target::Divergence) {
                // The divergence solve's, those its sweep found diverging.
                // p += κρ² (κ/ρ given) and the κ/ρ applied, along.
                kappa
                    .par_iter_mut()
                    .zip(warm.par_iter())
                    .zip(s.pressure.par_iter_mut().zip(applied.par_iter_mut()))
                    .zip(density.par_iter())
                    .with_min_len(MIN_CHUNK)
                    .for_each(|(((k, &w), (p, a)), &rho)| {
                        *k = if *k > 0.0 {
                            WARM_FRACTION * w / scale
                        } else {
                            0.0
                        };
                        *p += *k * rho * rho;
                        *a += *k;
                    });
                // vᵢ −= Δt Σⱼ mⱼ (κᵢ/ρᵢ + κⱼ/ρⱼ)∇Wᵢⱼ − Δt (κᵢ/ρᵢ) Σ_b m_b∇W_ib.
                let (kappa, v) = (&*kappa, &s.v);
                let out = &mut s.scratch_v2;
                out.resize(n, Vec2::ZERO);
                s.lists.map(out, |i, p, ws| {
                    let a = ws.grad_total * kappa[i] + gather_scale(&p, kappa);
                    v[i] - a * dt
                });
                std::mem::swap(&mut s.v, out);
            }
            let mass = &s.mass;
            // One mass for all (blocks of one spacing): no ratio per pair.
            let uniform = s.lists.uniform_mass;
            let mut iter = 0;
            loop {
                // Particle i's κᵢ/ρᵢ = gainᵢ·eᵢ pushes it by −Δt(κᵢ/ρᵢ)Σⱼ mⱼ∇Wᵢⱼ
                // (walls included) and each neighbour j by Δt(κᵢ/ρᵢ)mᵢ∇ᵢWᵢⱼ, at once.
                let sums = s.lists.sweep_in_place(
                    &s.bands,
                    &mut s.v,
                    [&mut s.pressure, applied],
                    |i, p, ws, v, off, [_, total]| {
                        let e = residual.signed(i, &p, ws, v, off, density);
                        let (q, e) = residual.update(e, gain[i], total);
                        if q != 0.0 {
                            let c = q * dt;
                            v[i - off] -= ws.grad_total * c;
                            if uniform {
                                scatter(&p, v, off, |_| c);
                            } else {
                                let ci = c * mass[i];
                                scatter(&p, v, off, |j| ci / mass[j]);
                            }
                        }
                        ([q * density[i] * density[i], q], e as f64)
                    },
                );
                iter += 1;
                let (mut error, mut peak, mut within) = judge(sums);
                // A sweep takes each error before the particle's own update,
                // which stays an upper bound only while updates push apart;
                // once one may take pressure back, a particle's error can grow
                // after it was taken. So the density solve judges the errors
                // checked after its sweeps, a pass over the pairs: after every
                // sweep from the second on (Bender & Koschier 2017, Algorithm
                // 2: at least two iterations). Without the check, the dam
                // break's largest single-particle error was 4.1% at Δx = 0.01 m
                // (`flot validate --only dam-break-dfsph`; 0.73% with it).
                //
                // The check used to wait until the sweep's own errors were
                // within, but those (taken mid-sweep) overstate the errors the
                // sweep leaves: on the 10k dam break, after the second sweep
                // the check was within on 334 of 397 steps, the sweep's own
                // errors on 190. Checked after every sweep: 2.39 sweeps and
                // 1.39 checks a step instead of 2.84 and 1.10.
                if iter >= 2 && matches!(target, Target::Density(_)) {
                    let v = &s.v;
                    let errors = &mut s.scratch_check;
                    errors.resize(n, 0.0);
                    let sums = s.lists.map_sum(errors, |i, p, ws| {
                        let e = residual.signed(i, &p, ws, v, 0, density).max(0.0);
                        (e, e as f64)
                    });
                    (error, peak, within) = judge(sums);
                }
                if within && (iter >= 2 || target == Target::Divergence) {
                    return (iter, None);
                }
                if iter >= max_iter {
                    return (iter, (!within).then_some([error, peak]));
                }
            }
        });
        if keep_warm {
            s.counters.time(phase, || {
                warm.clear();
                // A divergence solve that needed no iteration applied nothing
                // (on the 10k dam break, every step): an empty warm start says
                // so as well as zeros, and the sort has one array less to
                // reorder.
                if iterations.0 > 0 {
                    warm.par_extend(
                        applied
                            .par_iter()
                            .with_min_len(MIN_CHUNK)
                            .map(|&a| a * scale),
                    );
                }
            });
        }
        iterations
    }
}

/// The error a solve drives to zero, of one particle.
#[derive(Clone, Copy)]
struct Residual {
    target: Target,
    rho0: f32,
    /// `max_residual_correction`·ρ₀.
    residual_cap: f32,
    dt: f32,
}

impl Residual {
    /// One visit's κᵢ/ρᵢ increment and error eᵢ ≥ 0, from the signed error
    /// `e` ([`Residual::signed`]), the gain ωαᵢ/(Δt²ρᵢ) and the particle's
    /// κᵢ/ρᵢ so far in this step (`total`, the warm start included). The
    /// density solve's update is
    /// projected (Gauss–Seidel on the complementarity problem κᵢ ≥ 0,
    /// ρ*ᵢ ≤ ρ₀, κᵢ(ρ*ᵢ − ρ₀) = 0): where the particle is no longer
    /// compressed, it takes back pressure, down to a total of zero. The
    /// hydrostatic guess over-estimates the pressure where the flow's is
    /// lower (a falling column), and an update that only adds could not take
    /// that back: the dam break's fronts ran 72–99% off with 0.6–0.8 of a
    /// guess from the columns' fluid height. The divergence solve only adds,
    /// as before.
    #[inline(always)]
    fn update(&self, e: f32, gain: f32, total: f32) -> (f32, f32) {
        match self.target {
            Target::Density(_) => ((total + e * gain).max(0.0) - total, e.max(0.0)),
            Target::Divergence => {
                let e = e.max(0.0);
                (e * gain, e)
            }
        }
    }

    /// The error eᵢ at the velocities `v` (particle j's at `v[j − off]`) from
    /// Dρᵢ/Dt = Σⱼ mⱼ (vᵢ − vⱼ)·∇Wᵢⱼ + Σ_b m_b vᵢ·∇W_ib, signed: the solves
    /// correct its positive part.
    #[inline(always)]
    fn signed(
        &self,
        i: usize,
        p: &Pairs<'_>,
        ws: &Sums,
        v: &[Vec2],
        off: usize,
        density: &[f32],
    ) -> f32 {
        self.error(
            i,
            ws.grad_total.dot(v[i - off]) - gather_dot(p, v, off),
            density,
        )
    }

    /// The signed error of particle i from its Dρᵢ/Dt (`rate`), see
    /// [`Residual::signed`].
    #[inline(always)]
    fn error(&self, i: usize, rate: f32, density: &[f32]) -> f32 {
        match self.target {
            // The residual from earlier steps is corrected by at most
            // `max_residual_correction` per step: corrected at once, an
            // overlap of 148% (particles placed at random) became
            // velocities of 1.9 km/s.
            Target::Density(w) => {
                ((density[i] - self.rho0) * w).min(self.residual_cap) + self.dt * rate
            }
            // κ = e·α/Δt² for both: the divergence error e is Dρ/Dt·Δt.
            Target::Divergence => rate * self.dt,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Scene;
    use crate::sim::{PointForce, Solver};

    /// The 0.04 m DFSPH dam break after `steps` steps.
    fn dam_break(steps: usize) -> SphSolver {
        let mut scene = Scene::builtin("dam-break").expect("built-in scene");
        for (p, v) in [
            ("solver.method", "\"dfsph\""),
            ("solver.spacing", "0.04"),
            ("solver.viscosity", "0.01"),
        ] {
            scene.set_path(p, v).expect("valid override");
        }
        let mut s = SphSolver::new(&scene).expect("scene builds");
        for _ in 0..steps {
            s.step(f64::INFINITY).expect("stable");
        }
        s
    }

    /// The start of a step, up to the density solve: the velocities and
    /// non-pressure accelerations it leaves.
    fn start_of_step(s: &mut SphSolver, dt: f32) -> (Vec<Vec2>, Vec<Vec2>) {
        s.ensure_lists();
        s.hydrostatic_guess();
        s.external_forces(dt);
        s.non_pressure(dt);
        (s.v.clone(), s.accel.clone())
    }

    #[test]
    fn sums_taken_ahead_by_the_divergence_check_match_a_pass_of_their_own() {
        // The divergence check takes the next step's viscous, XSPH and
        // warm-start sums, at velocities without that step's gravity: they
        // must be the sums of the next step's own velocities and guess, up
        // to rounding.
        let mut a = dam_break(30);
        assert_eq!(a.warm.next_for, Some(a.step), "no sums taken ahead");
        assert!(a.hydrostatic_guess(), "the guess of the next step");
        a.external_forces(1e-3);
        let n = a.x.len();
        assert_eq!(a.warm.density.len(), n, "a warm start to sum");
        let mut fresh = vec![(Vec2::ZERO, Vec2::ZERO, Vec2::ZERO, 0.0); n];
        let (v, inv_rho, w) = (&a.v, &a.lanes.inv_rho, &a.warm.density);
        a.lists.map(&mut fresh, |i, p, _| {
            viscous_sums::<true, false>(&p, v[i], inv_rho[i], v, inv_rho, w)
        });
        let ahead = |t: &NextSums, k: usize| [t.visc, t.smooth, t.scaled][k];
        let own = |f: &(Vec2, Vec2, Vec2, f32), k: usize| [f.0, f.1, f.2][k];
        for (k, what) in ["viscous", "XSPH", "warm-start"].into_iter().enumerate() {
            let scale = fresh.iter().map(|f| own(f, k).length()).fold(0.0, f32::max);
            let worst = a
                .warm
                .next
                .iter()
                .zip(&fresh)
                .map(|(t, f)| (ahead(t, k) - own(f, k)).length())
                .fold(0.0, f32::max);
            assert!(scale > 0.0, "{what} sums all zero");
            assert!(
                worst <= 1e-4 * scale,
                "{what} sums differ by {worst} (largest {scale})"
            );
        }
    }

    #[test]
    fn a_step_uses_the_sums_taken_ahead() {
        // Sums made unusable (NaN) after the check reach the velocities: the
        // step took them, instead of a pass over the pairs of its own.
        let mut a = dam_break(30);
        assert_eq!(a.warm.next_for, Some(a.step), "no sums taken ahead");
        for t in &mut a.warm.next {
            t.visc = Vec2::NAN;
        }
        let (v, _) = start_of_step(&mut a, 1e-3);
        assert!(
            v.iter().all(|v| v.is_nan()),
            "the sums taken ahead were not used"
        );
    }

    #[test]
    fn an_interaction_force_makes_the_sums_anew() {
        // A force that moves some particles and not others changes vᵢ − vⱼ
        // after the check: the step makes its own sums, the same bits as
        // a step that had none taken ahead.
        let mut a = dam_break(30);
        assert_eq!(a.warm.next_for, Some(a.step), "no sums taken ahead");
        a.set_forces(&[PointForce {
            center: Vec2::new(0.5, 0.5),
            radius: 0.3,
            strength: 50.0,
        }]);
        let mut b = a.clone();
        b.warm.next_for = None;
        // Were they used, these would show.
        for t in &mut a.warm.next {
            t.visc = Vec2::NAN;
        }
        let dt = 1e-3;
        assert!(start_of_step(&mut a, dt) == start_of_step(&mut b, dt));
    }
}

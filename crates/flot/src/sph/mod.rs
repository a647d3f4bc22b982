//! Weakly compressible SPH: the seed's solver (sections 2.2.4 and 3.2.4), corrected.
//!
//! One step, as in the seed's list of eight steps:
//! 1. external forces (gravity, interaction) on velocities;
//! 2. predicted positions x* = x + v·dt;
//! 3. neighbours of x*: a list with a skin over a cell grid (counting sort,
//!    storage reordered by cell), both rebuilt only when a particle has moved
//!    half the skin (see `verlet`);
//! 4. density (self included) and Tait pressure at x*; with continuity
//!    density ([`DensityMethod::Continuity`]) the density is integrated
//!    instead, its rate summed in step 5's pass;
//! 5. pressure and viscous accelerations at x*;
//! 6. velocity update; 7. position update and wall collisions.
//!
//! Departures from the seed, each for a reason proven by a test:
//! * kernel normalisation is the 2D one (see [`crate::kernels`]);
//! * the pressure force is Monaghan's symmetric form −Σ mⱼ(pᵢ/ρᵢ² + pⱼ/ρⱼ²)∇Wᵢⱼ
//!   (Monaghan 1992, eq. 3.3), which conserves momentum, instead of the seed's
//!   mixed (Pᵢ + Pⱼ)/(2ρⱼ) form applied as a force without dividing by ρᵢ;
//! * viscosity uses velocity *differences* (Morris et al. 1997, eq. 8, plus Monaghan
//!   1992 artificial viscosity): the seed's Σ(vⱼ + vᵢ) is not Galilean invariant and
//!   accelerates a uniformly moving fluid (test `uniform_flow_feels_no_viscosity`);
//! * the Tait equation gives p < 0 for ρ < ρ₀, contrary to the seed's claim; negative
//!   pressure is clamped by default ([`NegativePressure`]).

mod boundary;
mod pairs;
mod params;
mod verlet;

pub use params::{DensityMethod, NegativePressure, SphMethod, SphParams, WallMode, WallVelocity};

use crate::counters::Counters;
use crate::diagnostics::{Diagnostics, density_errors, energies};
use crate::error::{SceneError, SimError};
use crate::kernels::{CubicSpline, Kernel, KernelKind, Spiky, WendlandC2};
use crate::lanes::{
    Half, Lane, Lanes, Pack, fill_lanes, for_each_chunk, gather_half, lane, low, recip, rsqrt,
    total, widen,
};
use crate::neighbours::{Band, CellGrid, PeriodicImages, gather, wrap_x};
use crate::scene::{Domain, Scene, SolverConfig};
use crate::sim::{ParticleView, PointForce, Solver};
use boundary::Boundary;
use glam::Vec2;
use rayon::prelude::*;
use std::ops::Range;
use verlet::{ListTerm, Record, StagedTerm, VerletList, field, pairs_in};

/// What [`SphSolver::walls_and_checks`] integrates before its clamp and checks.
#[derive(Debug, Clone, Copy)]
enum Integrate {
    /// Nothing: the positions are final.
    Nothing,
    /// x ← x + v·dt, the velocities final (DFSPH).
    Positions(f32),
    /// v ← v + a·dt, then x ← x + v·dt (WCSPH).
    Both(f32),
}

const PHASES: &[&str] = &[
    "external forces + predict",
    "neighbours",
    "density",
    "wall pressure",
    "forces",
    "integrate + walls + checks",
];

/// Cells per kernel support radius in the neighbour grids (see [`crate::neighbours`]):
/// h/2 cells, 5 rows of 5 cells, are 7% faster than h cells with the packed loops.
const GRID_SUB: usize = 2;

/// Cell rows per band of the symmetric pair passes (see [`CellGrid::bands`]):
/// fixed, so that the order of additions, hence the result, does not depend on
/// the thread count.
const BAND_ROWS: usize = 4;

/// Minimum particles per rayon task: below this, splitting costs more than it gains.
const MIN_CHUNK: usize = 512;

/// Index ranges of one neighbour lookup (see [`CellGrid::neighbour_ranges`]).
const NEAR: usize = 2 * crate::neighbours::MAX_REACH + 1;

/// A domain periodic in x: the fluid's images across the seam
/// ([`PeriodicImages`]) with their fields for the SIMD loops, refreshed from
/// their sources before each pass that reads them.
#[derive(Debug, Clone)]
struct Periodic {
    images: PeriodicImages,
    /// Image positions, and the sources' velocities, masses, p/ρ² and 1/ρ.
    lanes: Lanes,
    scratch_v: Vec<Vec2>,
    scratch_m: Vec<f32>,
}

impl Periodic {
    /// Rebuilds the images of the sorted particles at `x` with velocities `v`
    /// and masses `m` (p/ρ² and 1/ρ follow in [`Periodic::refresh`]).
    fn build(&mut self, x: &[Vec2], v: &[Vec2], m: &[f32]) {
        self.images.build(x);
        gather(v, &self.images.source, &mut self.scratch_v);
        gather(m, &self.images.source, &mut self.scratch_m);
        self.lanes
            .load(&self.images.x, &self.scratch_v, &self.scratch_m);
    }

    /// Copies p/ρ² and 1/ρ from the sources' records.
    fn refresh(&mut self, rec: &[Record]) {
        for (k, &src) in self.images.source.iter().enumerate() {
            self.lanes.p_over_rho2[k] = rec[src as usize][field::P_OVER_RHO2];
            self.lanes.inv_rho[k] = rec[src as usize][field::INV_RHO];
        }
    }

    /// The image index ranges near `p` (none away from the seam).
    #[inline(always)]
    fn ranges_near(&self, p: Vec2) -> Option<[Range<usize>; NEAR]> {
        self.images.ranges_near(p)
    }
}

/// Copy of the persistent state, for rollback on instability.
#[derive(Debug, Clone, Default)]
struct Backup {
    x: Vec<Vec2>,
    v: Vec<Vec2>,
    mass: Vec<f32>,
    id: Vec<u32>,
    /// Continuity density: state, not derived.
    density: Vec<f32>,
    density_ready: bool,
    time: f64,
    step: u64,
}

/// The SPH solver. Persistent state (`x`, `v`, `mass`, `id`) is kept apart
/// from per-step derived fields (`density`, `pressure`) and scratch buffers.
#[derive(Clone)]
pub struct SphSolver {
    params: SphParams,
    domain: Domain,
    gravity: Vec2,
    // Persistent state, stored in cell order.
    x: Vec<Vec2>,
    v: Vec<Vec2>,
    mass: Vec<f32>,
    id: Vec<u32>,
    next_id: u32,
    time: f64,
    step: u64,
    // Derived each step (at the predicted positions); with continuity density,
    // `density` is state, integrated in time, valid once `density_ready`.
    density: Vec<f32>,
    density_ready: bool,
    pressure: Vec<f32>,
    /// Fluid pairs found by the last density pass (each unordered pair once).
    fluid_pairs: u64,
    /// DFSPH factor αᵢ (Bender & Koschier 2017, eq. 11), at the current positions.
    alpha: Vec<f32>,
    /// DFSPH: density and α are valid for the current positions and order.
    dfsph_ready: bool,
    /// DFSPH: what the last step's solves did.
    stats: dfsph::SolveStats,
    /// DFSPH: the step's neighbour lists with their kernel values.
    lists: pairs::PairLists,
    /// DFSPH: the previous step's κ, to warm-start the solves.
    warm: dfsph::WarmStart,
    // Scratch.
    /// x* (DFSPH: x), v, m, then p/ρ² and 1/ρ in SIMD-friendly arrays, for the neighbour loops.
    lanes: Lanes,
    /// WCSPH: the predicted positions x*. DFSPH does not use it.
    x_pred: Vec<Vec2>,
    /// DFSPH: each particle's non-pressure acceleration (its step bound reads the largest).
    accel: Vec<Vec2>,
    /// WCSPH: the force pass's sums, interleaved: ax, ay, Dρ/Dt (continuity), pad.
    accel_sums: Vec<[f32; 4]>,
    scratch_a: Vec<f32>,
    scratch_b: Vec<f32>,
    order: Vec<u32>,
    /// Row bands of the symmetric pair passes, rebuilt with the cell sort.
    bands: Vec<Band>,
    /// WCSPH: the neighbour list and its gather records.
    verlet: VerletList,
    scratch_v2: Vec<Vec2>,
    scratch_vv: Vec<(Vec2, Vec2)>,
    scratch_f: Vec<f32>,
    /// DFSPH: the density solve's check after its last sweep.
    scratch_check: Vec<f32>,
    /// DFSPH: the mass above each cell of its column.
    scratch_cells: Vec<f32>,
    scratch_u: Vec<u32>,
    grid: CellGrid,
    boundary: Boundary,
    /// Images across the seam when the domain is periodic in x.
    periodic: Option<Periodic>,
    forces: Vec<PointForce>,
    // Step control.
    dt: f32,
    max_speed: f32,
    max_accel: f32,
    dt_scale: f32,
    good_steps: u32,
    backup: Option<Backup>,
    /// Pair interactions found by the last density summation (DFSPH: the last
    /// list build). With continuity density that is the last re-initialisation,
    /// at most `density_reinit` steps ago (the start, when that is 0): its force
    /// pass does not count them.
    pairs: u64,
    counters: Counters,
}

/// DFSPH's bound on the step from the largest non-pressure acceleration `a`
/// (gravity at least): Δt ≤ ½√(ε Δx / a), ε = `peak_density_tolerance`, so
/// that a step's fall under `a` moves a particle by a quarter of ε·Δx at most.
///
/// Without it DFSPH's step was capped at `max_dt` (5 ms) only. From rest
/// with p = 0, a column falls onto its bottom rows while Jacobi-like sweeps (as they were)
/// carry the pressure up it about one neighbour per iteration, and at fine
/// spacing 5 ms (2.5 ms where frames halved it) let the start go wrong: the dam
/// break at Δx = 0.005 m (400 rows) reached 35% density error and 17 kJ of
/// kinetic energy by t = 0.03 s, unreported, against 66 J at Δx = 0.01 m with
/// 1 ms steps; at Δx = 0.01 m a jet reached 4.3 m/s at t = 0.04 s (1.2 m/s with
/// 1 or 2 ms steps). With this bound (under gravity and the default ε: 0.98,
/// 1.4, 1.6 ms at Δx = 0.005, 0.01, 0.0141 m), the kinetic energy at t = 0.01 to 0.05 s agrees within 3.1% at
/// all three spacings, and the peer run (10k, 0.5 s) takes 498 steps instead
/// of 471 in the same time: the start's steps need fewer iterations. Coarse
/// scenes keep their long steps (2.8 ms at Δx = 0.04 m, `max_dt` from
/// Δx = 0.13 m).
fn dfsph_fall_dt(p: &SphParams, a: f32) -> f32 {
    0.5 * (p.peak_density_tolerance * p.spacing / a).sqrt()
}

impl std::fmt::Debug for SphSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SphSolver")
            .field("particles", &self.x.len())
            .field("time", &self.time)
            .finish()
    }
}

/// Rest-density lattice sum Σⱼ W(|xᵢ − xⱼ|) over an infinite lattice dx × dy:
/// particle masses are ρ₀ / this sum so that a lattice starts exactly at ρ₀,
/// instead of the few-percent kernel-sum error that would start it with a
/// pressure shock.
fn lattice_sum<K: Kernel>(k: &K, dx: f32, dy: f32) -> f32 {
    let h = k.support();
    let nx = (h / dx).ceil() as i32 + 1;
    let ny = (h / dy).ceil() as i32 + 1;
    let mut s = 0.0;
    for i in -nx..=nx {
        for j in -ny..=ny {
            s += k.w(Vec2::new(i as f32 * dx, j as f32 * dy).length());
        }
    }
    s
}

/// Runs `f` with the concrete kernel type of `kind` (static dispatch in hot loops).
macro_rules! with_kernel {
    ($kind:expr, $h:expr, |$k:ident| $body:expr) => {
        match $kind {
            KernelKind::Spiky => {
                let $k = Spiky::new($h);
                $body
            }
            KernelKind::CubicSpline => {
                let $k = CubicSpline::new($h);
                $body
            }
            KernelKind::WendlandC2 => {
                let $k = WendlandC2::new($h);
                $body
            }
        }
    };
}

mod dfsph;

/// Pairs found by a density pass.
#[derive(Debug, Clone, Copy, Default)]
struct PairCount {
    /// Unordered fluid–fluid pairs.
    fluid: u64,
    /// Fluid–wall pairs.
    wall: u64,
}

/// Summation density at the positions in `lanes` (sorted), self and wall
/// particles included: ρᵢ = mᵢW(0) + Σⱼ mⱼWᵢⱼ + Σ_b m_bW_ib (Akinci et al. 2012,
/// eq. 5). Each fluid pair is evaluated once, W being symmetric.
fn summation_density<K: Kernel>(
    k: &K,
    verlet: &mut VerletList,
    bands: &[Band],
    periodic: Option<&Periodic>,
    density: &mut Vec<f32>,
) -> PairCount {
    // Zero, then the pairs with the self term mᵢW(0) (`Summation::own`), then
    // the walls. The self term was a pass of its own, which read every
    // record for its mass: 0.12 ms of a 10.9 ms step at 100k (one thread).
    density.clear();
    density.resize(verlet.rec.len(), 0.0);
    // W of particle i's neighbours at offsets (dx, dy) (of either width),
    // masked to real neighbours, the mask, r² and r.
    fn kernel_at<L: Lane, K: Kernel>(k: &K, dx: L, dy: L, valid: L) -> (L, L, L, L) {
        let r2 = dx * dx + dy * dy;
        let h = k.support();
        let ok = valid & r2.lt(L::splat(h * h));
        // √r² by the hardware square root (correctly rounded), not r²·rsqrt(r²):
        // the estimate and its Newton step were six dependent operations on the
        // pass's critical path, and the pass is bound by that latency, not by its
        // instruction count: density 6.0–6.2 → 4.3–4.4 ms per step at 100k, one
        // thread, 2026-12-22 (the force pass, which needs 1/r as well, gained
        // nothing from √ and a reciprocal).
        let r = r2.sqrt();
        (ok.select(k.w_pack(r), L::ZERO), ok, r2, r)
    }
    /// ρᵢ += mⱼW, ρⱼ += mᵢW over list pairs.
    #[derive(Clone, Copy)]
    struct Summation<K> {
        k: K,
        /// W(0).
        w0: f32,
        /// r² below which a pair has no direction (as in [`ForceTerm`]).
        r2_min: f32,
    }
    impl<K: Kernel> ListTerm<1> for Summation<K> {
        #[inline(always)]
        fn eval<L: Lane>(
            &self,
            me: &Record,
            rec: &[Record],
            js: &[u32],
            valid: L,
        ) -> ([L; 1], [L; 1], L, L) {
            let nb = L::gather_records(rec, js);
            let dx = L::splat(me[field::X]) - nb[field::X];
            let dy = L::splat(me[field::Y]) - nb[field::Y];
            let (w, ok, r2, r) = kernel_at(&self.k, dx, dy, valid);
            // The force pass's kernel factor (dW/dr)/r, kept in the list
            // ([`StagedTerm::KEPT`]): here r is at hand and the division is
            // off the sum's chain; in the force pass it was the estimate of
            // 1/r, its Newton step and dW/dr, some twenty instructions of a
            // chunk's two hundred. At 100k, one thread, alternated (Zen 3
            // VM, 2026-12-22): forces 5.5–5.6 → 4.37–4.46 ms, density 3.9 →
            // 4.3 ms, 9.1–9.3 → 9.7–9.9 M particle-steps/s. The same pairs:
            // r ≈ 0 (a padding lane, or coincident particles) has no direction.
            let dir = valid & L::splat(self.r2_min).lt(r2);
            let g = dir.select(self.k.dw_pack(r) / r, L::ZERO);
            ([w * nb[field::M]], [w * L::splat(me[field::M])], ok, g)
        }
        #[inline(always)]
        fn own(&self, me: &Record) -> [f32; 1] {
            [me[field::M] * self.w0]
        }
    }
    let fluid = verlet.symmetric_pass(
        bands,
        [&mut density[..]],
        &Summation {
            k: *k,
            w0: k.w(0.0),
            r2_min: R2_MIN * k.support() * k.support(),
        },
    );
    let kernel = |i: usize, base: usize, valid: Pack, o: &Lanes| {
        let me = &verlet.rec[i];
        let dx = Pack::splat(me[field::X]) - lane(&o.x, base);
        let dy = Pack::splat(me[field::Y]) - lane(&o.y, base);
        kernel_at(k, dx, dy, valid)
    };
    // Σ m_b W_ib over one-sided neighbours `o` (periodic images) in
    // `ranges` of particle i, and how many there were.
    // Called only where there are ranges: the closure is compiled out of line,
    // and handing it empty ranges through the stack for every particle was 2 ms
    // of a 34 ms step at 100k (one thread).
    let one_sided = |i: usize, ranges: [Range<usize>; NEAR], o: &Lanes| {
        let mut acc = Pack::ZERO;
        let mut hits = 0;
        for r in ranges {
            for_each_chunk(r, |base, valid| {
                let (w, ok, ..) = kernel(i, base, valid, o);
                acc += w * lane(&o.m, base);
                hits += ok.to_bitmask().count_ones() as u64;
            });
        }
        (total(acc), hits)
    };
    // Walls: only the particles that can reach them (the list's), their sums
    // in parallel, added in order.
    // Each over its wall candidates, listed at the build, four at a time
    // (through the wall grid's ranges, in packs of eight, the walls were
    // 0.21 ms of a 10 ms step at 100k, one thread).
    let (near, starts, cands) = (&verlet.near_wall, &verlet.near_start, &verlet.near_j);
    let (rec, wall_rec) = (&verlet.rec, &verlet.wall_rec);
    let sums = &mut verlet.wall_density;
    let all = Half::index().lt(Half::splat(4.0));
    sums.clear();
    sums.par_extend(near.par_iter().enumerate().with_min_len(64).map(|(q, &i)| {
        let me = &rec[i as usize];
        let (mut acc, mut hits) = (Half::ZERO, 0);
        for j4 in cands[starts[q] as usize..starts[q + 1] as usize].chunks_exact(4) {
            let nb = Half::gather_records(wall_rec, j4);
            let dx = Half::splat(me[field::X]) - nb[field::X];
            let dy = Half::splat(me[field::Y]) - nb[field::Y];
            let (w, ok, ..) = kernel_at(k, dx, dy, all);
            acc += w * nb[field::M];
            hits += pairs_in(ok.bitmask());
        }
        (acc.sum(), hits)
    }));
    let mut wall = 0;
    for (&i, &(sum, hits)) in near.iter().zip(sums.iter()) {
        density[i as usize] += sum;
        wall += hits;
    }
    // The images across a periodic seam, in a pass of their own so that the
    // loop above stays as it is without one: each particle gathers its own
    // share (the image's source gathers the other half).
    let seam: u64 = periodic.map_or(0, |per| {
        density
            .par_iter_mut()
            .enumerate()
            .with_min_len(MIN_CHUNK)
            .map(|(i, rho)| {
                let (sum, hits) = per
                    .ranges_near(Vec2::new(verlet.rec[i][field::X], verlet.rec[i][field::Y]))
                    .map_or((0.0, 0), |r| one_sided(i, r, &per.lanes));
                *rho += sum;
                hits
            })
            .sum()
    });
    // Each pair across the seam was seen from both of its particles.
    PairCount {
        fluid: fluid + seam / 2,
        wall,
    }
}

/// Tait p = B((ρ/ρ₀)^γ − 1) (Monaghan 1994, eq. 2.2; Becker & Teschner 2007,
/// eq. 7) of each `density`, clamped at zero unless tension is allowed, into
/// `pressure` and the records' p/ρ², 1/ρ and ρ (and the periodic images').
fn tait_pressure(
    p: &SphParams,
    density: &[f32],
    pressure: &mut Vec<f32>,
    rec: &mut [Record],
    periodic: Option<&mut Periodic>,
) {
    let (inv_rho0, b, gamma) = (1.0 / p.rest_density, p.stiffness(), p.gamma);
    let clamp = p.negative_pressure == NegativePressure::Clamp;
    // (ρ/ρ₀)^γ by multiplications for the usual γ = 7: powf was 5% of a step.
    let tait_power = |x: f32| {
        if gamma == 7.0 {
            let x2 = x * x;
            x2 * x2 * x2 * x
        } else {
            x.powf(gamma)
        }
    };
    pressure.resize(density.len(), 0.0);
    pressure
        .par_iter_mut()
        .zip(density.par_iter())
        .zip(rec.par_iter_mut())
        .with_min_len(MIN_CHUNK)
        .for_each(|((pr, &rho), rec)| {
            // One division, not three (ρ/ρ₀, p/ρ², 1/ρ): the density phase
            // 3.78–3.80 → 3.72–3.73 ms at 100k, one thread (2026-12-22).
            let inv_rho = 1.0 / rho;
            let mut pi = b * (tait_power(rho * inv_rho0) - 1.0);
            if clamp {
                pi = pi.max(0.0);
            }
            *pr = pi;
            rec[field::P_OVER_RHO2] = pi * inv_rho * inv_rho;
            rec[field::INV_RHO] = inv_rho;
            rec[field::RHO] = rho;
        });
    if let Some(per) = periodic {
        per.refresh(rec);
    }
}

/// The force pair term Sᵢⱼ, antisymmetric (Sⱼᵢ = −Sᵢⱼ): aᵢ += mⱼSᵢⱼ, aⱼ −= mᵢSᵢⱼ.
/// Pressure (Monaghan 1992, eq. 3.3) with Π (eq. 4.1), and Morris et al. (1997,
/// eq. 8) ν (1/ρᵢ + 1/ρⱼ) (xᵢⱼ·∇Wᵢⱼ)/(r² + η²) vᵢⱼ. Walls are neighbours with zero
/// velocity, so they take part in the artificial viscosity (as DualSPHysics does:
/// a numerical wall friction) and in no-slip.
/// One term for the fluid pass and the one-sided wall and image passes.
/// The neighbours' fields a force term reads, as lanes.
struct Neighbours<L> {
    x: L,
    y: L,
    vx: L,
    vy: L,
    inv_rho: L,
    p_over_rho2: L,
}

/// What the force term finds for a pair (or lanes of pairs): the term Sᵢⱼ,
/// and the parts the continuity equation reuses.
struct PairTerm<L> {
    sx: L,
    sy: L,
    /// xᵢⱼ = xᵢ − xⱼ.
    dx: L,
    dy: L,
    /// g = (dW/dr)/r, so that ∇ᵢWᵢⱼ = g·xᵢⱼ; zero beyond the support.
    g: L,
    /// vᵢⱼ·xᵢⱼ.
    v_dot_x: L,
    /// rᵢⱼ².
    r2: L,
}

/// Pairs closer than √(this)·h have no direction: their kernel factor
/// (dW/dr)/r is taken as zero.
const R2_MIN: f32 = 1e-12;

#[derive(Clone, Copy)]
struct ForceTerm<'a, K> {
    /// By value, as are the constants below: a pass copies the term into a
    /// local, whose fields then stay in registers (through a reference they
    /// were reloaded after every store into the neighbours' sums, which might
    /// alias them).
    k: K,
    /// The fluid particles' records (the particle i side of every term).
    rec: &'a [Record],
    r2_min: f32,
    h2: Pack,
    eta2: f32,
    half_alpha_c_l: f32,
    nu: f32,
}

impl<'a, K: Kernel> ForceTerm<'a, K> {
    fn new(k: &'a K, rec: &'a [Record], p: &SphParams, alpha: f32) -> Self {
        let h = k.support();
        let l = 0.5 * h;
        ForceTerm {
            k: *k,
            rec,
            r2_min: R2_MIN * h * h,
            h2: Pack::splat(h * h),
            eta2: 0.01 * l * l,
            // Π uses 1/ρ̄ᵢⱼ = 2/(ρᵢ + ρⱼ), taken as ½(1/ρᵢ + 1/ρⱼ): equal to O((Δρ/ρ)²),
            // below 1e-4 in WCSPH, and it saves a division per pair.
            half_alpha_c_l: 0.5 * alpha * p.effective_sound_speed() * l,
            nu: p.viscosity,
        }
    }

    /// (Sᵢⱼ)ₓ, (Sᵢⱼ)ᵧ of fluid particle `i` against the chunk of `o` (the
    /// one-sided neighbours' lanes: walls, periodic images) at `base`, zero
    /// outside the mask `valid` and for r ≥ h; `None` when no lane of the chunk
    /// is a neighbour (the branch is cheap next to the term it skips: in the
    /// cell-row fluid pass this took the force phase at 100k particles from
    /// 16.5 to 13.2 ms). A chunk whose neighbours all sit in its low half is
    /// evaluated on four lanes.
    #[inline(always)]
    fn eval(&self, i: usize, base: usize, valid: Pack, o: &Lanes) -> Option<PairTerm<Pack>> {
        let me = &self.rec[i];
        let dx = Pack::splat(me[field::X]) - lane(&o.x, base);
        let dy = Pack::splat(me[field::Y]) - lane(&o.y, base);
        let near = (valid & (dx * dx + dy * dy).simd_lt(self.h2)).to_bitmask();
        if near == 0 {
            return None;
        }
        if near >> 4 == 0 {
            let t = self.term::<Half>(i, base, low(valid), o);
            let t = PairTerm {
                sx: widen(t.sx),
                sy: widen(t.sy),
                dx: widen(t.dx),
                dy: widen(t.dy),
                g: widen(t.g),
                v_dot_x: widen(t.v_dot_x),
                r2: widen(t.r2),
            };
            return Some(t);
        }
        Some(self.term::<Pack>(i, base, valid, o))
    }

    /// The term on the lanes of `L` from `base`, masked by `valid`.
    #[inline(always)]
    fn term<L: Lane>(&self, i: usize, base: usize, valid: L, o: &Lanes) -> PairTerm<L> {
        let nb = Neighbours {
            x: L::load(&o.x, base),
            y: L::load(&o.y, base),
            vx: L::load(&o.vx, base),
            vy: L::load(&o.vy, base),
            inv_rho: L::load(&o.inv_rho, base),
            p_over_rho2: L::load(&o.p_over_rho2, base),
        };
        self.term_with(&self.rec[i], valid, nb)
    }

    /// The term of the particle with record `me` against the neighbours `nb`,
    /// masked by `valid`.
    #[inline(always)]
    fn term_with<L: Lane>(&self, me: &Record, valid: L, nb: Neighbours<L>) -> PairTerm<L> {
        let geo = self.geometry(me, valid, [nb.x, nb.y, nb.vx, nb.vy]);
        self.finish(me, &geo, nb.inv_rho, nb.p_over_rho2)
    }

    /// The part of the term that needs the neighbours' positions and
    /// velocities `xv` (x, y, vx, vy) only.
    #[inline(always)]
    fn geometry<L: Lane>(&self, me: &Record, valid: L, xv: [L; 4]) -> PairGeometry<L> {
        self.geometry_with(me, xv, |r2| {
            // One mask, on the kernel factor g, which every term carries: lanes
            // outside the range or at r ≈ 0 (non-finite g) become zero; beyond the
            // support dW/dr is already zero.
            let ok = valid & L::splat(self.r2_min).lt(r2);
            let inv_r = rsqrt(r2);
            ok.select(self.k.dw_pack(r2 * inv_r) * inv_r, L::ZERO)
        })
    }

    /// [`ForceTerm::geometry`] with the kernel factor g from `g(r²)`.
    #[inline(always)]
    fn geometry_with<L: Lane>(
        &self,
        me: &Record,
        xv: [L; 4],
        g: impl FnOnce(L) -> L,
    ) -> PairGeometry<L> {
        let dx = L::splat(me[field::X]) - xv[0];
        let dy = L::splat(me[field::Y]) - xv[1];
        let r2 = dx * dx + dy * dy;
        let g = g(r2);
        let inv_d = recip(r2 + L::splat(self.eta2));
        let vx = L::splat(me[field::VX]) - xv[2];
        let vy = L::splat(me[field::VY]) - xv[3];
        PairGeometry {
            dx,
            dy,
            vx,
            vy,
            r2,
            g,
            inv_d,
            v_dot_x: vx * dx + vy * dy,
        }
    }

    /// [`ForceTerm::geometry`] against four list neighbours, every lane valid:
    /// a padding lane pairs the particle with itself, at r = 0, which the mask
    /// on r² leaves out (and a lane mask per chunk was five instructions of
    /// its ~220).
    #[inline(always)]
    fn list_geometry(&self, me: &Record, xv: [Half; 4]) -> PairGeometry<Half> {
        self.geometry(me, Half::index().lt(Half::splat(4.0)), xv)
    }

    /// The term from its geometry and the neighbours' 1/ρ and p/ρ².
    #[inline(always)]
    fn finish<L: Lane>(
        &self,
        me: &Record,
        geo: &PairGeometry<L>,
        inv_rho: L,
        p_over_rho2: L,
    ) -> PairTerm<L> {
        let PairGeometry {
            dx,
            dy,
            vx,
            vy,
            r2,
            g,
            inv_d,
            v_dot_x,
        } = *geo;
        let irs = L::splat(me[field::INV_RHO]) + inv_rho;
        let mu = v_dot_x.min(L::ZERO) * inv_d;
        let coef = g
            * (L::splat(me[field::P_OVER_RHO2]) + p_over_rho2
                - L::splat(self.half_alpha_c_l) * mu * irs);
        let visc = g * L::splat(self.nu) * irs * r2 * inv_d;
        PairTerm {
            sx: visc * vx - coef * dx,
            sy: visc * vy - coef * dy,
            dx,
            dy,
            g,
            v_dot_x,
            r2,
        }
    }
}

/// The part of a force term that needs positions and velocities only.
#[derive(Clone, Copy)]
struct PairGeometry<L> {
    dx: L,
    dy: L,
    /// vᵢⱼ.
    vx: L,
    vy: L,
    r2: L,
    /// (dW/dr)/r, masked.
    g: L,
    /// 1/(r² + η²).
    inv_d: L,
    v_dot_x: L,
}

impl<K: Kernel> StagedTerm<2> for ForceTerm<'_, K> {
    type Stage = PairGeometry<Half>;
    const EMPTY: Self::Stage = PairGeometry {
        dx: Half::ZERO,
        dy: Half::ZERO,
        vx: Half::ZERO,
        vy: Half::ZERO,
        r2: Half::ZERO,
        g: Half::ZERO,
        inv_d: Half::ZERO,
        v_dot_x: Half::ZERO,
    };
    const KEPT: bool = true;
    #[inline(always)]
    fn first(&self, me: &Record, nb: [Half; 4], g: Half) -> Self::Stage {
        self.geometry_with(me, nb, |_| g)
    }
    #[inline(always)]
    fn second(&self, me: &Record, s: &Self::Stage, nb: [Half; 4]) -> ([Half; 2], [Half; 2]) {
        let off = field::INV_RHO;
        let t = self.finish(
            me,
            s,
            nb[field::INV_RHO - off],
            nb[field::P_OVER_RHO2 - off],
        );
        let (mj, mi) = (nb[field::M - off], Half::splat(me[field::M]));
        ([mj * t.sx, mj * t.sy], [-(mi * t.sx), -(mi * t.sy)])
    }
}

impl<K: Kernel> StagedTerm<3> for ContinuityTerm<'_, K> {
    type Stage = PairGeometry<Half>;
    const EMPTY: Self::Stage = <ForceTerm<'_, K> as StagedTerm<2>>::EMPTY;
    /// Continuity density does not run the summation pass every step.
    const KEPT: bool = false;
    #[inline(always)]
    fn first(&self, me: &Record, nb: [Half; 4], _: Half) -> Self::Stage {
        self.force.list_geometry(me, nb)
    }
    #[inline(always)]
    fn second(&self, me: &Record, s: &Self::Stage, nb: [Half; 4]) -> ([Half; 3], [Half; 3]) {
        let off = field::INV_RHO;
        let inv_rho_j = nb[field::INV_RHO - off];
        let t = self
            .force
            .finish(me, s, inv_rho_j, nb[field::P_OVER_RHO2 - off]);
        let (mj, mi) = (nb[field::M - off], Half::splat(me[field::M]));
        let (rho_i, rho_j) = (Half::splat(me[field::RHO]), nb[field::RHO - off]);
        let flux = t.g * t.v_dot_x;
        let hydrostatic =
            Half::splat(self.hydrostatic.x) * t.dx + Half::splat(self.hydrostatic.y) * t.dy;
        let diff = t.g * Half::splat(self.diffusion) * (rho_i - rho_j - hydrostatic);
        let rate_i = mj * inv_rho_j * (rho_i * flux + diff);
        let rate_j = mi * Half::splat(me[field::INV_RHO]) * (rho_j * flux - diff);
        (
            [mj * t.sx, mj * t.sy, rate_i],
            [-(mi * t.sx), -(mi * t.sy), rate_j],
        )
    }
}

/// The force term with the continuity equation's density rate summed along:
/// Dρᵢ/Dt = ρᵢ Σⱼ Vⱼ vᵢⱼ·∇ᵢWᵢⱼ with Vⱼ = mⱼ/ρⱼ (Colagrossi & Landrini 2003;
/// the same for j, both signs flipping), plus the δ-SPH diffusion
/// 2δℓc Σⱼ (ρⱼ − ρᵢ)(xⱼᵢ·∇ᵢWᵢⱼ)/r² Vⱼ (Molteni & Colagrossi 2009),
/// which with ∇ᵢWᵢⱼ = g·xᵢⱼ is 2δℓc Σⱼ g(ρᵢ − ρⱼ)Vⱼ, antisymmetric but for the
/// volumes. The form ρᵢ Σⱼ Vⱼ… rather than Σⱼ mⱼ… (Monaghan 1992): its
/// rate is proportional to ρᵢ, as −ρ∇·v is, so a free-surface particle in an
/// expanding splash tends to zero density instead of crossing it (the mⱼ form
/// drove a tank at rest to a negative density at t = 0.46 s).
///
/// One pass gives the force and the rate from the same velocities vⁿ, so
/// ρⁿ⁺¹ = ρⁿ + Δt·R(vⁿ) with vⁿ⁺¹ = vⁿ + Δt·a(ρⁿ) is forward Euler on the
/// acoustic pair (ρ, v), which grows by √(1 + (ωΔt)²) a step: without a
/// remedy a tank at rest blew up in 0.3 s. The symplectic update takes
/// R(vⁿ⁺¹) = R(vⁿ) + Δt·R(aⁿ), and for the pressure acceleration of linear
/// acoustics R(a) = −ρ∇·a = c²∇²ρ: a density diffusion of coefficient c²Δt,
/// added to δ-SPH's δℓc in the same Laplacian (Brookshaw 1985:
/// ∇²f ≈ 2Σⱼ Vⱼ(fᵢ − fⱼ)g). Both act on ρ − ρᴴ, the departure from the
/// hydrostatic density ρᴴ (linearised, ρᴴᵢ − ρᴴⱼ = ρ₀ G·xᵢⱼ/c², as Fourtakis et
/// al. 2019 correct δ-SPH), whose Laplacian is not zero at a free surface or wall
/// where the kernel is cut; as R(a) is zero in a tank at rest, so is this.
#[derive(Clone, Copy)]
struct ContinuityTerm<'a, K> {
    force: ForceTerm<'a, K>,
    /// 2(δℓc + c²Δt) (m²/s).
    diffusion: f32,
    /// ρ₀G/c² (kg/m⁴): ρᴴᵢ − ρᴴⱼ = hydrostatic·xᵢⱼ.
    hydrostatic: Vec2,
}

impl SphSolver {
    /// Builds the initial state of an SPH scene.
    pub fn new(scene: &Scene) -> Result<Self, SceneError> {
        let SolverConfig::Sph(params) = &scene.solver else {
            return Err(SceneError::invalid("solver.kind", "not an SPH scene"));
        };
        let params = params.clone();
        let h = params.support_radius();
        let domain = scene.domain;
        let mut x = Vec::new();
        let mut v = Vec::new();
        let mut mass = Vec::new();
        for b in &scene.blocks {
            let (pts, area) = b.particles(params.spacing);
            let m = match b.init {
                crate::scene::InitMode::Grid => {
                    let s = area.sqrt();
                    with_kernel!(params.kernel, h, |k| params.rest_density
                        / lattice_sum(&k, s, s))
                }
                crate::scene::InitMode::Random => params.rest_density * area,
            };
            // Start in hydrostatic equilibrium rather than at ρ₀ with p = 0 (which
            // makes the column fall and ring before it flows): each particle gets the
            // Tait density of the pressure ρ₀g·depth below its block's top, through
            // its mass, so the summation density reproduces it.
            let g = Vec2::from(scene.gravity);
            // DFSPH is incompressible: its rest state is ρ₀ at every depth.
            let vertical = g.x == 0.0 && g.y < 0.0 && params.method == SphMethod::Wcsph;
            let top = b.y + b.height;
            for p in pts {
                let depth = if vertical { (top - p.y).max(0.0) } else { 0.0 };
                let ratio = (1.0 + params.rest_density * -g.y * depth / params.stiffness())
                    .powf(1.0 / params.gamma);
                // Keep initial positions inside the walls.
                x.push(p.clamp(Vec2::ZERO, domain.max()));
                v.push(Vec2::from(b.velocity));
                mass.push(m * ratio);
            }
        }
        let n = x.len();
        let boundary = match params.walls {
            WallMode::Particles => with_kernel!(params.kernel, h, |k| Boundary::new(
                &domain,
                params.spacing,
                &k,
                params.rest_density,
                params.periodic_x
            )),
            WallMode::Clamp => Boundary::empty(&domain, h),
        };
        let pad = Vec2::splat(h);
        // Periodic scenes rebuild their images, hence the list, every step:
        // no skin there.
        let radius = if params.periodic_x {
            h
        } else {
            params.search_radius()
        };
        let grid = CellGrid::subdivided(-pad, domain.max() + pad, radius, GRID_SUB);
        let periodic = params.periodic_x.then(|| {
            for p in &mut x {
                *p = wrap_x(*p, domain.width);
            }
            Periodic {
                images: PeriodicImages::new(domain.width, h, grid.clone()),
                lanes: Lanes::default(),
                scratch_v: Vec::new(),
                scratch_m: Vec::new(),
            }
        });
        let mut s = SphSolver {
            grid,
            periodic,
            gravity: Vec2::from(scene.gravity),
            domain,
            x,
            v,
            mass,
            id: (0..n as u32).collect(),
            next_id: n as u32,
            time: 0.0,
            step: 0,
            density: vec![params.rest_density; n],
            density_ready: false,
            pressure: vec![0.0; n],
            fluid_pairs: 0,
            alpha: Vec::new(),
            dfsph_ready: false,
            stats: dfsph::SolveStats::default(),
            lists: pairs::PairLists::default(),
            warm: dfsph::WarmStart::default(),
            lanes: Lanes::default(),
            x_pred: Vec::with_capacity(n),
            accel: match params.method {
                SphMethod::Wcsph => Vec::new(),
                SphMethod::Dfsph => vec![Vec2::ZERO; n],
            },
            accel_sums: Vec::new(),
            scratch_a: Vec::new(),
            scratch_b: Vec::new(),
            order: Vec::with_capacity(n),
            bands: Vec::new(),
            verlet: VerletList::default(),
            scratch_v2: Vec::with_capacity(n),
            scratch_vv: Vec::new(),
            scratch_f: Vec::with_capacity(n),
            scratch_check: Vec::new(),
            scratch_cells: Vec::new(),
            scratch_u: Vec::with_capacity(n),
            boundary,
            forces: Vec::new(),
            dt: 0.0,
            max_speed: 0.0,
            max_accel: 0.0,
            dt_scale: 1.0,
            good_steps: 0,
            backup: None,
            pairs: 0,
            counters: Counters::new(match params.method {
                SphMethod::Wcsph => PHASES,
                SphMethod::Dfsph => dfsph::PHASES,
            }),
            params,
        };
        s.max_speed = s.v.iter().map(|v| v.length()).fold(0.0, f32::max);
        s.max_accel = s.gravity.length();
        s.initial_fields();
        Ok(s)
    }

    /// The density (and WCSPH's pressure) of the initial state, so that what
    /// is read before the first step (frame 0 of `flot run`, the app's first
    /// picture, the first row of `stats.csv`) shows the start as it is, a
    /// hydrostatic column for instance, not ρ₀ and p = 0 everywhere. The first
    /// step then reuses the neighbours found here.
    fn initial_fields(&mut self) {
        let (kind, h) = (self.params.kernel, self.params.support_radius());
        match self.params.method {
            SphMethod::Wcsph => {
                self.x_pred.clone_from(&self.x);
                self.neighbour_list(1, true);
                with_kernel!(kind, h, |k| self.summation(&k));
                self.pressure_from_density();
            }
            SphMethod::Dfsph => with_kernel!(kind, h, |k| self.neighbourhood(&k)),
        }
        self.counters.reset();
    }

    /// Parameters in use.
    pub fn params(&self) -> &SphParams {
        &self.params
    }

    /// Positions of the wall particles (empty in clamp mode).
    pub fn boundary_positions(&self) -> &[Vec2] {
        &self.boundary.x
    }

    /// Kernel support radius h (m).
    pub fn support_radius(&self) -> f32 {
        self.params.support_radius()
    }

    /// The step the stability conditions allow, before it is shortened to land
    /// on a requested time: CFL on the sound speed plus the fastest
    /// particle, the viscous condition and the force condition (Monaghan 1992,
    /// sec. 10; Morris et al. 1997, eqs. 11–12), all with the smoothing length ℓ = h/2.
    fn free_dt(&self) -> f32 {
        let p = &self.params;
        let l = 0.5 * p.support_radius();
        let dt = match p.fixed_dt {
            Some(dt) => dt,
            None => {
                // DFSPH is incompressible: no sound speed in its CFL condition.
                let c = match p.method {
                    SphMethod::Wcsph => p.effective_sound_speed(),
                    SphMethod::Dfsph => 0.0,
                };
                let mut dt = p.courant() * p.spacing / (c + self.max_speed);
                if p.viscosity > 0.0 {
                    dt = dt.min(0.125 * l * l / p.viscosity);
                }
                if self.max_accel > 0.0 {
                    dt = dt.min(0.25 * (l / self.max_accel).sqrt());
                    if p.method == SphMethod::Dfsph {
                        dt = dt.min(dfsph_fall_dt(p, self.max_accel));
                    }
                }
                dt.min(p.max_dt)
            }
        };
        dt * self.dt_scale
    }

    /// Time step for the next step: [`SphSolver::free_dt`], shortened to reach
    /// `limit` (s), and the time (s, f64) the step advances the clock by: exactly
    /// `limit` on the step that reaches it, so that `advance_to` lands on its
    /// target instead of leaving a rounding sliver of a step (f32 Δt summed in f64).
    ///
    /// The time left to `limit` is split into equal steps no longer than the
    /// free one. Before, full steps ran until one or two shortened ones landed on
    /// it, and the alternating lengths kept DFSPH's resting tank moving: stepped
    /// to frames every 0.01 s, its kinetic energy after 3 s was 1.35 J and its
    /// fastest particle 0.25 m/s; with equal steps (and each DFSPH step
    /// correcting the residual over itself, `try_step_dfsph`) 0.0078 J and
    /// 0.012 m/s (0.26 J and 0.0041 J with frames every 0.25 s). The window
    /// steps to its frames the same way.
    fn choose_dt(&self, limit: f64) -> (f32, f64) {
        let free = self.free_dt() as f64;
        // Equal steps leave no sliver either: a tiny last step is harmless to
        // WCSPH but makes DFSPH's κ ∝ 1/Δt² explode.
        let dt = if limit <= free {
            limit
        } else if limit.is_finite() {
            limit / (limit / free).ceil()
        } else {
            free
        };
        let dt = dt.max(1e-12);
        (dt as f32, dt)
    }

    fn try_step(&mut self, dt_limit: f64) -> Result<(), SimError> {
        if self.params.method == SphMethod::Dfsph {
            return self.try_step_dfsph(dt_limit);
        }
        let (dt, advance) = self.choose_dt(dt_limit);
        self.dt = dt;
        self.counters.begin_step();
        let stale = self.external_forces_and_predict(dt);
        self.neighbour_list(1, stale);
        // Continuity density starts from the summation, then is integrated,
        // and is re-initialised from it every `density_reinit` steps.
        let continuity = self.params.density_method == DensityMethod::Continuity;
        let reinit = self.params.density_reinit as u64;
        if reinit > 0 && self.step.is_multiple_of(reinit) {
            self.density_ready = false;
        }
        with_kernel!(self.params.kernel, self.params.support_radius(), |k| {
            if !(continuity && self.density_ready) {
                self.summation(&k);
                if continuity {
                    self.start_continuity();
                }
            }
            self.pressure_from_density();
            self.wall_pressure(&k);
            self.accelerations(&k, 4, self.params.artificial_viscosity);
        });
        self.walls_and_checks(5, Integrate::Both(dt))?;
        self.density_ready = continuity;
        self.time += advance;
        self.step += 1;
        Ok(())
    }

    /// Gravity at the current time, with the optional smooth start
    /// g·½(1 + sin(π(t/T − ½))) for t < T (Adami et al. 2012, eq. 26).
    fn gravity_now(&self) -> Vec2 {
        let ramp = self.params.gravity_ramp as f64;
        if ramp > 0.0 && self.time < ramp {
            let f = 0.5 * (1.0 + (std::f64::consts::PI * (self.time / ramp - 0.5)).sin());
            self.gravity * f as f32
        } else {
            self.gravity
        }
    }

    /// Step 1: v ← v + dt (g + interaction).
    fn external_forces(&mut self, dt: f32) {
        let g = self.gravity_now();
        let forces = &self.forces;
        let (x, v) = (&self.x, &mut self.v);
        self.counters.time(0, || {
            v.par_iter_mut()
                .zip(x.par_iter())
                .with_min_len(MIN_CHUNK)
                .for_each(|(vi, &xi)| {
                    let mut a = g;
                    for f in forces {
                        a += f.accel(xi, *vi);
                    }
                    *vi += a * dt;
                });
        });
    }

    /// Steps 1–2 of WCSPH in one pass over the particles: v ← v + dt (g +
    /// interaction), the predicted positions x* = x + v·dt (the seed's
    /// "PredictedPositions", wrapped into [0, width) when the domain is periodic
    /// in x), and the records' x* and v that the list passes read (their masses
    /// are set at the build), in the particles' current order. Returns whether
    /// the neighbour list is stale: some particle moved more than half the skin
    /// since its build (or it is invalid). These were four passes (gravity, prediction, the stale test,
    /// the records): at 100k on one thread 0.53 ms, the one pass 0.50 ms, and
    /// the integration at the end of the step (which reads x, v and ρ again)
    /// went from 1.02 to 0.75 ms with it (2026-12-22, alternated runs).
    /// Writing the records' first halves only, not whole records (re-reading
    /// their other fields and the mass): 0.44 → 0.375 ms.
    fn external_forces_and_predict(&mut self, dt: f32) -> bool {
        let g = self.gravity_now();
        let width = self.periodic.as_ref().map(|_| self.domain.width);
        let limit = self.half_skin().powi(2);
        let n = self.x.len();
        let s = &mut *self;
        s.x_pred.resize(n, Vec2::ZERO);
        let (x, v, xp, forces) = (&s.x, &mut s.v, &mut s.x_pred, &s.forces);
        let (rec, at) = s.verlet.records_and_build_positions(n);
        let invalid = at.is_none();
        s.counters.time(0, || {
            let moved = v
                .par_chunks_mut(MIN_CHUNK)
                .zip(xp.par_chunks_mut(MIN_CHUNK))
                .zip(rec.par_chunks_mut(MIN_CHUNK))
                .enumerate()
                .map(|(c, ((vs, ps), rs))| {
                    // Locals for the chunk's loop, as in `walls_and_checks`.
                    let (g, width, limit, at, forces) = (g, width, limit, at, &forces[..]);
                    let mut moved = false;
                    for (k, ((vi, pi), r)) in vs.iter_mut().zip(ps).zip(rs).enumerate() {
                        let i = c * MIN_CHUNK + k;
                        let xi = x[i];
                        let mut a = g;
                        for f in forces {
                            a += f.accel(xi, *vi);
                        }
                        *vi += a * dt;
                        let mut p = xi + *vi * dt;
                        if let Some(w) = width {
                            p = wrap_x(p, w);
                        }
                        *pi = p;
                        // The first half only: the rest is the pressure's
                        // (after this pass) and the mass, set at the build.
                        r[..4].copy_from_slice(&[p.x, p.y, vi.x, vi.y]);
                        moved |= at.is_some_and(|at| (p - at[i]).length_squared() > limit);
                    }
                    moved
                })
                .reduce(|| false, |a, b| a | b);
            moved || invalid || width.is_some()
        })
    }

    /// How far (m) a particle may move before the neighbour list misses a
    /// pair: half its skin.
    fn half_skin(&self) -> f32 {
        0.5 * (self.grid.radius() - self.params.support_radius())
    }

    /// Step 3 (WCSPH): when the list is `stale`, the cell sort at x* and a new
    /// neighbour list ([`VerletList`]), then the records again in the sorted
    /// order. (The lanes, which the list build reads, are loaded by the sort;
    /// the passes read the records.)
    fn neighbour_list(&mut self, phase: usize, stale: bool) {
        if !stale {
            return;
        }
        let half_skin = self.half_skin();
        self.sort_by_cell(phase);
        let s = &mut *self;
        s.counters.time(phase, || {
            // The wall particles that no fluid reaches until the next build
            // keep this state (see `wall_pressure`); one that loses its
            // candidates, as when fluid is removed, must not keep its last
            // pressure.
            s.boundary.set_at_rest(s.params.rest_density);
            s.verlet.build(
                &s.grid,
                &s.bands,
                &s.lanes,
                &s.x_pred,
                &s.boundary,
                half_skin,
            );
            s.verlet.load_records(&s.x_pred, &s.v, &s.mass);
        });
    }

    /// Step 3: counting sort by cell of x* (DFSPH: of x), then every array is gathered in
    /// cell order.
    fn sort_by_cell(&mut self, phase: usize) {
        let s = &mut *self;
        // DFSPH sorts at the positions themselves: it keeps no x*.
        let dfsph = s.params.method == SphMethod::Dfsph;
        s.counters.time(phase, || {
            s.grid
                .fit_and_sort(if dfsph { &s.x } else { &s.x_pred }, &mut s.order);
            let o = &s.order;
            // What was made ahead for the next step was made for the old order.
            s.warm.forget_ahead();
            // The reorderings in two tasks, the vectors' and the scalars', each
            // a serial run of gathers: a parallel gather each was 59–64 µs of
            // a 2.4 ms two-thread DFSPH step at 10k particles, 38–43 µs on one
            // thread. DFSPH's lanes (positions and masses) are filled in the
            // same tasks; WCSPH's also take the velocities, after.
            let lanes = &mut s.lanes;
            let (lx, ly, lm) = (&mut lanes.x, &mut lanes.y, &mut lanes.m);
            let (x_pred, x, v, sv) = (&mut s.x_pred, &mut s.x, &mut s.v, &mut s.scratch_v2);
            let vectors = || {
                if !dfsph {
                    gather(x_pred, o, sv);
                    std::mem::swap(x_pred, sv);
                }
                gather(x, o, sv);
                std::mem::swap(x, sv);
                gather(v, o, sv);
                std::mem::swap(v, sv);
                if dfsph {
                    fill_lanes(lx, x.iter().map(|p| p.x));
                    fill_lanes(ly, x.iter().map(|p| p.y));
                }
            };
            // DFSPH's pressure, summed over both solves, is half-made at its sort
            // (WCSPH computes its pressure after the sort).
            let pressure = dfsph.then_some(&mut s.pressure);
            // Continuity density is state: it moves with its particle.
            let continuity = s.params.density_method == DensityMethod::Continuity;
            let density = continuity.then_some(&mut s.density);
            let (mass, id, sf, su) = (&mut s.mass, &mut s.id, &mut s.scratch_f, &mut s.scratch_u);
            let warm = &mut s.warm;
            let scalars = || {
                gather(mass, o, sf);
                std::mem::swap(mass, sf);
                gather(id, o, su);
                std::mem::swap(id, su);
                for w in [
                    &mut warm.density,
                    &mut warm.divergence,
                    &mut warm.correction,
                ]
                .into_iter()
                .chain(pressure)
                .chain(density)
                {
                    if w.len() == o.len() {
                        gather(w, o, sf);
                        std::mem::swap(w, sf);
                    }
                }
                if dfsph {
                    fill_lanes(lm, mass.iter().copied());
                }
            };
            rayon::join(vectors, scalars);
            if dfsph {
                // DFSPH reads no velocity lanes: empty, so that a read would
                // fail, not take stale values. Its 1/ρ is the list build's.
                let l = &mut s.lanes;
                l.vx.clear();
                l.vy.clear();
                l.p_over_rho2.clear();
            } else {
                s.lanes.load(&s.x_pred, &s.v, &s.mass);
            }
            s.grid.bands_into(BAND_ROWS, &mut s.bands);
            if let Some(per) = &mut s.periodic {
                let x = if dfsph { &s.x } else { &s.x_pred };
                per.build(x, &s.v, &s.mass);
            }
        });
    }

    /// Step 4: ρᵢ = Σⱼ mⱼ W(x*ᵢⱼ) + Σ_b m_b W(x*ᵢ − x_b) (self included; wall term:
    /// Akinci et al. 2012, eq. 5).
    ///
    /// Each fluid pair is evaluated once, W being symmetric: ρᵢ += mⱼW, ρⱼ += mᵢW.
    fn summation<K: Kernel>(&mut self, k: &K) {
        let s = &mut *self;
        let pairs = s.counters.time(2, || {
            summation_density(
                k,
                &mut s.verlet,
                &s.bands,
                s.periodic.as_ref(),
                &mut s.density,
            )
        });
        self.count_pairs(pairs);
    }

    /// Step 4, continued: the Tait pressure of the density ([`tait_pressure`]).
    fn pressure_from_density(&mut self) {
        let s = &mut *self;
        s.counters.time(2, || {
            tait_pressure(
                &s.params,
                &s.density,
                &mut s.pressure,
                &mut s.verlet.rec,
                s.periodic.as_mut(),
            );
        });
    }

    /// The summation density as the continuity equation's start and
    /// re-initialisation (`density_reinit`): raised to ρ₀
    /// where it is below (where pressure is clamped): the summation's deficit at
    /// a free surface is the kernel's missing neighbours, not an expansion, and
    /// the rate ρᵢΣⱼVⱼ… and the δ-SPH diffusion would carry it on.
    fn start_continuity(&mut self) {
        if self.params.negative_pressure == NegativePressure::Clamp {
            let rho0 = self.params.rest_density;
            for rho in &mut self.density {
                *rho = rho.max(rho0);
            }
        }
    }

    /// Records the pairs a pass found.
    fn count_pairs(&mut self, pairs: PairCount) {
        self.fluid_pairs = pairs.fluid;
        // Interactions as neighbour relations (both directions), as peers count them.
        self.pairs = 2 * pairs.fluid + self.x.len() as u64 + pairs.wall;
    }

    /// Step 4b: wall pressure extrapolated from the fluid, including the
    /// hydrostatic term, pᵦ = (Σ_f p_f W_bf + g·Σ_f ρ_f (x_b − x_f) W_bf) / Σ_f W_bf
    /// (Adami, Hu & Adams 2012, eq. 27), and ρᵦ from the inverse Tait equation.
    /// Mirroring the particle's own pressure instead (pᵦ = pᵢ) was tried first: it
    /// pumps energy into a tank at rest (it never settles), this does not.
    /// With `wall_velocity = "extrapolated"`, the same Shepard sums give the wall
    /// velocity of the viscous terms, v_b = −Σ_f v_f W_bf / Σ_f W_bf (Adami et al.
    /// 2012, eqs. 22–23, static walls). Across a periodic seam the fluid's images
    /// count as fluid, and the wall's periodic copies take their source's values.
    fn wall_pressure<K: Kernel>(&mut self, k: &K) {
        let g = self.gravity_now();
        let (xp, rho, pr) = (&self.x_pred, &self.density, &self.pressure);
        let (vel, per) = (&self.v, self.periodic.as_ref());
        let p = &self.params;
        let extrapolate = p.wall_velocity == WallVelocity::Extrapolated;
        let (rho0, b, inv_gamma) = (p.rest_density, p.stiffness(), 1.0 / p.gamma);
        let h2 = k.support() * k.support();
        let verlet = &mut self.verlet;
        let (start, js) = (&verlet.wall_start, &verlet.wall_j);
        let bnd = &mut self.boundary;
        let bx = &bnd.x;
        // Wall particle `w`'s (pᵦ/ρᵦ², 1/ρᵦ, vᵦ) from its fluid candidates
        // (and, across a periodic seam, the fluid's images).
        let state = |w: usize| {
            let xb = bx[w];
            let (mut sw, mut spw, mut srw, mut svw) = (0.0f32, 0.0f32, Vec2::ZERO, Vec2::ZERO);
            let mut add = |xj: Vec2, j: usize| {
                let d = xb - xj;
                let r2 = d.length_squared();
                if r2 < h2 {
                    let w = k.w(r2.sqrt());
                    sw += w;
                    spw += pr[j] * w;
                    srw += d * (rho[j] * w);
                    svw += vel[j] * w;
                }
            };
            for &j in &js[start[w] as usize..start[w + 1] as usize] {
                add(xp[j as usize], j as usize);
            }
            if let Some(per) = per
                && let Some(ranges) = per.ranges_near(xb)
            {
                for r in ranges {
                    for m in r {
                        add(per.images.x[m], per.images.source[m] as usize);
                    }
                }
            }
            let pw = if sw > 0.0 {
                ((spw + g.dot(srw)) / sw).max(0.0)
            } else {
                0.0
            };
            // pw = 0 (no fluid near, or suction clamped) is ρ₀ exactly,
            // without the powf: most wall particles, and powf was 1% of a step.
            let rho_b = if pw > 0.0 {
                rho0 * (pw / b + 1.0).powf(inv_gamma)
            } else {
                rho0
            };
            let vb = if extrapolate && sw > 0.0 {
                -svw / sw
            } else {
                Vec2::ZERO
            };
            [pw / (rho_b * rho_b), 1.0 / rho_b, vb.x, vb.y]
        };
        let nb = bx.len();
        let (bp, brho, bvx, bvy) = (
            &mut bnd.lanes.p_over_rho2[..nb],
            &mut bnd.lanes.inv_rho[..nb],
            &mut bnd.lanes.vx[..nb],
            &mut bnd.lanes.vy[..nb],
        );
        let (near, values) = (&verlet.wall_near, &mut verlet.wall_values);
        self.counters.time(3, || {
            if per.is_some() {
                // Every wall particle: images reach some without candidates.
                bp.par_iter_mut()
                    .zip(brho.par_iter_mut())
                    .zip(bvx.par_iter_mut().zip(bvy.par_iter_mut()))
                    .enumerate()
                    .with_min_len(MIN_CHUNK)
                    .for_each(|(w, ((pb, rb), (vbx, vby)))| {
                        [*pb, *rb, *vbx, *vby] = state(w);
                    });
                return;
            }
            // Only the wall particles with candidates (1 352 of 10 770 at the
            // 100k dam break; visiting every one through the grid was 0.3 ms of
            // a 10.3 ms step, one thread); the others are at rest, set so at
            // each build (`neighbour_list`).
            values.clear();
            values.par_extend(near.par_iter().with_min_len(64).map(|&w| state(w as usize)));
            for (&w, v) in near.iter().zip(values.iter()) {
                let w = w as usize;
                [bp[w], brho[w], bvx[w], bvy[w]] = *v;
            }
        });
        self.boundary.refresh_images();
        self.verlet.refresh_wall_records(&self.boundary.lanes);
    }

    /// Step 5: pressure (Monaghan 1992, eq. 3.3), artificial viscosity (Monaghan 1992,
    /// eq. 4.1) and laminar viscosity (Morris et al. 1997, eq. 8); wall particles enter
    /// the same symmetric pressure term with their extrapolated pressure, and no-slip friction.
    /// With continuity density, the density rate along ([`ContinuityTerm`]); the
    /// walls enter it at rest (their velocity in the viscous terms is a
    /// device for no-slip, not a motion) and without diffusion.
    fn accelerations<K: Kernel>(&mut self, k: &K, phase: usize, alpha: f32) {
        let n = self.x.len();
        let per = self.periodic.as_ref();
        let p = &self.params;
        let continuity = p.density_method == DensityMethod::Continuity;
        // The scratch is taken out, so that the pass can borrow the list whole.
        let mut walls = std::mem::take(&mut self.verlet.wall_accel);
        let verlet = &self.verlet;
        let term = ForceTerm::new(k, &verlet.rec, p, alpha);
        // See `ContinuityTerm`.
        let c = p.effective_sound_speed();
        let diffusion = 2.0 * (p.density_diffusion * 0.5 * k.support() * c + c * c * self.dt);
        let hydrostatic = self.gravity_now() * (p.rest_density / (c * c));
        let inv_rho0 = 1.0 / p.rest_density;
        // Σ mⱼSᵢⱼ over the periodic images in `ranges` of particle i, with the
        // density rate; called only where there are ranges (see
        // `summation_density`).
        let images = |i: usize, ranges: [Range<usize>; NEAR], o: &Lanes| {
            let (mut ax, mut ay, mut rate) = (Pack::ZERO, Pack::ZERO, Pack::ZERO);
            let me = &verlet.rec[i];
            for r in ranges {
                for_each_chunk(r, |base, valid| {
                    let Some(t) = term.eval(i, base, valid, o) else {
                        return;
                    };
                    let mj = lane(&o.m, base);
                    ax += mj * t.sx;
                    ay += mj * t.sy;
                    if continuity {
                        let rho_i = Pack::splat(me[field::RHO]);
                        let inv_rho_j = lane(&o.inv_rho, base);
                        let hydrostatic =
                            Pack::splat(hydrostatic.x) * t.dx + Pack::splat(hydrostatic.y) * t.dy;
                        rate += t.g
                            * mj
                            * inv_rho_j
                            * (rho_i * t.v_dot_x
                                + Pack::splat(diffusion)
                                    * (rho_i - recip(inv_rho_j) - hydrostatic));
                    }
                });
            }
            (Vec2::new(total(ax), total(ay)), total(rate))
        };
        // The same over the wall candidates of `near_wall[q]` (particle i),
        // listed at the build, four at a time, the walls at rest in the
        // density rate (through the wall grid's ranges, in packs of eight,
        // this was 0.23 ms of a 10 ms step at 100k, one thread).
        let wall_rec = &verlet.wall_rec;
        let walls_of = |q: usize, i: usize| {
            let (mut ax, mut ay, mut rate) = (Half::ZERO, Half::ZERO, Half::ZERO);
            let me = &verlet.rec[i];
            let at = verlet.near_start[q] as usize..verlet.near_start[q + 1] as usize;
            for j4 in verlet.near_j[at].chunks_exact(4) {
                let geo = term.list_geometry(me, gather_half(wall_rec, j4, 0));
                let nb = gather_half(wall_rec, j4, 1);
                let off = field::INV_RHO;
                let t = term.finish(
                    me,
                    &geo,
                    nb[field::INV_RHO - off],
                    nb[field::P_OVER_RHO2 - off],
                );
                let mj = nb[field::M - off];
                ax += mj * t.sx;
                ay += mj * t.sy;
                if continuity {
                    // The wall particle's own volume m_b/ρ₀.
                    rate += t.g
                        * mj
                        * Half::splat(inv_rho0 * me[field::RHO])
                        * (Half::splat(me[field::VX]) * t.dx + Half::splat(me[field::VY]) * t.dy);
                }
            }
            (Vec2::new(ax.sum(), ay.sum()), rate.sum())
        };
        // [ax, ay, Dρ/Dt, 0] per particle, read by the integration
        // (`walls_and_checks`) as they are.
        self.accel_sums.clear();
        self.accel_sums.resize(n, [0.0; 4]);
        let bands = &self.bands;
        let sums = &mut self.accel_sums;
        // No pair count here: the summation pass counts the pairs (with
        // continuity density, on the steps that re-initialise it). Counting
        // them in this pass was 5% of it (continuity, 100k, one thread:
        // forces 7.95–8.36 → 7.51–8.00 ms without the count).
        self.counters.time(phase, || {
            if continuity {
                let term = ContinuityTerm {
                    force: term,
                    diffusion,
                    hydrostatic,
                };
                verlet.symmetric_pass_staged(bands, sums, &term);
            } else {
                verlet.symmetric_pass_staged(bands, sums, &term);
            }
            // Walls: only the particles that can reach them (see `summation_density`).
            let near = &verlet.near_wall;
            walls.clear();
            walls.par_extend(
                near.par_iter()
                    .enumerate()
                    .with_min_len(64)
                    .map(|(q, &i)| walls_of(q, i as usize)),
            );
            for (&i, &(a, d)) in near.iter().zip(walls.iter()) {
                let e = &mut sums[i as usize];
                e[0] += a.x;
                e[1] += a.y;
                if continuity {
                    e[2] += d;
                }
            }
            // Images across a periodic seam: one-sided, as walls, in their own pass.
            if let Some(per) = per {
                sums.par_iter_mut()
                    .enumerate()
                    .with_min_len(MIN_CHUNK)
                    .for_each(|(i, e)| {
                        let xi = Vec2::new(verlet.rec[i][field::X], verlet.rec[i][field::Y]);
                        if let Some(r) = per.ranges_near(xi) {
                            let (ai, di) = images(i, r, &per.lanes);
                            e[0] += ai.x;
                            e[1] += ai.y;
                            e[2] += di;
                        }
                    });
            }
        });
        self.verlet.wall_accel = walls;
    }

    /// Steps 6–7: the integration `integrate` asks for (WCSPH's v ← v + a·dt,
    /// x ← x + v·dt, symplectic Euler on the predicted forces; DFSPH's
    /// x ← x + v·dt), in this pass rather than one of its own (which was 0.16
    /// ms of a 10.5 ms two-thread WCSPH step at 100k, and 7 µs of 2.4 ms for
    /// DFSPH at 10k, one more wait for the threads); then
    /// the seed's damped clamp-and-reflect, which also guarantees that
    /// no particle ever leaves the domain (periodic in x: x wraps into [0, width)
    /// instead); then finiteness and runaway-density checks. With continuity
    /// density, also ρ ← ρ + (Dρ/Dt)·dt.
    fn walls_and_checks(&mut self, phase: usize, integrate: Integrate) -> Result<(), SimError> {
        let rate_dt = match integrate {
            Integrate::Both(dt) if self.params.density_method == DensityMethod::Continuity => {
                Some(dt)
            }
            _ => None,
        };
        // WCSPH's acceleration and density rate are its force pass's sums, read
        // where they are (copying them out was two more passes); DFSPH's (for
        // its step bound) are its non-pressure accelerations.
        let wcsph = self.params.method == SphMethod::Wcsph;
        let (sums, accel) = (&self.accel_sums, &self.accel);
        let motion = move |i: usize| {
            if wcsph {
                let e = sums[i];
                (Vec2::new(e[0], e[1]), e[2])
            } else {
                (accel[i], 0.0)
            }
        };
        let lo = Vec2::splat(1e-4 * self.params.spacing);
        let hi = self.domain.max() - lo;
        // Periodic in x: integrate and wrap first (a separate pass keeps the loop
        // below as it is for other scenes), then clamp in y only.
        let (lo, hi, integrate) = match &self.periodic {
            Some(per) => {
                self.x
                    .par_iter_mut()
                    .zip(self.v.par_iter_mut())
                    .enumerate()
                    .with_min_len(MIN_CHUNK)
                    .for_each(|(i, (p, vi))| {
                        match integrate {
                            Integrate::Both(dt) => {
                                *vi += motion(i).0 * dt;
                                *p += *vi * dt;
                            }
                            Integrate::Positions(dt) => *p += *vi * dt,
                            Integrate::Nothing => {}
                        }
                        *p = per.images.wrap(*p);
                    });
                (
                    Vec2::new(f32::NEG_INFINITY, lo.y),
                    Vec2::new(f32::INFINITY, hi.y),
                    Integrate::Nothing,
                )
            }
            None => (lo, hi, integrate),
        };
        let damping = self.params.collision_damping;
        let rho0 = self.params.rest_density;
        let limit = self.params.max_density_ratio;
        let (x, v, rho) = (&mut self.x, &mut self.v, &mut self.density);
        let (step, time) = (self.step, self.time);
        let (vmax, amax, first_bad) = self.counters.time(phase, || {
            x.par_chunks_mut(MIN_CHUNK)
                .zip(v.par_chunks_mut(MIN_CHUNK))
                .zip(rho.par_chunks_mut(MIN_CHUNK))
                .enumerate()
                .map(|(c, ((xs, vs), rs))| {
                    // Locals for the chunk's loop: read through the closure's
                    // captures, they were reloaded after every store.
                    let (motion, integrate, rate_dt) = (motion, integrate, rate_dt);
                    let (lo, hi, damping, limit, rho0) = (lo, hi, damping, limit, rho0);
                    let (mut vmax, mut amax, mut bad) = (0.0f32, 0.0f32, u32::MAX);
                    let (lo4, hi4) = (
                        Half::from([lo.x, lo.y, lo.x, lo.y]),
                        Half::from([hi.x, hi.y, hi.x, hi.y]),
                    );
                    // Two particles at a time, x and v as [x₀, y₀, x₁, y₁]
                    // (the last alone, twice): the integration, the clamp
                    // and its bounce as selects, and the lanes that are
                    // finite. Particle by particle, with branches, this
                    // pass took 0.6 ms at 100k on one thread.
                    let pair = |xp: [Vec2; 2], vp: [Vec2; 2], a: [Vec2; 2]| {
                        let mut xv = Half::from([xp[0].x, xp[0].y, xp[1].x, xp[1].y]);
                        let mut vv = Half::from([vp[0].x, vp[0].y, vp[1].x, vp[1].y]);
                        match integrate {
                            Integrate::Both(dt) => {
                                let av = Half::from([a[0].x, a[0].y, a[1].x, a[1].y]);
                                vv += av * Half::splat(dt);
                                xv += vv * Half::splat(dt);
                            }
                            Integrate::Positions(dt) => xv += vv * Half::splat(dt),
                            Integrate::Nothing => {}
                        }
                        let finite = (xv.is_finite() & vv.is_finite()).to_bitmask();
                        let (below, above) = (xv.simd_lt(lo4), xv.simd_gt(hi4));
                        xv = below.select(lo4, above.select(hi4, xv));
                        let bounce =
                            (below & vv.simd_lt(Half::ZERO)) | (above & vv.simd_gt(Half::ZERO));
                        vv = bounce.select(-vv * Half::splat(damping), vv);
                        let (x, v) = (xv.to_array(), vv.to_array());
                        (
                            [Vec2::new(x[0], x[1]), Vec2::new(x[2], x[3])],
                            [Vec2::new(v[0], v[1]), Vec2::new(v[2], v[3])],
                            finite,
                        )
                    };
                    for k in (0..xs.len()).step_by(2) {
                        let ks = [k, (k + 1).min(xs.len() - 1)];
                        let i = c * MIN_CHUNK + k;
                        let m = ks.map(|k| motion(c * MIN_CHUNK + k));
                        let (xo, vo, finite) =
                            pair(ks.map(|k| xs[k]), ks.map(|k| vs[k]), [m[0].0, m[1].0]);
                        for l in 0..ks[1] + 1 - k {
                            let k = ks[l];
                            (xs[k], vs[k]) = (xo[l], vo[l]);
                            let (acc, rate) = m[l];
                            if let Some(dt) = rate_dt {
                                rs[k] += rate * dt;
                            }
                            let ok = (finite >> (2 * l)) & 3 == 3
                                && rs[k] > 0.0
                                && rs[k] <= limit * rho0;
                            // Squared: one root for the maximum, not two per particle.
                            vmax = vmax.max(vo[l].length_squared());
                            amax = amax.max(acc.length_squared());
                            if !ok {
                                bad = bad.min((i + l) as u32);
                            }
                        }
                    }
                    (vmax, amax, bad)
                })
                .reduce(
                    || (0.0f32, 0.0f32, u32::MAX),
                    // The lowest offending index: deterministic whatever the split.
                    |a, b| (a.0.max(b.0), a.1.max(b.1), a.2.min(b.2)),
                )
        });
        // What is wrong, found only when something is: the reduction carries
        // an index, not a named field (this phase 0.106 → 0.096 of the force
        // pass's time at 100k, alternated runs). The clamp above leaves NaN as
        // it is, but makes an infinite position finite: that is the fallback.
        let bad = (first_bad != u32::MAX).then(|| {
            let i = first_bad as usize;
            let rho = self.density[i];
            let field = if !self.x[i].is_finite() {
                "position"
            } else if !self.v[i].is_finite() {
                "velocity"
            } else if !rho.is_finite() {
                "density"
            } else if rho > limit * rho0 || rho <= 0.0 {
                "runaway"
            } else {
                "position"
            };
            (i, field)
        });
        self.max_speed = vmax.sqrt();
        self.max_accel = amax.sqrt().max(self.gravity.length());
        match bad {
            None => Ok(()),
            Some((i, "runaway")) => Err(SimError::RunawayDensity {
                step,
                time,
                index: i,
                ratio: (self.density[i] / rho0) as f64,
                limit: limit as f64,
                remedy: match self.params.density_method {
                    DensityMethod::Summation => "lower dt/cfl or raise stiffness",
                    DensityMethod::Continuity => {
                        "lower dt/cfl or raise stiffness; or set solver.density_reinit (steps) to re-initialise the integrated density from the summation more often, or solver.density_method = \"summation\": the integrated density drifts in flows near or beyond the sound speed"
                    }
                },
            }),
            Some((i, field)) => Err(SimError::NonFinite {
                step,
                time,
                field,
                what: "particle",
                index: i,
            }),
        }
    }

    fn save_backup(&mut self) {
        let b = self.backup.get_or_insert_with(Backup::default);
        b.x.clone_from(&self.x);
        b.v.clone_from(&self.v);
        b.mass.clone_from(&self.mass);
        b.id.clone_from(&self.id);
        b.density.clone_from(&self.density);
        b.density_ready = self.density_ready;
        b.time = self.time;
        b.step = self.step;
    }

    fn restore_backup(&mut self) {
        if let Some(b) = &self.backup {
            self.x.clone_from(&b.x);
            self.v.clone_from(&b.v);
            self.mass.clone_from(&b.mass);
            self.id.clone_from(&b.id);
            self.density.clone_from(&b.density);
            self.density_ready = b.density_ready;
            self.time = b.time;
            self.step = b.step;
            self.max_speed = self.v.iter().map(|v| v.length()).fold(0.0, f32::max);
            self.dfsph_ready = false;
            self.verlet.valid = false;
            self.warm.clear();
        }
    }

    fn resize_derived(&mut self) {
        let n = self.x.len();
        self.dfsph_ready = false;
        self.verlet.valid = false;
        self.warm.clear();
        self.density.resize(n, self.params.rest_density);
        self.pressure.resize(n, 0.0);
        if self.params.method == SphMethod::Dfsph {
            self.accel.resize(n, Vec2::ZERO);
        }
    }
}

impl Solver for SphSolver {
    fn boxed_clone(&self) -> Box<dyn Solver> {
        Box::new(self.clone())
    }

    fn kind(&self) -> &'static str {
        "sph"
    }

    fn time(&self) -> f64 {
        self.time
    }

    fn step_count(&self) -> u64 {
        self.step
    }

    fn step(&mut self, dt_limit: f64) -> Result<(), SimError> {
        if !self.params.recover {
            return self.try_step(dt_limit);
        }
        self.save_backup();
        let mut attempts = 0;
        loop {
            match self.try_step(dt_limit) {
                Ok(()) => {
                    self.good_steps += 1;
                    if self.dt_scale < 1.0 && self.good_steps >= 200 {
                        self.dt_scale = (self.dt_scale * 2.0).min(1.0);
                        self.good_steps = 0;
                    }
                    return Ok(());
                }
                Err(e) => {
                    attempts += 1;
                    if attempts > 10 {
                        return Err(SimError::RecoveryFailed {
                            attempts,
                            last: Box::new(e),
                        });
                    }
                    self.restore_backup();
                    self.dt_scale *= 0.5;
                    self.good_steps = 0;
                }
            }
        }
    }

    fn particles(&self) -> Option<ParticleView<'_>> {
        Some(ParticleView {
            position: &self.x,
            velocity: &self.v,
            density: &self.density,
            pressure: &self.pressure,
            mass: &self.mass,
            id: &self.id,
            rest_density: self.params.rest_density,
            spacing: self.params.spacing,
        })
    }

    fn diagnostics(&self) -> Diagnostics {
        let (ke, pe) = energies(&self.x, &self.v, &self.mass, self.gravity);
        let (max_e, mean_e) = density_errors(&self.density, self.params.rest_density);
        let n = self.x.len();
        let nb = if n == 0 {
            0.0
        } else {
            (2 * self.fluid_pairs + n as u64) as f64 / n as f64
        };
        Diagnostics {
            time: self.time,
            step: self.step,
            dt: self.dt as f64,
            particles: n,
            kinetic_energy: ke,
            potential_energy: pe,
            max_density_error: max_e,
            mean_density_error: mean_e,
            neighbours_per_particle: nb,
            max_speed: self.v.iter().map(|v| v.length()).fold(0.0, f32::max) as f64,
            max_divergence: 0.0,
            // DFSPH: both solves' iterations; WCSPH has no pressure solve.
            pressure_iterations: (self.stats.density_iterations + self.stats.divergence_iterations)
                as u64,
        }
    }

    fn counters(&self) -> &Counters {
        &self.counters
    }

    fn counters_mut(&mut self) -> &mut Counters {
        &mut self.counters
    }

    fn iterations_last_step(&self) -> u64 {
        (self.stats.density_iterations + self.stats.divergence_iterations) as u64
    }

    fn pairs_last_step(&self) -> u64 {
        self.pairs
    }

    fn neighbour_list_builds(&self) -> Option<u64> {
        (self.params.method == SphMethod::Wcsph).then_some(self.verlet.builds)
    }

    fn set_forces(&mut self, forces: &[PointForce]) {
        self.forces.clear();
        self.forces.extend_from_slice(forces);
    }

    /// Fills the disc with a lattice at the particle spacing, skipping points
    /// closer than 0.9 Δx to existing fluid, inside the walls only.
    fn add_fluid(&mut self, center: Vec2, radius: f32, velocity: Vec2) -> Result<usize, SimError> {
        let s = self.params.spacing;
        let h = self.params.support_radius();
        let m = with_kernel!(self.params.kernel, h, |k| self.params.rest_density
            / lattice_sum(&k, s, s));
        let n = (radius / s).ceil() as i32;
        let lo = Vec2::splat(0.5 * s);
        let hi = self.domain.max() - lo;
        // Existing positions near the disc, by brute force over a bounding box
        // (the grid is sorted for the predicted positions of the last step).
        let near: Vec<Vec2> = self
            .x
            .iter()
            .copied()
            .filter(|p| (*p - center).length() < radius + s)
            .collect();
        let mut added = 0;
        for i in -n..=n {
            for j in -n..=n {
                let p = center + Vec2::new(i as f32, j as f32) * s;
                if (p - center).length() > radius || p.cmplt(lo).any() || p.cmpgt(hi).any() {
                    continue;
                }
                if near.iter().any(|q| (*q - p).length() < 0.9 * s) {
                    continue;
                }
                if self.x.len() >= crate::scene::MAX_PARTICLES {
                    return Ok(added);
                }
                self.x.push(p);
                self.v.push(velocity);
                self.mass.push(m);
                self.id.push(self.next_id);
                self.next_id = self.next_id.wrapping_add(1);
                added += 1;
            }
        }
        self.resize_derived();
        Ok(added)
    }

    fn remove_fluid(&mut self, center: Vec2, radius: f32) -> Result<usize, SimError> {
        let keep: Vec<bool> = self
            .x
            .iter()
            .map(|p| (*p - center).length() >= radius)
            .collect();
        let before = self.x.len();
        let mut it = keep.iter();
        self.x.retain(|_| *it.next().expect("same length"));
        let mut it = keep.iter();
        self.v.retain(|_| *it.next().expect("same length"));
        let mut it = keep.iter();
        self.mass.retain(|_| *it.next().expect("same length"));
        let mut it = keep.iter();
        self.id.retain(|_| *it.next().expect("same length"));
        let mut it = keep.iter();
        self.density.retain(|_| *it.next().expect("same length"));
        let mut it = keep.iter();
        self.pressure.retain(|_| *it.next().expect("same length"));
        self.resize_derived();
        Ok(before - self.x.len())
    }

    fn apply_scene(&mut self, scene: &Scene) -> bool {
        let SolverConfig::Sph(p) = &scene.solver else {
            return false;
        };
        let rebuild = p.spacing != self.params.spacing
            || p.smoothing_ratio != self.params.smoothing_ratio
            || p.kernel != self.params.kernel
            || p.walls != self.params.walls
            || p.rest_density != self.params.rest_density
            || p.method != self.params.method
            || p.periodic_x != self.params.periodic_x
            || p.neighbour_skin != self.params.neighbour_skin
            || scene.domain != self.domain;
        if rebuild {
            return false;
        }
        // A switch to continuity density starts it again from the summation.
        if p.density_method != self.params.density_method {
            self.density_ready = false;
        }
        self.params = p.clone();
        self.gravity = Vec2::from(scene.gravity);
        true
    }
}

#[cfg(test)]
mod tests;

//! PIC/FLIP: particles carry the fluid and its velocity, a MAC grid makes it
//! incompressible (Brackbill & Ruppel 1986; Zhu & Bridson 2005; Bridson 2015,
//! "Fluid Simulation for Computer Graphics", 2nd ed., ch. 7; Müller, "Ten Minute
//! Physics" 18, "FLIP water simulator").
//!
//! One step, each phase timed in [`Counters`]:
//! 1. integrate particles: x ← x + dt·v, then v ← v + dt·(g + point forces);
//! 2. separate: particles closer than the separation distance are pushed apart
//!    (a few Jacobi sweeps over the shared [`CellGrid`]);
//! 3. collide: particles are pushed out of obstacles and kept inside the walls;
//! 4. particles → grid: bilinear splatting of velocity onto the MAC faces and of
//!    particle counts onto the cell centres;
//! 5. mark cells: solid (walls, obstacles), fluid (holding a particle), air;
//! 6. projection: free-surface pressure solve (p = 0 in air cells) with the
//!    grid solver's MIC(0)-PCG, towards a divergence that lets over-dense cells
//!    expand (drift compensation);
//! 7. grid → particles: PIC/FLIP blend by `flip_ratio`, or APIC (Jiang et al.
//!    2015) with `apic`;
//! 8. checks: every value finite, fastest particle for the next time step.
//!
//! Departure from Ten Minute Physics: particles move with the velocity of the last
//! grid → particle transfer *before* gravity is added (there, gravity is added
//! first, so every particle of a tank at rest sinks by g·dt² per step and the
//! tank compresses into its floor); test `still_water_stays_still`.

mod params;

pub use params::FlipParams;

use crate::counters::Counters;
use crate::diagnostics::{Diagnostics, density_errors, energies};
use crate::error::{SceneError, SimError};
use crate::grid::pressure::{Poisson, apply_gradient, flux};
use crate::grid::{Geom, GridView, Obstacle, ObstacleShape, set_drag_target};
use crate::lanes::for_each_band;
use crate::neighbours::{Band, CellGrid, gather};
use crate::scene::{Domain, Scene, SolverConfig};
use crate::sim::{ParticleView, PointForce, Solver};
use glam::{Vec2, Vec4};
use rayon::prelude::*;

const PHASES: &[&str] = &[
    "integrate",
    "separate",
    "collide",
    "particles to grid",
    "mark cells",
    "projection",
    "grid to particles",
    "checks",
];

/// Cell rows per band of the separation pass (see [`CellGrid::bands`]).
const BAND_ROWS: usize = 4;

/// Cell rows of the separation grid per band of the splatting (about five
/// MAC rows): particles move less than a band between the sort and the
/// splat, so bands two apart write disjoint rows.
const SPLAT_ROWS: usize = 12;

/// Minimum particles per rayon task.
const MIN_CHUNK: usize = 1024;

/// Cell types (`kind` array).
const AIR: u8 = 0;
const FLUID: u8 = 1;
const SOLID: u8 = 2;

/// Bilinear stencil of a point in index coordinates (fx, fy) of a padded array:
/// base index and the weights of (i, j), (i + 1, j), (i, j + 1), (i + 1, j + 1).
#[inline(always)]
fn stencil(g: &Geom, fx: f32, fy: f32) -> (usize, [f32; 4]) {
    let (k, w, _) = stencil_t(g, fx, fy);
    (k, w)
}

/// [`stencil`] with the fractional position (tx, ty) inside the stencil.
#[inline(always)]
fn stencil_t(g: &Geom, fx: f32, fy: f32) -> (usize, [f32; 4], Vec2) {
    // `as usize` saturates negatives and NaN to 0; the min keeps i + 1 in range.
    let i0 = (fx as usize).min(g.stride - 2);
    let j0 = (fy as usize).min(g.rows - 2);
    let tx = (fx - i0 as f32).clamp(0.0, 1.0);
    let ty = (fy - j0 as f32).clamp(0.0, 1.0);
    let (sx, sy) = (1.0 - tx, 1.0 - ty);
    (
        g.idx(i0, j0),
        [sx * sy, tx * sy, sx * ty, tx * ty],
        Vec2::new(tx, ty),
    )
}

/// Stencil points relative to the particle, in cells, for fractional position t.
#[inline(always)]
fn offsets_from(t: Vec2) -> [Vec2; 4] {
    [
        Vec2::new(-t.x, -t.y),
        Vec2::new(1.0 - t.x, -t.y),
        Vec2::new(-t.x, 1.0 - t.y),
        Vec2::new(1.0 - t.x, 1.0 - t.y),
    ]
}

/// Gradients (times h) of the four bilinear weights with respect to the
/// particle position, for fractional position t.
#[inline(always)]
fn weight_gradients(t: Vec2) -> [Vec2; 4] {
    [
        Vec2::new(-(1.0 - t.y), -(1.0 - t.x)),
        Vec2::new(1.0 - t.y, -t.x),
        Vec2::new(-t.y, 1.0 - t.x),
        Vec2::new(t.y, t.x),
    ]
}

/// Index coordinates of a world position for u faces, v faces and cell centres.
#[inline(always)]
fn coords(g: &Geom, p: Vec2) -> [(f32, f32); 3] {
    let (x, y) = (p.x * g.inv_h, p.y * g.inv_h);
    [(x + 1.0, y + 0.5), (x + 0.5, y + 1.0), (x + 0.5, y + 0.5)]
}

/// Padded index of the cell that contains `p`.
#[inline(always)]
fn cell_of(g: &Geom, p: Vec2) -> usize {
    let i = ((p.x * g.inv_h) as usize + 1).min(g.stride - 1);
    let j = ((p.y * g.inv_h) as usize + 1).min(g.rows - 1);
    g.idx(i, j)
}

/// The PIC/FLIP solver. Particle state is struct-of-arrays, reordered by cell
/// every step; grid arrays use the padded layout of the grid solver ([`Geom`]).
#[derive(Clone)]
pub struct FlipSolver {
    params: FlipParams,
    domain: Domain,
    gravity: Vec2,
    g: Geom,
    // Particles (persistent), in cell order.
    x: Vec<Vec2>,
    v: Vec<Vec2>,
    /// APIC: gradients of the particle's u and v (1/s), zero otherwise.
    affine: Vec<[Vec2; 2]>,
    id: Vec<u32>,
    next_id: u32,
    /// Area each particle stands for (m²).
    particle_area: f32,
    /// Particles per cell at rest, h² / particle area.
    rest_count: f32,
    // Particles (derived each step).
    density: Vec<f32>,
    pressure: Vec<f32>,
    mass: Vec<f32>,
    // Grid.
    u: Vec<f32>,
    w: Vec<f32>,
    u_prev: Vec<f32>,
    w_prev: Vec<f32>,
    /// Splatting sums (Σ w·v, Σ w) of the u and v faces.
    acc_u: Vec<[f32; 2]>,
    acc_w: Vec<[f32; 2]>,
    /// Particle bands of the splatting (rows of the separation grid).
    bands: Vec<Band>,
    /// Open fraction per cell: 0 in walls and obstacles.
    s: Vec<f32>,
    solid_vel: Vec<Vec2>,
    kind: Vec<u8>,
    /// Open cells holding a particle (the splatting marks the cells that hold one).
    fluid: Vec<bool>,
    /// Particle density at the cell centres relative to rest, n_c/n₀ (bilinear weights).
    count: Vec<f32>,
    target: Vec<f32>,
    /// Scaled pressure x = p·dt/(ρh) of the last solve (PCG warm start).
    xp: Vec<f64>,
    x_scale: f64,
    cell_pressure: Vec<f32>,
    /// Gather records of the grid-to-particle transfer (see there).
    rec_u: Vec<Vec4>,
    rec_w: Vec<Vec4>,
    rec_c: Vec<Vec4>,
    poisson: Poisson,
    obstacles: Vec<Obstacle>,
    /// Drag targets of the obstacles for the next step ([`Solver::move_obstacle`]).
    targets: Vec<Option<Vec2>>,
    // Scratch.
    cells: CellGrid,
    order: Vec<u32>,
    scratch_v2: Vec<Vec2>,
    scratch_u: Vec<u32>,
    scratch_affine: Vec<[Vec2; 2]>,
    disp_x: Vec<f32>,
    disp_y: Vec<f32>,
    forces: Vec<PointForce>,
    // Step results.
    time: f64,
    step: u64,
    dt: f32,
    max_speed: f32,
    iterations: u32,
    max_divergence: f64,
    counters: Counters,
}

impl std::fmt::Debug for FlipSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FlipSolver")
            .field("particles", &self.x.len())
            .field("nx", &self.g.nx)
            .field("ny", &self.g.ny)
            .field("time", &self.time)
            .finish()
    }
}

impl FlipSolver {
    /// Builds the initial state of a FLIP scene: the blocks' particles (those
    /// inside obstacles left out) at the blocks' velocities.
    pub fn new(scene: &Scene) -> Result<Self, SceneError> {
        let SolverConfig::Flip(params) = &scene.solver else {
            return Err(SceneError::invalid("solver.kind", "not a FLIP scene"));
        };
        let params = params.clone();
        let (nx, ny) = params.cells(&scene.domain);
        let g = Geom::new(nx, ny, params.cell_size(&scene.domain));
        let spacing = params.particle_spacing(&scene.domain);
        let mut x = Vec::new();
        let mut v = Vec::new();
        let (mut area, mut total) = (0.0f64, 0usize);
        for b in &scene.blocks {
            let (pts, a) = b.particles(spacing);
            area += a as f64 * pts.len() as f64;
            total += pts.len();
            for p in pts {
                if params.obstacles.iter().any(|o| o.contains(p)) {
                    continue;
                }
                x.push(p.clamp(Vec2::ZERO, g.size));
                v.push(Vec2::from(b.velocity));
            }
        }
        let particle_area = if total > 0 {
            (area / total as f64) as f32
        } else {
            spacing * spacing
        };
        let n = x.len();
        let len = g.len();
        let zeros = vec![0.0f32; len];
        let mut s = FlipSolver {
            cells: Self::cell_grid(&params, &g, particle_area),
            domain: scene.domain,
            gravity: Vec2::from(scene.gravity),
            g,
            id: (0..n as u32).collect(),
            next_id: n as u32,
            rest_count: g.h * g.h / particle_area,
            particle_area,
            density: vec![params.density; n],
            pressure: vec![0.0; n],
            mass: vec![params.density * particle_area; n],
            affine: vec![[Vec2::ZERO; 2]; n],
            x,
            v,
            u: zeros.clone(),
            w: zeros.clone(),
            u_prev: zeros.clone(),
            w_prev: zeros.clone(),
            acc_u: vec![[0.0; 2]; len],
            acc_w: vec![[0.0; 2]; len],
            bands: Vec::new(),
            s: vec![1.0; len],
            solid_vel: vec![Vec2::ZERO; len],
            kind: vec![AIR; len],
            fluid: vec![false; len],
            count: zeros.clone(),
            target: zeros.clone(),
            xp: vec![0.0; len],
            x_scale: 0.0,
            cell_pressure: zeros,
            rec_u: Vec::with_capacity(len),
            rec_w: Vec::with_capacity(len),
            rec_c: Vec::with_capacity(len),
            poisson: Poisson::default(),
            obstacles: params.obstacles.clone(),
            targets: vec![None; params.obstacles.len()],
            order: Vec::with_capacity(n),
            scratch_v2: Vec::with_capacity(n),
            scratch_u: Vec::with_capacity(n),
            scratch_affine: Vec::with_capacity(n),
            disp_x: Vec::with_capacity(n),
            disp_y: Vec::with_capacity(n),
            forces: Vec::new(),
            time: 0.0,
            step: 0,
            dt: 0.0,
            max_speed: 0.0,
            iterations: 0,
            max_divergence: 0.0,
            counters: Counters::new(PHASES),
            params,
        };
        s.rasterise();
        s.collide();
        s.max_speed = s.v.iter().map(|v| v.length()).fold(0.0, f32::max);
        s.counters = Counters::new(PHASES);
        Ok(s)
    }

    /// Neighbour grid of the separation pass: cells of the separation distance
    /// (3 × 3 search), at least half a particle spacing.
    fn cell_grid(params: &FlipParams, g: &Geom, particle_area: f32) -> CellGrid {
        let d = (params.separation * particle_area.sqrt()).max(0.5 * particle_area.sqrt());
        CellGrid::new(Vec2::ZERO, g.size, d)
    }

    /// Parameters in use.
    pub fn params(&self) -> &FlipParams {
        &self.params
    }

    /// Grid cells (nx, ny) and cell size h (m).
    pub fn grid_size(&self) -> (usize, usize, f32) {
        (self.g.nx, self.g.ny, self.g.h)
    }

    /// Particles per cell at rest (h² over the area of a particle).
    pub fn rest_count(&self) -> f32 {
        self.rest_count
    }

    /// Area of fluid estimated from the particles (m²): h² Σ min(n_c/n₀, 1) over
    /// the cells, n_c the particle count at the cell centre, n₀ the rest count.
    /// Equals the particles' area N·a while no cell is over-dense; clustering
    /// (volume drift) makes it smaller.
    pub fn fluid_area(&self) -> f64 {
        let sum: f64 = self.count.iter().map(|&c| (c as f64).min(1.0)).sum();
        sum * (self.g.h as f64).powi(2)
    }

    /// Area of the cells marked fluid in the last step (m²).
    pub fn fluid_cell_area(&self) -> f64 {
        self.fluid.iter().filter(|&&f| f).count() as f64 * (self.g.h as f64).powi(2)
    }

    /// Area the particles stand for, N·a (m²).
    pub fn particle_area_total(&self) -> f64 {
        self.x.len() as f64 * self.particle_area as f64
    }

    /// The obstacles at their current positions.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    /// Read-only view of the grid: velocities and pressure of the last
    /// projection, open fractions, and in `smoke` the particle density n_c/n₀
    /// of each cell (1 = rest density).
    pub fn view(&self) -> GridView<'_> {
        GridView {
            nx: self.g.nx,
            ny: self.g.ny,
            cell_size: self.g.h,
            stride: self.g.stride,
            u: &self.u,
            v: &self.w,
            pressure: &self.cell_pressure,
            smoke: &self.count,
            solid: &self.s,
        }
    }

    fn min_distance(&self) -> f32 {
        self.params.separation * self.particle_area.sqrt()
    }

    /// Distance kept between particles and walls (m).
    fn margin(&self) -> f32 {
        (0.5 * self.min_distance()).clamp(0.05 * self.g.h, 0.25 * self.g.h)
    }

    /// Corners of the box the particles are kept in: the domain (or the grid, where
    /// rounding made it smaller) less the wall margin.
    fn bounds(&self) -> (Vec2, Vec2) {
        let m = Vec2::splat(self.margin());
        (m, self.g.size.min(self.domain.max()) - m)
    }

    /// Time step: CFL on the fastest particle (and stirring), at most `max_dt`.
    fn choose_dt(&self, limit: f64) -> f32 {
        let p = &self.params;
        let dt = match p.fixed_dt {
            Some(dt) => dt,
            None => {
                let stir = self
                    .forces
                    .iter()
                    .map(|f| (f.strength.abs() * f.radius).sqrt())
                    .fold(0.0, f32::max);
                let speed = self.max_speed.max(stir);
                if speed > 0.0 {
                    (p.cfl * self.g.h / speed).min(p.max_dt)
                } else {
                    p.max_dt
                }
            }
        };
        (dt as f64).min(limit).max(1e-12) as f32
    }

    fn try_step(&mut self, dt_limit: f64) -> Result<(), SimError> {
        let dt = self.choose_dt(dt_limit);
        self.dt = dt;
        self.counters.begin_step();
        self.integrate(dt);
        self.separate();
        self.timed(2, |s| {
            s.move_obstacles(dt);
            s.collide();
        });
        self.particles_to_grid();
        self.mark();
        self.project(dt);
        self.grid_to_particles();
        self.checks()?;
        self.time += dt as f64;
        self.step += 1;
        Ok(())
    }

    /// Runs `f` on the solver and charges its duration to phase `index`.
    fn timed(&mut self, index: usize, f: impl FnOnce(&mut Self)) {
        let mut counters = std::mem::replace(&mut self.counters, Counters::new(&[]));
        counters.time(index, || f(self));
        self.counters = counters;
    }

    /// Phase 1 (Ten Minute Physics 18, `integrateParticles`; Bridson 2015, sec. 7.1
    /// advection of the particles): x ← x + dt·v with the velocity of the last
    /// transfer, then v ← v + dt·(g + Σ point forces).
    fn integrate(&mut self, dt: f32) {
        let (g, forces) = (self.gravity, &self.forces);
        let (x, v) = (&mut self.x, &mut self.v);
        self.counters.time(0, || {
            x.par_iter_mut()
                .zip(v.par_iter_mut())
                .with_min_len(MIN_CHUNK)
                .for_each(|(x, v)| {
                    *x += *v * dt;
                    let a = forces.iter().fold(g, |a, f| a + f.accel(*x, *v));
                    *v += a * dt;
                });
        });
    }

    /// Phase 2 (Ten Minute Physics 18, `pushParticlesApart`): particles sorted by
    /// cell, then `separation_iterations` Jacobi sweeps: each pair closer than the
    /// separation distance d moves apart by (d − r)/2 each, along their axis
    /// (displacements of all pairs summed, then applied).
    fn separate(&mut self) {
        let d = self.min_distance();
        let iterations = if d > 0.0 {
            self.params.separation_iterations
        } else {
            0
        };
        let s = &mut *self;
        s.counters.time(1, || {
            s.cells.sort(&s.x, &mut s.order);
            let o = &s.order;
            gather(&s.x, o, &mut s.scratch_v2);
            std::mem::swap(&mut s.x, &mut s.scratch_v2);
            gather(&s.v, o, &mut s.scratch_v2);
            std::mem::swap(&mut s.v, &mut s.scratch_v2);
            gather(&s.affine, o, &mut s.scratch_affine);
            std::mem::swap(&mut s.affine, &mut s.scratch_affine);
            gather(&s.id, o, &mut s.scratch_u);
            std::mem::swap(&mut s.id, &mut s.scratch_u);
            let d2 = d * d;
            let n = s.x.len();
            let bands = s.cells.bands(BAND_ROWS);
            // Neighbour cells come from the positions at sorting time: a particle
            // pushed across a cell border must not reach beyond its band's rows.
            s.scratch_v2.clone_from(&s.x);
            for _ in 0..iterations {
                let (x, x0, cells) = (&s.x, &s.scratch_v2, &s.cells);
                s.disp_x.clear();
                s.disp_x.resize(n, 0.0);
                s.disp_y.clear();
                s.disp_y.resize(n, 0.0);
                // Each pair once, from its lower index (Newton's third law), in
                // bands of fixed rows: deterministic for any thread count.
                for_each_band(
                    &bands,
                    [&mut s.disp_x[..], &mut s.disp_y[..]],
                    |_, band, [ax, ay]| {
                        let off = band.write.start;
                        for i in band.own.clone() {
                            let xi = x[i];
                            for r in cells.forward_ranges(x0[i], i) {
                                for j in r {
                                    let e = xi - x[j];
                                    let r2 = e.length_squared();
                                    if r2 < d2 && r2 > 0.0 {
                                        let r = r2.sqrt();
                                        let f = e * (0.5 * (d - r) / r);
                                        ax[i - off] += f.x;
                                        ay[i - off] += f.y;
                                        ax[j - off] -= f.x;
                                        ay[j - off] -= f.y;
                                    }
                                }
                            }
                        }
                    },
                );
                s.x.par_iter_mut()
                    .zip(s.disp_x.par_iter().zip(s.disp_y.par_iter()))
                    .with_min_len(MIN_CHUNK)
                    .for_each(|(x, (dx, dy))| *x += Vec2::new(*dx, *dy));
            }
        });
    }

    /// Obstacles translate at their velocity, or, while dragged, at the velocity
    /// that takes them to their target this step (kept inside the domain); the
    /// solid cells are re-rasterised when one moved or changed speed.
    fn move_obstacles(&mut self, dt: f32) {
        let mut moved = false;
        for (k, o) in self.obstacles.iter_mut().enumerate() {
            let c = Vec2::from(o.center);
            let vel = match self.targets[k].take() {
                Some(t) if dt > 0.0 => (t - c) / dt,
                _ => Vec2::from(self.params.obstacles[k].velocity),
            };
            if vel != Vec2::from(o.velocity) {
                o.velocity = vel.into();
                moved = true;
            }
            if vel != Vec2::ZERO {
                o.center = (c + vel * dt).clamp(Vec2::ZERO, self.g.size).into();
                moved = true;
            }
        }
        if moved {
            self.rasterise();
        }
    }

    /// Open fraction and solid velocity of every cell: the ghost ring is wall,
    /// interior cells whose centre is in an obstacle take its velocity.
    fn rasterise(&mut self) {
        let g = self.g;
        for j in 0..g.rows {
            for i in 0..g.stride {
                let c = g.idx(i, j);
                let ghost = i == 0 || j == 0 || i == g.stride - 1 || j == g.rows - 1;
                let centre = Vec2::new(i as f32 - 0.5, j as f32 - 0.5) * g.h;
                let hit = if ghost {
                    None
                } else {
                    self.obstacles.iter().rposition(|o| o.contains(centre))
                };
                let (open, vel) = match (ghost, hit) {
                    (true, _) => (0.0, Vec2::ZERO),
                    (false, Some(k)) => (0.0, Vec2::from(self.obstacles[k].velocity)),
                    (false, None) => (1.0, Vec2::ZERO),
                };
                self.s[c] = open;
                self.solid_vel[c] = vel;
            }
        }
    }

    /// Phase 3: particles inside an obstacle (grown by the wall margin) are moved
    /// to its surface and lose their velocity into it (relative to the obstacle);
    /// then positions are clamped to the walls, where the velocity into the wall
    /// is removed (Ten Minute Physics 18, `handleParticleCollisions`).
    fn collide(&mut self) {
        let (lo, hi) = self.bounds();
        let m = self.margin();
        let obstacles = &self.obstacles;
        self.x
            .par_iter_mut()
            .zip(self.v.par_iter_mut())
            .with_min_len(MIN_CHUNK)
            .for_each(|(x, v)| {
                for o in obstacles {
                    push_out(o, m, x, v);
                }
                if x.x < lo.x {
                    x.x = lo.x;
                    v.x = v.x.max(0.0);
                }
                if x.x > hi.x {
                    x.x = hi.x;
                    v.x = v.x.min(0.0);
                }
                if x.y < lo.y {
                    x.y = lo.y;
                    v.y = v.y.max(0.0);
                }
                if x.y > hi.y {
                    x.y = hi.y;
                    v.y = v.y.min(0.0);
                }
                // NaN positions stay NaN (clamping above skips them) for the checks.
            });
    }

    /// Phase 4 (Bridson 2015, sec. 7.4, eq. 7.1; Ten Minute Physics 18,
    /// `transferVelocities(toGrid)`): face velocity = Σ wᵢvᵢ / Σ wᵢ with bilinear
    /// weights wᵢ; faces beside a solid take the solid's velocity. Particle counts
    /// at the cell centres (same weights) give the density of the drift
    /// compensation. Splatted in row bands ([`splat_bands`]): a fixed order of
    /// additions, deterministic for any thread count.
    fn particles_to_grid(&mut self) {
        let s = &mut *self;
        let g = s.g;
        s.counters.time(3, || {
            let st = g.stride;
            let inv_n0 = 1.0 / s.rest_count;
            let h = g.h;
            s.cells.bands_into(SPLAT_ROWS, &mut s.bands);
            let (x, v, affine) = (&s.x, &s.v, &s.affine);
            let acc = Splat {
                u: &mut s.acc_u,
                w: &mut s.acc_w,
                n: &mut s.count,
                held: &mut s.fluid,
            };
            splat_bands(&g, &s.bands, x, acc, |acc, own, base| {
                for i in own {
                    let (p, vel, [cx, cy]) = (x[i], v[i], affine[i]);
                    let [cu, cv, cc] = coords(&g, p);
                    // APIC (Jiang et al. 2015, eq. 6): each face gets v + C·(x_f − x_p);
                    // C is zero without APIC.
                    let (k, w, t) = stencil_t(&g, cu.0, cu.1);
                    for ((o, wk), d) in [0, 1, st, st + 1].into_iter().zip(w).zip(offsets_from(t)) {
                        let a = &mut acc.u[k + o - base];
                        a[0] += wk * (vel.x + h * cx.dot(d));
                        a[1] += wk;
                    }
                    let (k, w, t) = stencil_t(&g, cv.0, cv.1);
                    for ((o, wk), d) in [0, 1, st, st + 1].into_iter().zip(w).zip(offsets_from(t)) {
                        let a = &mut acc.w[k + o - base];
                        a[0] += wk * (vel.y + h * cy.dot(d));
                        a[1] += wk;
                    }
                    let (k, w) = stencil(&g, cc.0, cc.1);
                    for (o, wk) in [0, 1, st, st + 1].into_iter().zip(w) {
                        acc.n[k + o - base] += wk * inv_n0;
                    }
                    // The cell that holds p is one of the cell stencil's rows.
                    acc.held[cell_of(&g, p) - base] = true;
                }
            });
            // `prev` keeps the particles' average even on faces beside a solid, so
            // that the FLIP increment includes the wall's correction of the normal
            // velocity (otherwise particles beside the floor keep falling).
            let (sol, sv) = (&s.s, &s.solid_vel);
            let finish = |f: &mut [f32],
                          prev: &mut [f32],
                          acc: &[[f32; 2]],
                          other: usize,
                          pick: fn(Vec2) -> f32| {
                f.par_chunks_mut(st)
                    .zip(prev.par_chunks_mut(st))
                    .zip(acc.par_chunks(st))
                    .enumerate()
                    .for_each(|(j, ((fr, pr), ar))| {
                        for i in 0..st {
                            let c = j * st + i;
                            let b = c.checked_sub(other);
                            let solid_a = sol[c] == 0.0;
                            let solid_b = b.is_none_or(|b| sol[b] == 0.0);
                            let wall = match (solid_a, solid_b) {
                                (true, true) => {
                                    Some(0.5 * (pick(sv[c]) + b.map_or(0.0, |b| pick(sv[b]))))
                                }
                                (true, false) => Some(pick(sv[c])),
                                (false, true) => Some(b.map_or(0.0, |b| pick(sv[b]))),
                                (false, false) => None,
                            };
                            let [sum, weight] = ar[i];
                            let mean = if weight > 0.0 {
                                Some(sum / weight)
                            } else {
                                None
                            };
                            fr[i] = wall.or(mean).unwrap_or(0.0);
                            pr[i] = mean.unwrap_or(fr[i]);
                        }
                    });
            };
            finish(&mut s.u, &mut s.u_prev, &s.acc_u, 1, |v| v.x);
            finish(&mut s.w, &mut s.w_prev, &s.acc_w, st, |v| v.y);
        });
    }

    /// Phase 5: solid where s = 0, fluid where a particle is (cells the
    /// splatting marked), air elsewhere.
    fn mark(&mut self) {
        let s = &mut *self;
        s.counters.time(4, || {
            s.kind
                .par_iter_mut()
                .zip(s.fluid.par_iter_mut())
                .zip(s.s.par_iter())
                .with_min_len(4096)
                .for_each(|((k, f), &o)| {
                    *k = match (o == 0.0, *f) {
                        (true, _) => SOLID,
                        (false, true) => FLUID,
                        (false, false) => AIR,
                    };
                    *f = *k == FLUID;
                });
        });
    }

    /// Phase 6 (Bridson 2015, sec. 5.1 and ch. 7; Ten Minute Physics 18,
    /// `solveIncompressibility` with `compensateDrift`): the free-surface Poisson
    /// system over the fluid cells, p = 0 in air, solved by the grid solver's
    /// MIC(0)-PCG towards the net outward flux k·e·h in cells whose particle
    /// density exceeds the rest density by a fraction e > 0 (k the drift rate,
    /// at most 1/dt), then u −= (dt/ρ)∇p.
    fn project(&mut self, dt: f32) {
        let s = &mut *self;
        let g = s.g;
        let scale = dt as f64 / (s.params.density as f64 * g.h as f64);
        let k = s.params.drift_compensation.min(1.0 / dt);
        s.counters.time(5, || {
            s.poisson.build_free_surface(&g, &s.s, &s.fluid, &mut s.xp);
            if s.x_scale > 0.0 {
                let r = scale / s.x_scale;
                s.xp.par_iter_mut().with_min_len(4096).for_each(|x| *x *= r);
            }
            s.target
                .par_iter_mut()
                .zip(s.count.par_iter().zip(s.fluid.par_iter()))
                .with_min_len(4096)
                .for_each(|(t, (&c, &f))| {
                    *t = if f && k > 0.0 {
                        k * (c - 1.0).max(0.0) * g.h
                    } else {
                        0.0
                    };
                });
            // A plain comparison (no NaN rule, unlike f32::max) vectorises; a NaN
            // velocity is caught by the checks.
            let umax =
                s.u.par_iter()
                    .chain(s.w.par_iter())
                    .with_min_len(4096)
                    .fold(|| 0.0f32, |m, x| if x.abs() > m { x.abs() } else { m })
                    .reduce(|| 0.0, |a, b| if b > a { b } else { a })
                    .max(k * g.h) as f64;
            let tol = s.params.tolerance as f64 * umax.max(1e-30);
            let st = s.poisson.pcg_with_target(
                &g,
                &s.u,
                &s.w,
                &s.target,
                &mut s.xp,
                tol,
                s.params.max_iterations,
            );
            apply_gradient(&g, &s.s, &s.xp, &mut s.u, &mut s.w);
            s.x_scale = scale;
            s.iterations = st.iterations;
            let inv = (1.0 / scale) as f32;
            s.cell_pressure
                .par_iter_mut()
                .zip(s.xp.par_iter())
                .with_min_len(4096)
                .for_each(|(p, &x)| *p = x as f32 * inv);
            let (u, w, fluid, target) = (&s.u, &s.w, &s.fluid, &s.target);
            let m = (1..=g.ny)
                .into_par_iter()
                .map(|j| {
                    let mut m = 0.0f64;
                    for c in g.idx(1, j)..=g.idx(g.nx, j) {
                        if fluid[c] {
                            m = m.max((flux(&g, u, w, c) - target[c] as f64).abs());
                        }
                    }
                    m
                })
                .reduce(|| 0.0, f64::max);
            s.max_divergence = m * g.inv_h as f64;
        });
    }

    /// Phase 7 (Bridson 2015, sec. 7.4–7.5; Ten Minute Physics 18,
    /// `transferVelocities(fromGrid)`): bilinear gather over the faces that touch
    /// fluid or are a wall's normal face (free slip), v ← (1 − r)·v_PIC + r·(v + Δv_grid), r = `flip_ratio`.
    /// The particle's density (local particle count, kg/m³) and pressure
    /// (interpolated over the open cells) are gathered at the same time.
    fn grid_to_particles(&mut self) {
        let s = &mut *self;
        let g = s.g;
        let ratio = s.params.flip_ratio;
        let apic = s.params.apic;
        let st = g.stride;
        let rho0 = s.params.density;
        let n = s.x.len();
        s.density.resize(n, 0.0);
        s.pressure.resize(n, 0.0);
        let offsets = [0, 1, st, st + 1];
        s.counters.time(6, || {
            // One record per stencil point, so that the gather reads one aligned
            // 16-byte entry (one SIMD load) instead of five arrays: faces
            // (valid·v, valid·Δv, valid, 0), cells (n_c/n₀, open·p, open, 0).
            let kind = &s.kind;
            let faces = |f: &[f32], prev: &[f32], other: usize, out: &mut Vec<Vec4>| {
                out.clear();
                out.par_extend((0..f.len()).into_par_iter().with_min_len(4096).map(|c| {
                    // A face counts if it touches fluid or is a wall's normal
                    // face; faces with solid on both sides (tangential, inside a
                    // wall) are left out, so the wall is free-slip. Ten Minute
                    // Physics keeps them at the wall's velocity, a no-slip drag
                    // that held the dam-break column up (validation case
                    // `dam-break-flip`, residual height).
                    let a = kind[c];
                    let b = c.checked_sub(other).map_or(SOLID, |b| kind[b]);
                    let valid = !((a == AIR && b == AIR) || (a == SOLID && b == SOLID));
                    if valid {
                        Vec4::new(f[c], f[c] - prev[c], 1.0, 0.0)
                    } else {
                        Vec4::ZERO
                    }
                }));
            };
            faces(&s.u, &s.u_prev, 1, &mut s.rec_u);
            faces(&s.w, &s.w_prev, st, &mut s.rec_w);
            s.rec_c.clear();
            s.rec_c.par_extend(
                s.count
                    .par_iter()
                    .zip(s.cell_pressure.par_iter())
                    .zip(s.s.par_iter())
                    .with_min_len(4096)
                    .map(|((&c, &p), &o)| Vec4::new(c, o * p, o, 0.0)),
            );
            let (ru, rw, rc) = (&s.rec_u, &s.rec_w, &s.rec_c);
            let sum = |rec: &[Vec4], k: usize, wt: [f32; 4]| {
                let mut acc = Vec4::ZERO;
                for (o, wk) in offsets.into_iter().zip(wt) {
                    acc += wk * rec[k + o];
                }
                acc
            };
            let blend = |vel: f32, r: Vec4| {
                let (pic, dv, sw) = (r.x, r.y, r.z);
                if sw > 0.0 {
                    let inv = 1.0 / sw;
                    (1.0 - ratio) * pic * inv + ratio * (vel + dv * inv)
                } else {
                    vel
                }
            };
            // APIC: v = v_PIC and C = Σ ∇w_f (v_f − v) over the valid faces
            // (Jiang et al. 2015, sec. 5.3, the gradient form for multilinear
            // weights; subtracting v keeps C exact where faces are missing).
            let inv_h = g.inv_h;
            let apic_row = |rec: &[Vec4], k: usize, wt: [f32; 4], t: Vec2| {
                let r = sum(rec, k, wt);
                let (pic, sw) = (r.x, r.z);
                if sw <= 0.0 {
                    return None;
                }
                let v = pic / sw;
                let mut c = Vec2::ZERO;
                for (o, gw) in offsets.into_iter().zip(weight_gradients(t)) {
                    let r = rec[k + o];
                    c += gw * (r.z * (r.x - v));
                }
                Some((v, c * inv_h))
            };
            s.v.par_iter_mut()
                .zip(s.x.par_iter())
                .zip(s.affine.par_iter_mut())
                .zip(s.density.par_iter_mut().zip(s.pressure.par_iter_mut()))
                .with_min_len(MIN_CHUNK)
                .for_each(|(((vel, p), aff), (rho, pr))| {
                    let [cu, cv, cc] = coords(&g, *p);
                    if apic {
                        let (k, wt, t) = stencil_t(&g, cu.0, cu.1);
                        if let Some((v, c)) = apic_row(ru, k, wt, t) {
                            (vel.x, aff[0]) = (v, c);
                        }
                        let (k, wt, t) = stencil_t(&g, cv.0, cv.1);
                        if let Some((v, c)) = apic_row(rw, k, wt, t) {
                            (vel.y, aff[1]) = (v, c);
                        }
                    } else {
                        let (k, wt) = stencil(&g, cu.0, cu.1);
                        vel.x = blend(vel.x, sum(ru, k, wt));
                        let (k, wt) = stencil(&g, cv.0, cv.1);
                        vel.y = blend(vel.y, sum(rw, k, wt));
                    }
                    let (k, wt) = stencil(&g, cc.0, cc.1);
                    let r = sum(rc, k, wt);
                    let (nc, sp, so) = (r.x, r.y, r.z);
                    *rho = nc * rho0;
                    *pr = if so > 0.0 { sp / so } else { 0.0 };
                });
        });
        let m = s.params.density * s.particle_area;
        s.mass.clear();
        s.mass.resize(n, m);
    }

    /// Phase 8: positions, velocities and the pressure finite (else the first bad
    /// particle or cell is named); fastest particle for the next step.
    fn checks(&mut self) -> Result<(), SimError> {
        let s = &mut *self;
        let (x, v, p) = (&s.x, &s.v, &s.cell_pressure);
        let (bad, vmax) = s.counters.time(7, || {
            // In parallel whether all are finite; only then, serially, which is first.
            fn first_bad<T: Sync>(a: &[T], finite: impl Fn(&T) -> bool + Sync) -> Option<usize> {
                let all = a.par_chunks(MIN_CHUNK).all(|c| c.iter().all(&finite));
                if all {
                    None
                } else {
                    a.iter().position(|e| !finite(e))
                }
            }
            let bad = first_bad(x, |x| x.is_finite())
                .map(|i| ("position", "particle", i))
                .or_else(|| first_bad(v, |v| v.is_finite()).map(|i| ("velocity", "particle", i)))
                .or_else(|| first_bad(p, |p| p.is_finite()).map(|c| ("pressure", "cell", c)));
            let vmax = v
                .par_iter()
                .with_min_len(MIN_CHUNK)
                .map(|v| v.length())
                .reduce(|| 0.0, f32::max);
            (bad, vmax)
        });
        self.max_speed = vmax;
        match bad {
            None => Ok(()),
            Some((field, what, index)) => Err(SimError::NonFinite {
                step: self.step,
                time: self.time,
                field,
                what,
                index,
            }),
        }
    }

    /// Whether a point is inside a wall-free, obstacle-free part of the domain.
    fn open_at(&self, p: Vec2) -> bool {
        self.s[cell_of(&self.g, p)] > 0.0
    }
}

/// Splatting sums, (Σ w·v, Σ w) of the u and v faces and Σ w/n₀ of the cell
/// centres, and whether a cell holds a particle; or a band's rows of them.
struct Splat<'a> {
    u: &'a mut [[f32; 2]],
    w: &'a mut [[f32; 2]],
    n: &'a mut [f32],
    held: &'a mut [bool],
}

/// `a` cut at the index ranges `spans` (increasing, disjoint): one slice each.
fn cut<'a, T>(mut a: &'a mut [T], spans: &[(usize, usize)]) -> Vec<&'a mut [T]> {
    let mut at = 0;
    spans
        .iter()
        .map(|&(start, end)| {
            let (view, tail) = std::mem::take(&mut a)[start - at..].split_at_mut(end - start);
            (a, at) = (tail, end);
            view
        })
        .collect()
}

/// Zeroes `acc` and runs `f(view, own, base)` for every non-empty particle
/// band, where `view` is `acc` from padded index `base` on, covering every row
/// the bilinear stencils of the particles `own` touch. Even bands run in
/// parallel, then odd ones, when same-parity views are disjoint (otherwise
/// that parity runs band after band): either way each entry receives its
/// additions in the same order, whatever the thread count.
fn splat_bands(
    g: &Geom,
    bands: &[Band],
    x: &[Vec2],
    acc: Splat<'_>,
    f: impl Fn(Splat<'_>, std::ops::Range<usize>, usize) + Sync,
) {
    acc.u
        .par_iter_mut()
        .zip(acc.w.par_iter_mut())
        .zip(acc.n.par_iter_mut().zip(acc.held.par_iter_mut()))
        .with_min_len(4096)
        .for_each(|((u, w), (n, held))| {
            (*u, *w, *n, *held) = ([0.0; 2], [0.0; 2], 0.0, false);
        });
    // Rows spanned by the stencils (u and cell stencils share their lowest row,
    // v stencils their highest); NaN positions map to row 0, as in `stencil`.
    let row = |fy: f32| (fy as usize).min(g.rows - 2);
    let spans: Vec<(std::ops::Range<usize>, (usize, usize))> = bands
        .par_iter()
        .filter(|b| !b.own.is_empty())
        .map(|b| {
            let (lo, hi) = x[b.own.clone()]
                .iter()
                .fold((usize::MAX, 0), |(lo, hi), p| {
                    let y = p.y * g.inv_h;
                    (lo.min(row(y + 0.5)), hi.max(row(y + 1.0) + 1))
                });
            (b.own.clone(), (lo * g.stride, (hi + 1) * g.stride))
        })
        .collect();
    for parity in 0..2 {
        let (own, rows): (Vec<_>, Vec<_>) = spans.iter().skip(parity).step_by(2).cloned().unzip();
        if rows.windows(2).all(|w| w[0].1 <= w[1].0) {
            let (u, w) = (cut(acc.u, &rows), cut(acc.w, &rows));
            let (n, held) = (cut(acc.n, &rows), cut(acc.held, &rows));
            own.into_par_iter()
                .zip(rows)
                .zip(u.into_par_iter().zip(w).zip(n.into_par_iter().zip(held)))
                .for_each(|((own, (base, _)), ((u, w), (n, held)))| {
                    f(Splat { u, w, n, held }, own, base)
                });
        } else {
            for own in own {
                let view = Splat {
                    u: &mut *acc.u,
                    w: &mut *acc.w,
                    n: &mut *acc.n,
                    held: &mut *acc.held,
                };
                f(view, own, 0);
            }
        }
    }
}

/// Moves a particle out of obstacle `o` grown by `margin`, along the shortest
/// way, and removes its velocity into the obstacle (relative to the obstacle).
#[inline]
fn push_out(o: &Obstacle, margin: f32, x: &mut Vec2, v: &mut Vec2) {
    let c = Vec2::from(o.center);
    let d = *x - c;
    let normal = match o.shape {
        ObstacleShape::Circle => {
            let r = o.radius + margin;
            let len2 = d.length_squared();
            if len2 >= r * r {
                return;
            }
            let len = len2.sqrt();
            let n = if len > 1e-12 { d / len } else { Vec2::Y };
            *x = c + n * r;
            n
        }
        ObstacleShape::Rectangle => {
            let half = Vec2::from(o.size) * 0.5 + Vec2::splat(margin);
            let pen = half - d.abs();
            if pen.x <= 0.0 || pen.y <= 0.0 {
                return;
            }
            if pen.x < pen.y {
                let sx = if d.x >= 0.0 { 1.0 } else { -1.0 };
                x.x = c.x + sx * half.x;
                Vec2::new(sx, 0.0)
            } else {
                let sy = if d.y >= 0.0 { 1.0 } else { -1.0 };
                x.y = c.y + sy * half.y;
                Vec2::new(0.0, sy)
            }
        }
    };
    let vo = Vec2::from(o.velocity);
    let vn = (*v - vo).dot(normal);
    if vn < 0.0 {
        *v -= vn * normal;
    }
}

impl Solver for FlipSolver {
    fn boxed_clone(&self) -> Box<dyn Solver> {
        Box::new(self.clone())
    }

    fn kind(&self) -> &'static str {
        "flip"
    }

    fn time(&self) -> f64 {
        self.time
    }

    fn step_count(&self) -> u64 {
        self.step
    }

    fn step(&mut self, dt_limit: f64) -> Result<(), SimError> {
        self.try_step(dt_limit)
    }

    fn particles(&self) -> Option<ParticleView<'_>> {
        Some(ParticleView {
            position: &self.x,
            velocity: &self.v,
            density: &self.density,
            pressure: &self.pressure,
            mass: &self.mass,
            id: &self.id,
            rest_density: self.params.density,
            spacing: self.particle_area.sqrt(),
        })
    }

    fn grid(&self) -> Option<GridView<'_>> {
        Some(self.view())
    }

    fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    fn move_obstacle(&mut self, index: usize, target: Vec2) -> Result<(), SimError> {
        set_drag_target(&mut self.targets, index, target, self.g.size)
    }

    /// Particle energies; density errors from the particles' local density
    /// (compression only); `max_divergence` is the largest |∇·u − target| over the
    /// fluid cells, the projection's residual.
    fn diagnostics(&self) -> Diagnostics {
        let (ke, pe) = energies(&self.x, &self.v, &self.mass, self.gravity);
        let (max_e, mean_e) = density_errors(&self.density, self.params.density);
        Diagnostics {
            time: self.time,
            step: self.step,
            dt: self.dt as f64,
            particles: self.x.len(),
            kinetic_energy: ke,
            potential_energy: pe,
            max_density_error: max_e,
            mean_density_error: mean_e,
            neighbours_per_particle: 0.0,
            max_speed: self.v.iter().map(|v| v.length()).fold(0.0, f32::max) as f64,
            max_divergence: self.max_divergence,
            pressure_iterations: self.iterations as u64,
        }
    }

    fn counters(&self) -> &Counters {
        &self.counters
    }

    fn counters_mut(&mut self) -> &mut Counters {
        &mut self.counters
    }

    fn iterations_last_step(&self) -> u64 {
        self.iterations as u64
    }

    fn set_forces(&mut self, forces: &[PointForce]) {
        self.forces.clear();
        self.forces.extend_from_slice(forces);
    }

    /// Fills the open part of the disc with a lattice at the particle spacing,
    /// skipping points closer than 0.9 spacing to existing particles.
    fn add_fluid(&mut self, center: Vec2, radius: f32, velocity: Vec2) -> Result<usize, SimError> {
        let s = self.particle_area.sqrt();
        let n = (radius / s).ceil() as i32;
        let (lo, hi) = self.bounds();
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
                if (p - center).length() > radius
                    || p.cmplt(lo).any()
                    || p.cmpgt(hi).any()
                    || !self.open_at(p)
                    || near.iter().any(|q| (*q - p).length() < 0.9 * s)
                {
                    continue;
                }
                if self.x.len() >= crate::scene::MAX_PARTICLES {
                    return Ok(added);
                }
                self.x.push(p);
                self.v.push(velocity);
                self.affine.push([Vec2::ZERO; 2]);
                self.id.push(self.next_id);
                self.next_id = self.next_id.wrapping_add(1);
                self.density.push(self.params.density);
                self.pressure.push(0.0);
                self.mass.push(self.params.density * self.particle_area);
                added += 1;
            }
        }
        Ok(added)
    }

    fn remove_fluid(&mut self, center: Vec2, radius: f32) -> Result<usize, SimError> {
        let before = self.x.len();
        let keep: Vec<bool> = self
            .x
            .iter()
            .map(|p| (*p - center).length() >= radius)
            .collect();
        fn retain<T>(a: &mut Vec<T>, keep: &[bool]) {
            let mut it = keep.iter();
            a.retain(|_| *it.next().expect("same length"));
        }
        retain(&mut self.x, &keep);
        retain(&mut self.v, &keep);
        retain(&mut self.affine, &keep);
        retain(&mut self.id, &keep);
        retain(&mut self.density, &keep);
        retain(&mut self.pressure, &keep);
        retain(&mut self.mass, &keep);
        Ok(before - self.x.len())
    }

    /// Everything but the resolution and the domain applies live; changed
    /// obstacles replace the current ones.
    fn apply_scene(&mut self, scene: &Scene) -> bool {
        let SolverConfig::Flip(p) = &scene.solver else {
            return false;
        };
        if p.resolution != self.params.resolution || scene.domain != self.domain {
            return false;
        }
        if p.obstacles != self.params.obstacles {
            self.obstacles = p.obstacles.clone();
            self.targets = vec![None; p.obstacles.len()];
        }
        self.params = p.clone();
        self.gravity = Vec2::from(scene.gravity);
        self.cells = Self::cell_grid(&self.params, &self.g, self.particle_area);
        self.rasterise();
        true
    }
}

/// The built-in `flip-tank` scene resized to about `particles` particles (four
/// per fluid cell), for `flot bench flip`.
pub fn bench_scene(particles: usize) -> Result<Scene, SceneError> {
    let mut s = Scene::builtin("flip-tank")?;
    let area: f64 = s
        .blocks
        .iter()
        .map(|b| b.width as f64 * b.height as f64)
        .sum();
    // Four particles per cell: area / (h/2)² = particles.
    let h = 2.0 * (area / particles.max(1) as f64).sqrt();
    let resolution = (s.domain.width as f64 / h).round().max(4.0);
    s.set_path("solver.resolution", &format!("{resolution}"))?;
    Ok(s)
}

#[cfg(test)]
mod tests;

//! WCSPH's neighbour list with a skin (the Verlet list of molecular dynamics:
//! Verlet 1967; Allen & Tildesley 1987, sec. 5.3.1).
//!
//! The list holds each particle's forward neighbours (the pairs of the forward
//! half-stencil, [`CellGrid::forward_ranges`]) closer than h(1 + skin) at its
//! build. While no particle has moved more than skin·h/2 since, every pair
//! closer than h is in it, so the list, the cell sort and the particles' order
//! are kept over several steps: at the WCSPH time step (sound speed ten times
//! the flow's) a particle moves at most ~Δx/30 per step.
//!
//! Why a list, when the grid's cell rows are already contiguous: a pass over
//! cell rows in packs of eight fills 37% of its lanes with real pairs (the
//! forward rows hold about twice the forward neighbours, and the rows' last
//! packs are partly empty); a list of real pairs fills nearly all of four lanes,
//! at the cost of gathering each neighbour's record. Measured on the 100k dam
//! break (`flot bench sph --particles 100000`, one thread, 2026-12-14), against
//! the cell-row passes: density 9.3 → 8.2 ms, forces 12.4 → 9.9 ms, neighbours
//! 2.0 → 0.95 ms (the sort and the list only on the steps that rebuild), 4.0 →
//! 4.8 M particle-steps/s, and 5.5 M with the changes it allowed (see
//! docs/sph-perf-notes.md). That start is a lattice, whose pairs just beyond h
//! are few; over the whole 0.5 s of the 10k dam break the first version was 7%
//! faster. Skins of 0.05 and 0.075 do as well as 0.1 there; 0.2 is slower
//! (twice the extra pairs), 0 (a build every step) too.
//!
//! The lists are stored per band of the symmetric passes ([`CellGrid::bands`]),
//! whose write ranges stay valid as long as the order does not change.

use super::MIN_CHUNK;
use super::boundary::Boundary;
use crate::lanes::{
    Half, Lane, Lanes, Pack, for_each_band, for_each_band_with, for_each_chunk, gather_half, lane,
    other_than,
};
use crate::neighbours::{Band, CellGrid};
use glam::Vec2;
use rayon::prelude::*;

/// A particle's fields, gathered together: x, y, vx, vy, 1/ρ, p/ρ², m and ρ
/// (32 bytes: one cache line holds two records).
pub(super) type Record = [f32; 8];

/// Index of each field in a [`Record`].
pub(super) mod field {
    pub const X: usize = 0;
    pub const Y: usize = 1;
    pub const VX: usize = 2;
    pub const VY: usize = 3;
    pub const INV_RHO: usize = 4;
    pub const P_OVER_RHO2: usize = 5;
    pub const M: usize = 6;
    /// Read by the δ-SPH diffusion of continuity density only; it fills what
    /// would be the record's pad, so gathering it costs nothing.
    pub const RHO: usize = 7;
}

/// The forward lists of the particles of one band.
#[derive(Debug, Clone, Default)]
struct BandList {
    /// `start[k]..start[k + 1]` index the list of particle `own.start + k`,
    /// padded with the particle itself to a multiple of four.
    start: Vec<u32>,
    /// Sorted index j of each forward neighbour.
    j: Vec<u32>,
    /// Each listed pair's kernel factor (dW/dr)/r at the current positions,
    /// index-aligned with `j`: written by [`VerletList::symmetric_pass`] (the
    /// summation density), read by [`VerletList::symmetric_pass_staged`]
    /// where its term says so ([`StagedTerm::KEPT`]).
    g: Vec<f32>,
}

/// The neighbour list and the gather records, see the module documentation.
#[derive(Debug, Clone, Default)]
pub(super) struct VerletList {
    bands: Vec<BandList>,
    /// Predicted positions at the last build.
    at: Vec<Vec2>,
    /// Whether the lists hold the current particles in their current order;
    /// cleared when particles are added, removed or rolled back.
    pub valid: bool,
    /// Each particle's fields for the list passes (sorted order).
    pub rec: Vec<Record>,
    /// Builds since the solver started.
    pub builds: u64,
    /// The particles that can come within h of a wall particle before the
    /// next build (sorted indices, increasing): the passes' wall terms visit
    /// these only, not every particle.
    pub near_wall: Vec<u32>,
    /// Scratch: each `near_wall` particle's wall density sum and pair count.
    pub wall_density: Vec<(f32, u64)>,
    /// Scratch: each `near_wall` particle's wall acceleration and density rate.
    pub wall_accel: Vec<(Vec2, f32)>,
    /// Each wall particle's fluid candidates, the sorted fluid particles closer
    /// than the grid's radius (h plus the skin) at the build, in the grid's
    /// order: `wall_j[wall_start[b]..wall_start[b + 1]]` for wall particle b.
    /// While the list holds, every fluid particle within h of b is among them.
    pub wall_start: Vec<u32>,
    /// See `wall_start`.
    pub wall_j: Vec<u32>,
    /// The wall particles with candidates (increasing).
    pub wall_near: Vec<u32>,
    /// Scratch: each `wall_near` particle's extrapolated state.
    pub wall_values: Vec<[f32; 4]>,
    /// Each `near_wall` particle's wall candidates, the wall particles closer
    /// than the grid's radius at the build: `near_j[near_start[q]..near_start[q
    /// + 1]]` for `near_wall[q]`, padded to a multiple of four with the index of
    /// the far record at the end of `wall_rec`.
    pub near_start: Vec<u32>,
    /// See `near_start`.
    pub near_j: Vec<u32>,
    /// Scratch of the build: where each `near_wall` particle's next wall
    /// candidate goes in `near_j`.
    near_fill: Vec<u32>,
    /// The wall particles' records (as the fluid's: x, y, v, 1/ρ, p/ρ², m),
    /// and one far beyond the domain, with no mass, for the padding lanes.
    /// The extrapolated fields of the `wall_near` particles are refreshed
    /// every step ([`VerletList::refresh_wall_records`]).
    pub wall_rec: Vec<Record>,
}

/// Where the padding record of `VerletList::wall_rec` sits (m): far enough
/// that every kernel vanishes, near enough that r² stays finite in f32.
const FAR: f32 = 1e15;

/// A symmetric pair term over list neighbours, for lanes of either width.
pub(super) trait ListTerm<const N: usize>: Sync + Copy {
    /// What the particle with record `me` receives and what each neighbour
    /// lane (records `rec[js[l]]`, see [`Lane::gather_records`]) receives,
    /// the mask of the pairs to count, and each pair's kernel factor
    /// (dW/dr)/r, kept for a later pass; `valid` marks the lanes to evaluate.
    fn eval<L: Lane>(
        &self,
        me: &Record,
        rec: &[Record],
        js: &[u32],
        valid: L,
    ) -> ([L; N], [L; N], L, L);
    /// What the particle with record `me` adds to itself, once (the self
    /// term of a sum).
    fn own(&self, me: &Record) -> [f32; N];
}

impl VerletList {
    /// The records, sized for `n` particles, and the predicted positions at
    /// the last build (None when the lists do not hold these particles).
    pub fn records_and_build_positions(&mut self, n: usize) -> (&mut [Record], Option<&[Vec2]>) {
        self.rec.resize(n, [0.0; 8]);
        let at = (self.valid && self.at.len() == n).then_some(&self.at[..]);
        (&mut self.rec, at)
    }

    /// Rebuilds the lists of the sorted particles in `fl` from the grid, with
    /// every forward pair closer than the grid's radius (h plus the skin), the
    /// particles that `walls` may reach (positions `x`) while none moves more
    /// than `half_skin` (m), and each wall particle's fluid candidates.
    pub fn build(
        &mut self,
        grid: &CellGrid,
        bands: &[Band],
        fl: &Lanes,
        x: &[Vec2],
        walls: &Boundary,
        half_skin: f32,
    ) {
        self.near_wall.clear();
        self.near_wall
            .extend((0..x.len() as u32).filter(|&i| walls.may_reach(x[i as usize], half_skin)));
        self.wall_start.clear();
        self.wall_j.clear();
        self.wall_near.clear();
        self.wall_start.push(0);
        for (b, &xb) in walls.x.iter().enumerate() {
            grid.for_each_neighbour(xb, x, |j, _| self.wall_j.push(j as u32));
            if self.wall_j.len() > *self.wall_start.last().expect("starts at 0") as usize {
                self.wall_near.push(b as u32);
            }
            self.wall_start.push(self.wall_j.len() as u32);
        }
        let nb = walls.x.len();
        let l = &walls.lanes;
        self.wall_rec.clear();
        self.wall_rec.extend((0..nb).map(|b| {
            let xb = walls.x[b];
            [
                xb.x,
                xb.y,
                l.vx[b],
                l.vy[b],
                l.inv_rho[b],
                l.p_over_rho2[b],
                l.m[b],
                0.0,
            ]
        }));
        self.wall_rec.push([FAR, FAR, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        // Each near-wall particle's wall candidates: the wall lists above,
        // transposed (the wall grid's cells reach only h, not h plus the skin).
        // A pair beyond the near-wall particles is beyond reach until the next
        // build. Counted, padded, then filled in increasing wall order.
        let near = &self.near_wall;
        let nq = near.len();
        self.near_start.clear();
        self.near_start.resize(nq + 1, 0);
        for &j in &self.wall_j {
            if let Ok(q) = near.binary_search(&j) {
                self.near_start[q + 1] += 1;
            }
        }
        for q in 0..nq {
            self.near_start[q + 1] =
                self.near_start[q] + self.near_start[q + 1].next_multiple_of(4);
        }
        self.near_j.clear();
        self.near_j.resize(self.near_start[nq] as usize, nb as u32);
        self.near_fill.clear();
        self.near_fill.extend_from_slice(&self.near_start[..nq]);
        for b in 0..nb {
            for &j in &self.wall_j[self.wall_start[b] as usize..self.wall_start[b + 1] as usize] {
                if let Ok(q) = near.binary_search(&j) {
                    self.near_j[self.near_fill[q] as usize] = b as u32;
                    self.near_fill[q] += 1;
                }
            }
        }
        let reach2 = Pack::splat(grid.radius() * grid.radius());
        self.bands.resize_with(bands.len(), BandList::default);
        self.bands
            .par_iter_mut()
            .zip(bands.par_iter())
            .for_each(|(list, band)| {
                list.start.clear();
                list.j.clear();
                list.g.clear();
                list.start.push(0);
                for i in band.own.clone() {
                    let xi = Vec2::new(fl.x[i], fl.y[i]);
                    let first = list.j.len();
                    for r in grid.forward_ranges(xi, i) {
                        for_each_chunk(r, |base, valid| {
                            let dx = Pack::splat(xi.x) - lane(&fl.x, base);
                            let dy = Pack::splat(xi.y) - lane(&fl.y, base);
                            let near = valid & (dx * dx + dy * dy).simd_lt(reach2);
                            let mut bits = near.to_bitmask();
                            while bits != 0 {
                                list.j.push(base as u32 + bits.trailing_zeros());
                                bits &= bits - 1;
                            }
                        });
                    }
                    let len = list.j.len() - first;
                    // Padded with i, which no real pair holds (j > i): a
                    // padding lane is told by its index ([`other_than`]), and
                    // its gathers stay in bounds.
                    list.j.resize(first + len.next_multiple_of(4), i as u32);
                    list.start.push(list.j.len() as u32);
                }
            });
        self.at.clear();
        self.at.extend_from_slice(x);
        self.valid = true;
        self.builds += 1;
    }

    /// The extrapolated fields (v, 1/ρ, p/ρ²) of the wall records of the
    /// wall particles with fluid candidates, from the walls' lanes.
    pub fn refresh_wall_records(&mut self, l: &Lanes) {
        for &b in &self.wall_near {
            let (b, r) = (b as usize, &mut self.wall_rec[b as usize]);
            r[field::VX..=field::P_OVER_RHO2].copy_from_slice(&[
                l.vx[b],
                l.vy[b],
                l.inv_rho[b],
                l.p_over_rho2[b],
            ]);
        }
    }

    /// Fills the records' positions `x`, velocities `v` and masses `m` (1/ρ
    /// and p/ρ² follow with the pressure).
    pub fn load_records(&mut self, x: &[Vec2], v: &[Vec2], m: &[f32]) {
        self.rec.resize(x.len(), [0.0; 8]);
        self.rec
            .par_iter_mut()
            .zip(x.par_iter().zip(v.par_iter()).zip(m.par_iter()))
            .with_min_len(MIN_CHUNK)
            .for_each(|(r, ((x, v), &m))| {
                r[field::X] = x.x;
                r[field::Y] = x.y;
                r[field::VX] = v.x;
                r[field::VY] = v.y;
                r[field::M] = m;
            });
    }

    /// Evaluates `term` for every list pair, four at a time (eight, with a
    /// list's last four on four, were slower: forces 9.9 → 10.65 ms at 100k,
    /// the wider term spills), and adds its two results into `out[k][i]` and
    /// `out[k][j]` (Newton's third law: each pair once), in bands
    /// ([`for_each_band`]: the order of the additions, hence the result, does
    /// not depend on the thread count). Entries of `out` are added to, not
    /// overwritten; each particle's [`ListTerm::own`] is added with its pairs.
    /// Returns the number of pairs counted.
    pub fn symmetric_pass<const N: usize>(
        &mut self,
        bands: &[Band],
        out: [&mut [f32]; N],
        term: &impl ListTerm<N>,
    ) -> u64 {
        let pairs = std::sync::atomic::AtomicU64::new(0);
        let rec = &self.rec;
        for_each_band_with(bands, out, &mut self.bands, |_, band, mut view, list| {
            let off = band.write.start;
            // A local copy: see `ForceTerm::k`. Once per band, with the
            // loop's other constants, rather than once per particle (through
            // a per-particle closure, its captures were reloaded and the
            // kernel's constants splatted again for every particle).
            let term = *term;
            list.g.resize(list.j.len(), 0.0);
            let mut count = 0u64;
            for (k, i) in band.own.clone().enumerate() {
                let me = rec[i];
                let at = list.start[k] as usize..list.start[k + 1] as usize;
                let (js, gs) = (&list.j[at.clone()], &mut list.g[at]);
                let mut acc = [Half::ZERO; N];
                for (j4, g4) in js.chunks_exact(4).zip(gs.chunks_exact_mut(4)) {
                    let (to_i, to_j, ok, g) = term.eval(&me, rec, j4, other_than(j4, i));
                    g4.copy_from_slice(&g.to_array());
                    // Four consecutive neighbours (a third of the chunks; the
                    // list is increasing, its padding i below every neighbour)
                    // take one vector read-modify-write instead of four scalar
                    // ones: density 4.26–4.32 → 4.15–4.17 ms at 100k, one
                    // thread, 2026-12-22; bit-identical.
                    let run = j4[3] == j4[0] + 3;
                    for f in 0..N {
                        acc[f] += to_i[f];
                        if run {
                            let at = j4[0] as usize - off;
                            let e = &mut view[f][at..at + 4];
                            let sum = Half::from([e[0], e[1], e[2], e[3]]) + to_j[f];
                            e.copy_from_slice(&sum.to_array());
                        } else {
                            to_j[f].each(|l, x| view[f][j4[l] as usize - off] += x);
                        }
                    }
                    count += pairs_in(ok.bitmask());
                }
                let own = term.own(&me);
                for f in 0..N {
                    view[f][i - off] += own[f] + acc[f].sum();
                }
            }
            pairs.fetch_add(count, std::sync::atomic::Ordering::Relaxed);
        });
        pairs.into_inner()
    }

    /// Evaluates a term in two stages ([`StagedTerm`]) for every list pair,
    /// four at a time, and adds its results into one interleaved entry per
    /// particle, `out[i][k]` and `out[j][k]` (each pair once, in bands as in
    /// [`VerletList::symmetric_pass`]): a neighbour's results are one 16-byte
    /// load, add and store after a 4 × 4 transpose of the lanes. For each block
    /// of up to [`STAGE_BLOCK`] chunks of a particle's list, every chunk's
    /// first stage runs before the second stages. It counts no pairs: the
    /// summation pass does.
    ///
    /// Why two stages: a force chunk is about 220 instructions on one chain of
    /// some 75 cycles (gather, r², 1/r, dW/dr, the pressure and viscosity
    /// factors, the mass, the transpose, the add into j), and the core's
    /// window holds little more than one chunk, so chunks did not overlap: 60
    /// cycles per chunk at 100k. The first stage (positions and velocities to
    /// the kernel factor) depends only on the gathered records, so a block of
    /// them overlaps; the second starts from values already computed.
    /// Measured at 100k, one thread, alternated (Zen 3 VM, 2026-12-22): forces
    /// 6.6–7.0 → 5.8–6.1 ms (summation), 7.57–7.58 → 6.87–6.89 ms
    /// (continuity); bit-identical. The scatter as a third stage was slower
    /// (5.82–5.85 → 5.99–6.16 ms).
    ///
    /// A term with [`StagedTerm::KEPT`] takes each pair's kernel factor from
    /// the list, where the summation pass left it (the list's indexing panics
    /// if no summation has run since the build).
    pub fn symmetric_pass_staged<const N: usize, T: StagedTerm<N>>(
        &self,
        bands: &[Band],
        out: &mut [[f32; 4]],
        term: &T,
    ) {
        const { assert!(N <= 4, "four results per entry") };
        for_each_band(bands, [out], |b, band, [view]| {
            let list = &self.bands[b];
            let off = band.write.start;
            // A local copy: see `ForceTerm::k`.
            let term = *term;
            let mut staged = [T::EMPTY; STAGE_BLOCK];
            for (k, i) in band.own.clone().enumerate() {
                let me = self.rec[i];
                let at = list.start[k] as usize..list.start[k + 1] as usize;
                let js = &list.j[at.clone()];
                let gs = if T::KEPT { &list.g[at] } else { &[][..] };
                let mut acc = [Half::ZERO; N];
                for (b0, block) in (0..)
                    .step_by(4 * STAGE_BLOCK)
                    .zip(js.chunks(4 * STAGE_BLOCK))
                {
                    for (c, (s, j4)) in staged.iter_mut().zip(block.chunks_exact(4)).enumerate() {
                        let g = if T::KEPT {
                            let g4 = &gs[b0 + 4 * c..b0 + 4 * c + 4];
                            Half::from([g4[0], g4[1], g4[2], g4[3]])
                        } else {
                            Half::ZERO
                        };
                        *s = term.first(&me, gather_half(&self.rec, j4, 0), g);
                    }
                    for (s, j4) in staged.iter().zip(block.chunks_exact(4)) {
                        let (to_i, to_j) = term.second(&me, s, gather_half(&self.rec, j4, 1));
                        for (a, t) in acc.iter_mut().zip(to_i) {
                            *a += t;
                        }
                        let mut cols = [Half::ZERO; 4];
                        cols[..N].copy_from_slice(&to_j);
                        for (l, add) in Half::transpose(cols).into_iter().enumerate() {
                            let e = &mut view[j4[l] as usize - off];
                            *e = (Half::from(*e) + add).to_array();
                        }
                    }
                }
                let e = &mut view[i - off];
                for f in 0..N {
                    e[f] += acc[f].sum();
                }
            }
        });
    }
}

/// Chunks of a list whose first stages run before their second stages in
/// [`VerletList::symmetric_pass_staged`].
const STAGE_BLOCK: usize = 8;

/// A symmetric pair term on four lanes in two stages, so that a pass runs the
/// first stage of several chunks, which depend on nothing but the gathered
/// records, before their second stages ([`VerletList::symmetric_pass_staged`]).
pub(super) trait StagedTerm<const N: usize>: Sync + Copy {
    /// What the first stage hands the second.
    type Stage: Copy;
    /// A placeholder stage.
    const EMPTY: Self::Stage;
    /// Whether the first stage takes each pair's kernel factor (dW/dr)/r as
    /// the summation pass kept it (which must then have run at the same
    /// positions); otherwise it is handed zero.
    const KEPT: bool;
    /// The first stage from the first halves of the neighbours' records
    /// (fields 0..4, one lane per neighbour) and the pairs' kept kernel
    /// factors `g`.
    fn first(&self, me: &Record, nb: [Half; 4], g: Half) -> Self::Stage;
    /// What the particle and each neighbour receive, from the stage and the
    /// second halves of the records (fields 4..8).
    fn second(&self, me: &Record, s: &Self::Stage, nb: [Half; 4]) -> ([Half; N], [Half; N]);
}

/// Set bits of a mask of up to eight lanes, by table: `count_ones` is a dozen
/// instructions on the baseline x86-64 target (no `popcnt`).
#[inline(always)]
pub(super) fn pairs_in(mask: u32) -> u64 {
    const BITS: [u8; 16] = [0, 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2, 3, 3, 4];
    (BITS[(mask & 15) as usize] + BITS[((mask >> 4) & 15) as usize]) as u64
}

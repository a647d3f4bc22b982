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
//! 2.0 → 0.95 ms (the sort and the list only on the steps that rebuild), 4.0 → 4.8 M
//! particle-steps/s. That start is a lattice, whose pairs just beyond h are few;
//! over the whole 0.5 s of the 10k dam break the run is 7% faster. Skins of
//! 0.05 and 0.075 do as well as 0.1 there; 0.2 is slower (twice the extra pairs).
//!
//! The lists are stored per band of the symmetric passes ([`CellGrid::bands`]),
//! whose write ranges stay valid as long as the order does not change.

use super::MIN_CHUNK;
use crate::lanes::{Half, Lane, Lanes, Pack, for_each_band, for_each_chunk, lane};
use crate::neighbours::{Band, CellGrid};
use glam::Vec2;
use rayon::prelude::*;

/// Lanes of the list passes: four pairs (two SSE registers per 8-lane pack
/// would gather twice as many scalars per chunk, for the same arithmetic).
pub(super) type Quad = Half;

/// A particle's fields, gathered together: x, y, vx, vy, 1/ρ, p/ρ², m, and a
/// pad to 32 bytes (one cache line holds two records).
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
}

/// The forward lists of the particles of one band.
#[derive(Debug, Clone, Default)]
struct BandList {
    /// `start[k]..start[k + 1]` index the list of particle `own.start + k`,
    /// padded with the particle itself to a multiple of four.
    start: Vec<u32>,
    /// Real (unpadded) length of each list.
    len: Vec<u32>,
    /// Sorted index j of each forward neighbour.
    j: Vec<u32>,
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
}

/// One evaluation of a list pass over four pairs: what particle i receives,
/// what each neighbour lane receives, and the mask of the pairs to count (a
/// constant zero where the caller does not need the count: it then compiles
/// away).
pub(super) type QuadOut<const N: usize> = ([Quad; N], [Quad; N], Quad);

impl VerletList {
    /// Whether the lists must be rebuilt before a step at predicted positions
    /// `x`: invalid, or some particle moved more than `half_skin` (m) since.
    pub fn stale(&self, x: &[Vec2], half_skin: f32) -> bool {
        if !self.valid || self.at.len() != x.len() {
            return true;
        }
        let limit = half_skin * half_skin;
        !x.par_iter()
            .zip(self.at.par_iter())
            .with_min_len(4 * MIN_CHUNK)
            .all(|(&p, &q)| (p - q).length_squared() <= limit)
    }

    /// Rebuilds the lists of the sorted particles in `fl` from the grid, with
    /// every forward pair closer than the grid's radius (h plus the skin).
    pub fn build(&mut self, grid: &CellGrid, bands: &[Band], fl: &Lanes, x: &[Vec2]) {
        let reach2 = Pack::splat(grid.radius() * grid.radius());
        self.bands.resize_with(bands.len(), BandList::default);
        self.bands
            .par_iter_mut()
            .zip(bands.par_iter())
            .for_each(|(list, band)| {
                list.start.clear();
                list.len.clear();
                list.j.clear();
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
                    list.len.push(len as u32);
                    // Padded with i: a padding lane is masked out by `len`, and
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

    /// Fills the records' positions, velocities and masses from `fl` (1/ρ and
    /// p/ρ² follow with the pressure).
    pub fn load_records(&mut self, fl: &Lanes, n: usize) {
        self.rec.resize(n, [0.0; 8]);
        self.rec
            .par_iter_mut()
            .enumerate()
            .with_min_len(MIN_CHUNK)
            .for_each(|(i, r)| {
                r[field::X] = fl.x[i];
                r[field::Y] = fl.y[i];
                r[field::VX] = fl.vx[i];
                r[field::VY] = fl.vy[i];
                r[field::M] = fl.m[i];
            });
    }

    /// Evaluates `pair(me, js, valid)` for every list pair, four at a time (`me`
    /// the record of particle i, `js` the neighbours' sorted indices, `valid`
    /// the lanes that are real pairs),
    /// and adds its two results into `out[k][i]` and `out[k][j]` (Newton's
    /// third law: each pair once), in bands ([`for_each_band`]: the order of the
    /// additions, hence the result, does not depend on the thread count).
    /// Entries of `out` are added to, not overwritten. Returns the number of
    /// pairs counted.
    pub fn symmetric_pass<const N: usize>(
        &self,
        bands: &[Band],
        out: [&mut [f32]; N],
        pair: impl Fn(&Record, [usize; 4], Quad) -> QuadOut<N> + Sync,
    ) -> u64 {
        let pairs = std::sync::atomic::AtomicU64::new(0);
        let index = Quad::from([0.0, 1.0, 2.0, 3.0]);
        for_each_band(bands, out, |b, band, view| {
            let list = &self.bands[b];
            let off = band.write.start;
            let mut count = 0u64;
            for (k, i) in band.own.clone().enumerate() {
                let js = &list.j[list.start[k] as usize..list.start[k + 1] as usize];
                let len = list.len[k] as usize;
                // Copied once: the closure's splats then come from the stack,
                // not through bounds-checked loads for every four pairs.
                let me = self.rec[i];
                let mut acc = [Quad::ZERO; N];
                for (c, j4) in js.chunks_exact(4).enumerate() {
                    let j = [j4[0], j4[1], j4[2], j4[3]].map(|j| j as usize);
                    let valid = index.lt(Quad::splat((len - 4 * c) as f32));
                    let (to_i, to_j, ok) = pair(&me, j, valid);
                    for f in 0..N {
                        acc[f] += to_i[f];
                        let t = to_j[f].to_array();
                        for l in 0..4 {
                            view[f][j[l] - off] += t[l];
                        }
                    }
                    count += ok.to_bitmask().count_ones() as u64;
                }
                for f in 0..N {
                    let a = acc[f].to_array();
                    view[f][i - off] += (a[0] + a[1]) + (a[2] + a[3]);
                }
            }
            pairs.fetch_add(count, std::sync::atomic::Ordering::Relaxed);
        });
        pairs.into_inner()
    }
}

/// The records of the four neighbours `j`, by reference (one bounds check
/// each; copies of the records went through the stack).
#[inline(always)]
pub(super) fn records(rec: &[Record], j: [usize; 4]) -> [&Record; 4] {
    j.map(|j| &rec[j])
}

/// Field `f` of four records, as lanes.
#[inline(always)]
pub(super) fn column(r: &[&Record; 4], f: usize) -> Quad {
    Quad::from([r[0][f], r[1][f], r[2][f], r[3][f]])
}

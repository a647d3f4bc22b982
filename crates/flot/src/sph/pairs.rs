//! Neighbour lists with the kernel values of each pair, built once per step for
//! the solver that sweeps the same neighbourhood many times: DFSPH's pressure
//! iterations. The geometry (r, W, ∇W) is evaluated once per step instead of
//! once per sweep, and a sweep streams through compact arrays: no padding lanes,
//! no kernel evaluation, no wall-particle loop (the static walls reduce to three
//! sums per particle).
//!
//! The lists are *full* (both i→j and j→i are stored). A gathering pass
//! ([`PairLists::map`]: the viscosity, the warm starts, the divergence check)
//! has each particle write its own result, so it runs in parallel over blocks
//! of particles with no write conflicts; the Gauss–Seidel sweeps
//! ([`PairLists::sweep_in_place`]) also push into the neighbours, band by band
//! of cell rows. Every sum is taken in list order and every visit in an order
//! fixed by the bands, whatever the thread count (deterministic).

use super::Boundary;
use crate::kernels::Kernel;
use crate::lanes::for_each_band_over;
use crate::lanes::{LANES, Lanes, Pack, for_each_chunk, lane, recip, rsqrt, total};
use crate::neighbours::{Band, CellGrid};
use glam::Vec2;
use rayon::prelude::*;

/// Particles per block: the unit of parallel work (the results do not depend on it).
const BLOCK: usize = 256;

/// For each mask of a pack's lanes: the lanes set, in order (the rest 0), and
/// how many. Compaction by table: the list build stores a chunk's neighbours as
/// eight indices at once (base + lanes, two vector adds) and advances by the
/// count. As u32 (8 KiB), the adds need no widening: 2% off the build against
/// u16, 4% against u8 (whose lanes were extracted one by one).
static COMPACT: [([u32; LANES], u32); 1 << LANES] = {
    let mut t = [([0; LANES], 0); 1 << LANES];
    let mut mask = 0;
    while mask < 1 << LANES {
        let (mut l, mut n) = (0, 0);
        while l < LANES {
            if mask & (1 << l) != 0 {
                t[mask].0[n] = l as u32;
                n += 1;
            }
            l += 1;
        }
        t[mask].1 = n as u32;
        mask += 1;
    }
    t
};

/// Pairs of a particle's list: padded to a multiple of this with pairs of
/// zero values (W = ∇W = f = 0, j = i), so that the sweeps'
/// loops over four pairs at a time have no remainder to run.
pub(super) const PAIR_PAD: usize = 4;

/// The neighbours of one particle and their pair values, index-aligned,
/// [`PAIR_PAD`]-padded: a padding pair adds nothing to any sum.
#[derive(Debug, Clone, Copy)]
pub(super) struct Pairs<'a> {
    /// Sorted index j of each neighbour.
    pub j: &'a [u32],
    /// mⱼ∇ᵢWᵢⱼ (kg/m³ per m), x and y interleaved (two values per pair): a
    /// sweep loads two pairs' gradients as one 4-lane vector.
    pub g: &'a [f32],
    /// mⱼWᵢⱼ (kg/m³).
    pub w: &'a [f32],
    /// mⱼ (xᵢⱼ·∇ᵢWᵢⱼ)/(rᵢⱼ² + η²), Morris et al. (1997, eq. 8)'s viscous factor.
    pub f: &'a [f32],
}

/// The lists of the particles `first..first + len`.
#[derive(Debug, Clone, Default)]
struct Block {
    first: usize,
    /// Fluid pairs of the block's particles, padding left out.
    fluid_pairs: u64,
    /// Fluid–wall pairs of the block's particles.
    wall_pairs: u64,
    /// `start[k]..start[k + 1]` index the pairs of particle `first + k`.
    start: Vec<u32>,
    j: Vec<u32>,
    g: Vec<f32>,
    w: Vec<f32>,
    f: Vec<f32>,
    /// Build scratch, persistent (see [`Scratch`]).
    scratch: Scratch,
}

/// A block's build scratch for one particle ([`PairLists::build`]): the
/// offsets and masses of its neighbours (gathered by their compacted indices;
/// the masses filled when all particles have one), the kernel's input, padded
/// with a pack of zeros. Kept with the block, so the build allocates nothing
/// once it has grown to the largest neighbourhood.
#[derive(Debug, Clone, Default)]
struct Scratch {
    dx: Vec<f32>,
    dy: Vec<f32>,
    m: Vec<f32>,
}

impl Scratch {
    /// Room for `candidates` pairs and a pack of padding.
    #[inline(always)]
    fn reserve(&mut self, candidates: usize) {
        let need = candidates + LANES;
        if self.m.len() < need {
            self.dx.resize(need, 0.0);
            self.dy.resize(need, 0.0);
            self.m.resize(need, 0.0);
        }
    }
}

impl Block {
    /// Room in the lists for pairs up to `len`. They only grow: the memory
    /// of the largest build is kept, and a build writes no zeros first.
    #[inline(always)]
    fn reserve(&mut self, len: usize) {
        if self.j.len() < len {
            let len = len.max(2 * self.j.len());
            self.j.resize(len, 0);
            self.w.resize(len, 0.0);
            self.f.resize(len, 0.0);
            self.g.resize(2 * len, 0.0);
        }
    }

    #[inline(always)]
    fn pairs(&self, k: usize) -> Pairs<'_> {
        let r = self.start[k] as usize..self.start[k + 1] as usize;
        Pairs {
            j: &self.j[r.clone()],
            g: &self.g[2 * r.start..2 * r.end],
            w: &self.w[r.clone()],
            f: &self.f[r],
        }
    }
}

/// Per-particle sums, with the same mass weighting as [`Pairs`]: of the
/// gradient over all neighbours, and over the (static, zero-velocity) walls.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Sums {
    /// Σⱼ mⱼ∇ᵢWᵢⱼ + Σ_b m_b∇ᵢW_ib: with it, a sweep's Σⱼ mⱼ(aᵢ − aⱼ)∇Wᵢⱼ is
    /// aᵢ·(this) − Σⱼ aⱼ mⱼ∇Wᵢⱼ, one gather per pair ([`gather_dot`], [`gather_scale`]).
    pub grad_total: Vec2,
    /// The direction of Σ_b m_b∇ᵢW_ib, into the walls near the particle (zero
    /// away from them), normalised here, where the build's other work hides
    /// the square root and the division, rather than in a pass of its own.
    pub into_walls: Vec2,
    /// Σ_b m_bW_ib.
    pub w: f32,
    /// Σ_b m_b (x_ib·∇ᵢW_ib)/(r² + η²).
    pub f: f32,
}

/// Neighbour lists of all particles, in blocks; see the module documentation.
#[derive(Debug, Default)]
pub(super) struct PairLists {
    /// Whether the lists were built (false in a clone, see `Clone`).
    pub built: bool,
    blocks: Vec<Block>,
    /// Per-particle sums of each particle.
    pub sums: Vec<Sums>,
    /// Directed fluid pairs (i ≠ j) in the lists.
    pub fluid_pairs: u64,
    /// Fluid–wall pairs.
    pub wall_pairs: u64,
    /// Whether every particle has the same mass (blocks of one spacing), found
    /// at the build: the sweeps then need no mass ratio per pair.
    pub uniform_mass: bool,
    /// Per-block partial sums and maxima of a sweep (reused: no allocation per sweep).
    partial: Vec<(f64, f64)>,
}

/// A clone holds no lists (`built == false`): they are a function of the
/// sorted positions, which the clone rebuilds alike before its next step
/// (`SphSolver::try_step_dfsph`), so it continues bit for bit. Copying them
/// was most of a 100k DFSPH simulation's clone, which the app takes after
/// every batch of steps: 35 MiB and 21 ms, now 17 MiB and 9–10 ms (2026-12-25).
impl Clone for PairLists {
    fn clone(&self) -> Self {
        PairLists::default()
    }
}

impl PairLists {
    /// Rebuilds the lists of the sorted particles in `lanes` (positions and masses)
    /// through `grid`, and the per-particle sums (walls through `bnd`), for kernel
    /// `k`. Also writes, per particle, the summation density ρᵢ = mᵢW(0) + Σⱼ mⱼWᵢⱼ + Σ_b m_bW_ib (Akinci et al. 2012,
    /// eq. 5) and the DFSPH factor αᵢ = ρᵢ / (|Σⱼ mⱼ∇Wᵢⱼ + Σ_b m_b∇W_ib|² +
    /// Σⱼ |mⱼ∇Wᵢⱼ|²) (Bender & Koschier 2017, eq. 11; 0 with no gradient),
    /// and 1/ρᵢ into `lanes.inv_rho` (here rather than in a pass of its own).
    pub fn build<K: Kernel>(
        &mut self,
        k: &K,
        grid: &CellGrid,
        bnd: &Boundary,
        lanes: &mut Lanes,
        density: &mut Vec<f32>,
        alpha: &mut Vec<f32>,
    ) {
        let mut inv_rho = std::mem::take(&mut lanes.inv_rho);
        let fl = &*lanes;
        let n = fl.x.len() - LANES;
        inv_rho.resize(n + LANES, 0.0);
        inv_rho[n..].fill(0.0);
        let nblocks = n.div_ceil(BLOCK);
        self.blocks.resize_with(nblocks, Block::default);
        for (b, block) in self.blocks.iter_mut().enumerate() {
            block.first = b * BLOCK;
        }
        density.resize(n, 0.0);
        alpha.resize(n, 0.0);
        self.sums.resize(n, Sums::default());
        let h2 = Pack::splat(k.support() * k.support());
        let r2_min = Pack::splat(1e-12 * k.support() * k.support());
        // Morris et al. (1997)'s η² = 0.01ℓ², ℓ = h/2, as in the WCSPH force pass.
        let eta2 = Pack::splat(0.0025 * k.support() * k.support());
        let w0 = k.w(0.0);
        let lanes_index = Pack::from(std::array::from_fn::<f32, { LANES }, _>(|l| l as f32));
        // One mass for all (blocks of one spacing): the build gathers none.
        let first_mass = fl.m.first().copied().unwrap_or(0.0);
        let uniform = fl.m[..n]
            .par_iter()
            .with_min_len(4096)
            .all(|&m| m == first_mass);
        // W, mⱼ∇W (x, y) and the viscous factor of neighbours at offsets
        // (dx, dy) with masses m (zero in lanes that are not neighbours).
        let values = |dx: Pack, dy: Pack, m: Pack| {
            let r2 = dx * dx + dy * dy;
            // r ≈ 0 (coincident particles) has no direction: W counts, ∇W does not.
            let far = r2_min.simd_lt(r2);
            let inv_r = rsqrt(r2.fast_max(r2_min));
            let r = r2 * inv_r;
            let w = m * k.w_pack(r);
            let g = far.select(m * k.dw_pack(r) * inv_r, Pack::ZERO);
            let f = g * r2 * recip(r2 + eta2);
            (w, g * dx, g * dy, f)
        };
        // The values of a chunk of wall particles and the mask of those
        // within h; None when the chunk holds none, which skips the kernel.
        let wall_chunk = |xi: Vec2, base: usize, valid: Pack| {
            let o = &bnd.lanes;
            let dx = Pack::splat(xi.x) - lane(&o.x, base);
            let dy = Pack::splat(xi.y) - lane(&o.y, base);
            let ok = valid & (dx * dx + dy * dy).simd_lt(h2);
            if ok.to_bitmask() == 0 {
                return None;
            }
            Some((ok, values(dx, dy, ok.select(lane(&o.m, base), Pack::ZERO))))
        };
        self.blocks
            .par_iter_mut()
            .zip(density.par_chunks_mut(BLOCK))
            .zip(alpha.par_chunks_mut(BLOCK))
            .zip(self.sums.par_chunks_mut(BLOCK))
            .zip(inv_rho[..n].par_chunks_mut(BLOCK))
            .for_each(|((((block, density), alpha), sums), inv_rho)| {
                // The lists only grow (to the largest this block has held):
                // `start` says how much of them is this build's.
                block.start.clear();
                block.start.push(0);
                let mut start = 0;
                let (mut fluid_hits, mut wall_hits) = (0u64, 0u64);
                let out = density.iter_mut().zip(alpha.iter_mut()).zip(inv_rho);
                for (k, (((rho, a), ir), ws)) in out.zip(sums.iter_mut()).enumerate() {
                    let i = block.first + k;
                    let xi = Vec2::new(fl.x[i], fl.y[i]);
                    let ranges = grid.neighbour_ranges(xi);
                    let candidates: usize = ranges.iter().map(|r| r.len()).sum();
                    block.reserve(start + candidates + LANES);
                    let st = &mut block.scratch;
                    st.reserve(candidates);
                    // Local slices: written through the vectors, every store
                    // reloaded their pointers and lengths.
                    let end = start + candidates + LANES;
                    let (oj, ow, of, og) = (
                        &mut block.j[start..end],
                        &mut block.w[start..end],
                        &mut block.f[start..end],
                        &mut block.g[2 * start..2 * end],
                    );
                    // Stage 1: the candidates closer than h (i itself left out),
                    // compacted into the list's indices.
                    let mut at = 0;
                    for r in ranges {
                        for_each_chunk(r, |base, valid| {
                            let dx = Pack::splat(xi.x) - lane(&fl.x, base);
                            let dy = Pack::splat(xi.y) - lane(&fl.y, base);
                            let skip = Pack::splat(lane_in_chunk(i, base));
                            let near =
                                valid & (dx * dx + dy * dy).simd_lt(h2) & lanes_index.simd_ne(skip);
                            let bits = near.to_bitmask() as usize & 0xff;
                            // The lanes set, from a table: no branch on the
                            // (random) pattern of neighbours.
                            let (lanes, count) = COMPACT[bits];
                            let out = &mut oj[at..at + LANES];
                            for (o, l) in out.iter_mut().zip(lanes) {
                                *o = base as u32 + l;
                            }
                            at += count as usize;
                        });
                    }
                    // The padding pairs' j: i itself (always in a sweep's view).
                    oj[at..at + PAIR_PAD].copy_from_slice(&[i as u32; PAIR_PAD]);
                    // The offsets and masses of the neighbours, gathered into
                    // the scratch (the masses only when they differ); the
                    // last pack's padding lanes get no mass, so no value.
                    let (gdx, gdy, gm) = (
                        &mut st.dx[..at + LANES],
                        &mut st.dy[..at + LANES],
                        &mut st.m[..at + LANES],
                    );
                    let masses = (!uniform).then_some(&mut *gm);
                    gather_offsets(xi, fl, &oj[..at], [&mut *gdx, &mut *gdy], masses);
                    if uniform {
                        // A fill, in vector stores: no loads by index.
                        gm[..at].fill(first_mass);
                    }
                    // A whole pack of zeros: two vector stores, where a fill
                    // of the padding alone called memset.
                    for g in [&mut *gdx, &mut *gdy, &mut *gm] {
                        g[at..].copy_from_slice(&[0.0; LANES]);
                    }
                    // Stage 2: the kernel on the compacted lanes, eight at a
                    // time, its values stored into the lists as vectors (the
                    // padding lanes past the particle's pairs are overwritten
                    // by the next particle's; appending each pack's real
                    // lanes instead made the build 10% slower). It ran on
                    // every candidate lane of the cell rows (a third of them
                    // neighbours), its values stored lane by lane: 2.5% more
                    // instructions per DFSPH step (8 417 against 8 210 per
                    // particle-step, docs/sph-perf-notes.md).
                    let (mut sx, mut sy, mut sq, mut sw) =
                        (Pack::ZERO, Pack::ZERO, Pack::ZERO, Pack::ZERO);
                    for base in (0..at).step_by(LANES) {
                        let (w, gx, gy, f) =
                            values(lane(gdx, base), lane(gdy, base), lane(gm, base));
                        // Padding lanes are zero: they add nothing.
                        sw += w;
                        sx += gx;
                        sy += gy;
                        sq += gx * gx + gy * gy;
                        ow[base..base + LANES].copy_from_slice(&w.to_array());
                        of[base..base + LANES].copy_from_slice(&f.to_array());
                        // x and y interleaved, four lanes at a time.
                        let (gx, gy) = (gx.to_array(), gy.to_array());
                        let g2 = &mut og[2 * base..2 * (base + LANES)];
                        for (g2, (gx, gy)) in g2
                            .chunks_exact_mut(8)
                            .zip(gx.chunks_exact(4).zip(gy.chunks_exact(4)))
                        {
                            let quad = |v: &[f32]| Quad::from([v[0], v[1], v[2], v[3]]);
                            let (x, y) = (quad(gx), quad(gy));
                            g2[..4].copy_from_slice(&x.unpack_lo(y).to_array());
                            g2[4..].copy_from_slice(&x.unpack_hi(y).to_array());
                        }
                    }
                    // The lanes past `at` hold zeros (no mass).
                    fluid_hits += at as u64;
                    start += at.next_multiple_of(PAIR_PAD);
                    let (sx, sy, sq, sw) = (total(sx), total(sy), total(sq), total(sw));
                    block.start.push(start as u32);
                    // `if let`, not `flatten`: the flattened iterator moved the
                    // five ranges through the stack for every particle.
                    let (wall_grad, into_walls, wall_w, wall_f) = if let Some(ranges) =
                        bnd.ranges_near(xi)
                    {
                        let (mut bx, mut by, mut bw, mut bf) =
                            (Pack::ZERO, Pack::ZERO, Pack::ZERO, Pack::ZERO);
                        for r in ranges {
                            for_each_chunk(r, |base, valid| {
                                let Some((ok, (w, gx, gy, f))) = wall_chunk(xi, base, valid) else {
                                    return;
                                };
                                bx += gx;
                                by += gy;
                                bw += w;
                                bf += f;
                                wall_hits += ok.to_bitmask().count_ones() as u64;
                            });
                        }
                        let g = Vec2::new(total(bx), total(by));
                        (g, g.normalize_or_zero(), total(bw), total(bf))
                    } else {
                        // No wall within reach: no sums, and no square root and
                        // division for a direction (on the 10k dam break, 85 of
                        // 5 048 instructions per particle-step).
                        (Vec2::ZERO, Vec2::ZERO, 0.0, 0.0)
                    };
                    *ws = Sums {
                        grad_total: wall_grad + Vec2::new(sx, sy),
                        into_walls,
                        w: wall_w,
                        f: wall_f,
                    };
                    let density = fl.m[i] * w0 + sw + ws.w;
                    let denom = ws.grad_total.length_squared() + sq;
                    // A lone particle has no gradient: nothing to correct.
                    *a = if denom > 1e-12 * density * density {
                        density / denom
                    } else {
                        0.0
                    };
                    *rho = density;
                    *ir = 1.0 / density;
                }
                block.fluid_pairs = fluid_hits;
                block.wall_pairs = wall_hits;
            });
        self.fluid_pairs = self.blocks.iter().map(|b| b.fluid_pairs).sum();
        self.wall_pairs = self.blocks.iter().map(|b| b.wall_pairs).sum();
        self.uniform_mass = uniform;
        self.built = true;
        lanes.inv_rho = inv_rho;
    }

    /// `out[i] = f(i, pairs of i, sums of i)` for every particle, in parallel.
    pub fn map<T: Send>(&self, out: &mut [T], f: impl Fn(usize, Pairs<'_>, &Sums) -> T + Sync) {
        out.par_chunks_mut(BLOCK)
            .zip(self.blocks.par_iter())
            .for_each(|(out, block)| {
                for (k, o) in out.iter_mut().enumerate() {
                    let i = block.first + k;
                    *o = f(i, block.pairs(k), &self.sums[i]);
                }
            });
    }

    /// Like [`PairLists::map`], with the sum and the maximum of the second
    /// results (summed in block order, so the total does not depend on the
    /// thread count).
    pub fn map_sum<T: Send>(
        &mut self,
        out: &mut [T],
        f: impl Fn(usize, Pairs<'_>, &Sums) -> (T, f64) + Sync,
    ) -> (f64, f64) {
        let sums = &self.sums;
        self.partial.resize(self.blocks.len(), (0.0, 0.0));
        out.par_chunks_mut(BLOCK)
            .zip(self.blocks.par_iter())
            .zip(self.partial.par_iter_mut())
            .for_each(|((out, block), partial)| {
                let (mut s, mut m) = (0.0, 0.0f64);
                for (k, o) in out.iter_mut().enumerate() {
                    let i = block.first + k;
                    let (v, e) = f(i, block.pairs(k), &sums[i]);
                    *o = v;
                    s += e;
                    m = m.max(e);
                }
                *partial = (s, m);
            });
        self.partial
            .iter()
            .fold((0.0, 0.0), |(s, m), &(ps, pm)| (s + ps, m.max(pm)))
    }
}

impl PairLists {
    /// Visits every particle once, band by band, each band's particles in
    /// sorted order, with read and write access to the velocities of its whole
    /// neighbourhood: `visit(i, pairs, sums, view, off, now)` (velocity of j at
    /// `view[j - off]`, `now[k]` the value of `out[k][i]` so far) returns
    /// particle i's results, added into `out[k][i]`,
    /// and its error, summed and maximised as in [`PairLists::map_sum`]. A visit
    /// sees the velocities that the visits before it left: a Gauss–Seidel
    /// sweep. Even bands run in parallel, then odd ones, whose neighbourhoods
    /// are disjoint ([`Band::around`]); the order of the visits, hence the
    /// result, does not depend on the thread count.
    pub fn sweep_in_place<const N: usize>(
        &mut self,
        bands: &[Band],
        v: &mut [Vec2],
        out: [&mut [f32]; N],
        visit: impl Fn(usize, Pairs<'_>, &Sums, &mut [Vec2], usize, [f32; N]) -> ([f32; N], f64) + Sync,
    ) -> (f64, f64) {
        let (blocks, sums) = (&self.blocks, &self.sums);
        // Each band's views of the outputs (over the particles it owns) and
        // its partial sums.
        let mut outs = out.map(|o| {
            let mut rest = &mut o[..];
            bands
                .iter()
                .map(|b| {
                    let (view, tail) = std::mem::take(&mut rest).split_at_mut(b.own.len());
                    rest = tail;
                    view
                })
                .collect::<Vec<_>>()
                .into_iter()
        });
        let mut states: Vec<_> = bands
            .iter()
            .map(|_| {
                let o = outs
                    .each_mut()
                    .map(|it| it.next().expect("one output view per band"));
                (o, (0.0, 0.0f64))
            })
            .collect();
        for_each_band_over(
            bands,
            |b| b.around.clone(),
            [v],
            &mut states,
            |_, band, [view], (out, (s, m))| {
                let off = band.around.start;
                for (k, i) in band.own.clone().enumerate() {
                    let p = blocks[i / BLOCK].pairs(i % BLOCK);
                    let now = std::array::from_fn(|o| out[o][k]);
                    let (r, e) = visit(i, p, &sums[i], view, off, now);
                    for (o, r) in out.iter_mut().zip(r) {
                        o[k] += r;
                    }
                    *s += e;
                    *m = m.max(e);
                }
            },
        );
        states
            .iter()
            .fold((0.0, 0.0), |(s, m), (_, (ps, pm))| (s + ps, m.max(*pm)))
    }
}

/// The sweeps' vector type: the gradients of two pairs, [x₀, y₀, x₁, y₁].
type Quad = wide::f32x4;

/// The sums of a sweep over the pairs `p` of `term(j, lanes)`: four pairs per
/// step, their gradients as two [`Quad`]s and `term` giving, for each pair, the
/// two lanes to multiply with its gradient's x and y. Two 4-lane accumulators
/// make four partial sums per component (pairs k mod 4), added in a fixed order
/// at the end: deterministic. Against one scalar multiply-add per pair and
/// component, the density solve went from 3.95 to 3.8 ms per step (10k dam break).
#[inline(always)]
fn gather_quads(p: &Pairs<'_>, term: impl Fn(usize) -> [f32; 2]) -> (Quad, Quad) {
    let (j4, g8) = quads(p);
    let (mut lo, mut hi) = (Quad::ZERO, Quad::ZERO);
    // Two pairs' terms as one vector through their 64-bit halves: built
    // from four f32 lanes, LLVM sometimes inserted them one by one (2.6 times
    // the instructions of these two lines, from an unrelated change elsewhere
    // in the solve).
    let quad = |x: [f32; 2], y: [f32; 2]| -> Quad {
        let half = |h: [f32; 2]| wide::bytemuck::cast::<[f32; 2], u64>(h);
        wide::bytemuck::cast([half(x), half(y)])
    };
    for (j, g) in j4.iter().zip(g8) {
        let [a, b, c, d] = j.map(|j| term(j as usize));
        lo += Quad::from([g[0], g[1], g[2], g[3]]) * quad(a, b);
        hi += Quad::from([g[4], g[5], g[6], g[7]]) * quad(c, d);
    }
    (lo, hi)
}

/// The pairs' indices and gradients, four pairs at a time: the lists are
/// [`PAIR_PAD`]-padded, so nothing is left over.
#[inline(always)]
fn quads<'a>(p: &Pairs<'a>) -> (&'a [[u32; PAIR_PAD]], &'a [[f32; 2 * PAIR_PAD]]) {
    let (j4, jr) = p.j.as_chunks();
    let (g8, gr) = p.g.as_chunks();
    debug_assert!(jr.is_empty() && gr.is_empty(), "pairs padded to four");
    (j4, g8)
}

/// Σₖ mⱼ∇Wᵢⱼ·a[jₖ] over the pairs `p`, a[j] at `a[j − off]`.
#[inline(always)]
pub(super) fn gather_dot(p: &Pairs<'_>, a: &[Vec2], off: usize) -> f32 {
    let (lo, hi) = gather_quads(p, |j| a[j - off].to_array());
    dot_total(lo, hi)
}

/// The total of [`gather_quads`]' partial sums of a dot product, in a fixed order.
#[inline(always)]
fn dot_total(lo: Quad, hi: Quad) -> f32 {
    let (l, h) = (lo.to_array(), hi.to_array());
    ((l[0] + l[2]) + (h[0] + h[2])) + ((l[1] + l[3]) + (h[1] + h[3]))
}

/// v[jₖ − off] += c(jₖ)·mⱼ∇Wᵢⱼ for the pairs `p`, four pairs a loop (a padding
/// pair adds zero to particle i).
#[inline(always)]
pub(super) fn scatter(p: &Pairs<'_>, v: &mut [Vec2], off: usize, c: impl Fn(usize) -> f32) {
    let (j4, g8) = quads(p);
    for (j, g) in j4.iter().zip(g8) {
        for (l, &j) in j.iter().enumerate() {
            let j = j as usize;
            v[j - off] += Vec2::new(g[2 * l], g[2 * l + 1]) * c(j);
        }
    }
}

/// Σₖ mⱼ∇Wᵢⱼ·s[jₖ] over the pairs `p`, a vector.
#[inline(always)]
pub(super) fn gather_scale(p: &Pairs<'_>, s: &[f32]) -> Vec2 {
    let (lo, hi) = gather_quads(p, |j| [s[j], s[j]]);
    vector_total(lo, hi)
}

/// The x and y totals of [`gather_quads`]' partial sums, in a fixed order.
#[inline(always)]
fn vector_total(lo: Quad, hi: Quad) -> Vec2 {
    let (l, h) = (lo.to_array(), hi.to_array());
    Vec2::new((l[0] + l[2]) + (h[0] + h[2]), (l[1] + l[3]) + (h[1] + h[3]))
}

/// Σⱼ fₖ(1/ρᵢ + 1/ρⱼ)(vᵢ − vⱼ) and Σⱼ wₖ(1/ρᵢ + 1/ρⱼ)(vᵢ − vⱼ) over the pairs
/// `p` of particle i (velocity `vi`, 1/ρᵢ `iri`): the viscous and XSPH sums of
/// the DFSPH step's non-pressure pass, four pairs per step as in
/// [`gather_quads`] (two pairs' x and y per [`Quad`], each pair's f, w and
/// 1/ρⱼ duplicated across its two lanes), partial sums added in a fixed order.
/// With `WARM`, also [`gather_scale`]`(p, s)` in the same loop over the pairs,
/// bit for bit (the same partial sums in the same order); without, `s` is not
/// read and the third sum is zero. With `DOT`, also [`gather_dot`]`(p, v, 0)`,
/// bit for bit, from the same loads of vⱼ (zero without).
#[inline(always)]
pub(super) fn viscous_sums<const WARM: bool, const DOT: bool>(
    p: &Pairs<'_>,
    vi: Vec2,
    iri: f32,
    v: &[Vec2],
    inv_rho: &[f32],
    s: &[f32],
) -> (Vec2, Vec2, Vec2, f32) {
    let (j4, g8) = quads(p);
    let (f4, fr) = p.f.as_chunks::<PAIR_PAD>();
    let (w4, wr) = p.w.as_chunks::<PAIR_PAD>();
    debug_assert!(fr.is_empty() && wr.is_empty(), "pairs padded to four");
    // One length for the three fields: one bounds check per neighbour
    // instead of three.
    let n = v.len();
    let inv_rho = &inv_rho[..n];
    let s = if WARM { &s[..n] } else { s };
    let vi2 = Quad::from([vi.x, vi.y, vi.x, vi.y]);
    let iri4 = Quad::splat(iri);
    let [mut visc, mut smooth, mut lo_s, mut hi_s] = [Quad::ZERO; 4];
    let (mut lo_d, mut hi_d) = (Quad::ZERO, Quad::ZERO);
    for (((j, f), w), g) in j4.iter().zip(f4).zip(w4).zip(g8) {
        let [a, b, c, d] = j.map(|j| j as usize);
        let ir = iri4 + Quad::from([inv_rho[a], inv_rho[b], inv_rho[c], inv_rho[d]]);
        let (f, w) = (Quad::from(*f), Quad::from(*w));
        let (cf, cw) = (f * ir, w * ir);
        let (vab, vcd) = (
            Quad::from([v[a].x, v[a].y, v[b].x, v[b].y]),
            Quad::from([v[c].x, v[c].y, v[d].x, v[d].y]),
        );
        let (lo, hi) = (vi2 - vab, vi2 - vcd);
        visc += lo * cf.unpack_lo(cf) + hi * cf.unpack_hi(cf);
        smooth += lo * cw.unpack_lo(cw) + hi * cw.unpack_hi(cw);
        let (g_lo, g_hi) = (
            Quad::from([g[0], g[1], g[2], g[3]]),
            Quad::from([g[4], g[5], g[6], g[7]]),
        );
        if WARM {
            lo_s += g_lo * Quad::from([s[a], s[a], s[b], s[b]]);
            hi_s += g_hi * Quad::from([s[c], s[c], s[d], s[d]]);
        }
        if DOT {
            lo_d += g_lo * vab;
            hi_d += g_hi * vcd;
        }
    }
    let pair = |q: Quad| {
        let a = q.to_array();
        Vec2::new(a[0] + a[2], a[1] + a[3])
    };
    (
        pair(visc),
        pair(smooth),
        vector_total(lo_s, hi_s),
        dot_total(lo_d, hi_d),
    )
}

/// The offsets xᵢ − xⱼ (x and y) of the neighbours `js` of a particle at
/// `xi`, and their masses when asked, into the first `js.len()` values of
/// `out` and `masses`. A function of its own: inlined into the list build, the
/// loop reloaded its pointers and xᵢ from the stack on every neighbour (11
/// instructions a pair).
#[inline(never)]
fn gather_offsets(
    xi: Vec2,
    fl: &Lanes,
    js: &[u32],
    out: [&mut [f32]; 2],
    masses: Option<&mut [f32]>,
) {
    let [dx, dy] = out;
    let n = js.len();
    let (dx, dy) = (&mut dx[..n], &mut dy[..n]);
    // One length for the fields: one bounds check.
    let len = fl.m.len();
    let (fx, fy, fm) = (&fl.x[..len], &fl.y[..len], &fl.m[..len]);
    for k in 0..n {
        let j = js[k] as usize;
        (dx[k], dy[k]) = (xi.x - fx[j], xi.y - fy[j]);
    }
    if let Some(m) = masses {
        for (m, &j) in m[..n].iter_mut().zip(js) {
            *m = fm[j as usize];
        }
    }
}

/// The lane (as f32) of particle `i` in the chunk of eight starting at `base`,
/// or −1 (no lane) when it is not there. Relative, so exact at any index: the
/// absolute index as f32, compared before, is inexact above 2²⁴ (16.7 M
/// particles), where a particle could miss itself or drop a neighbour.
#[inline(always)]
fn lane_in_chunk(i: usize, base: usize) -> f32 {
    // A particle before `base` wraps to a huge offset.
    let l = i.wrapping_sub(base);
    if l < LANES { l as f32 } else { -1.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Above 2²⁴ neighbouring indices share an f32: the lane must come from
    /// the offset, not from the index.
    #[test]
    fn own_lane_is_exact_beyond_f32_integers() {
        let base = 1 << 24;
        assert_eq!((base as f32) + 1.0, (base + 1) as f32, "the f32 collision");
        for l in 0..LANES {
            assert_eq!(lane_in_chunk(base + l, base), l as f32);
        }
        assert_eq!(lane_in_chunk(base + LANES, base), -1.0);
        assert_eq!(lane_in_chunk(base - 1, base), -1.0);
    }

    /// Every list length, padded as the build pads it (zero-valued pairs up to
    /// a multiple of four), against f64 sums over the real pairs.
    #[test]
    fn sweeps_sum_every_pair_once() {
        let n = 40;
        let a: Vec<Vec2> = (0..n)
            .map(|k| Vec2::new((k as f32 * 0.37).sin(), (k as f32 * 0.11).cos()))
            .collect();
        let s: Vec<f32> = (0..n).map(|k| 1.0 + (k as f32 * 0.7).sin()).collect();
        for len in 0..=13usize {
            let j: Vec<u32> = (0..len).map(|k| ((k * 7 + 3) % n) as u32).collect();
            let g: Vec<f32> = (0..2 * len)
                .map(|k| 0.5 - (k as f32 * 0.29).cos())
                .collect();
            let w: Vec<f32> = (0..len).map(|k| 0.2 + (k as f32 * 0.53).sin()).collect();
            let f: Vec<f32> = (0..len).map(|k| 1.3 - (k as f32 * 0.17).cos()).collect();
            // The padding points at a neighbour that is there: its values, not
            // its j, must make it add nothing.
            let padded = len.next_multiple_of(PAIR_PAD);
            let pad = |v: &Vec<f32>, per: usize| {
                let mut v = v.clone();
                v.resize(per * padded, 0.0);
                v
            };
            let (g, w, f) = (pad(&g, 2), pad(&w, 1), pad(&f, 1));
            let mut j = j;
            j.resize(padded, 5);
            let p = Pairs {
                j: &j,
                g: &g,
                w: &w,
                f: &f,
            };
            let (mut dot, mut sx, mut sy) = (0.0f64, 0.0f64, 0.0f64);
            for k in 0..len {
                let (jk, gx, gy) = (j[k] as usize, g[2 * k] as f64, g[2 * k + 1] as f64);
                dot += gx * a[jk].x as f64 + gy * a[jk].y as f64;
                sx += gx * s[jk] as f64;
                sy += gy * s[jk] as f64;
            }
            let tol = 1e-5 * (1.0 + len as f64);
            assert!(
                (gather_dot(&p, &a, 0) as f64 - dot).abs() < tol,
                "dot, {len} pairs"
            );
            let v = gather_scale(&p, &s);
            assert!((v.x as f64 - sx).abs() < tol, "scale x, {len} pairs");
            assert!((v.y as f64 - sy).abs() < tol, "scale y, {len} pairs");
            // The viscous sums, with s as 1/ρ and a[0] as particle i's velocity.
            let (vi, iri) = (a[0], s[0]);
            let (visc, smooth, scaled, dot) = viscous_sums::<true, true>(&p, vi, iri, &a, &s, &s);
            assert_eq!(scaled, gather_scale(&p, &s), "the fused sum, {len} pairs");
            assert_eq!(dot, gather_dot(&p, &a, 0), "the fused dot, {len} pairs");
            let alone = viscous_sums::<false, false>(&p, vi, iri, &a, &s, &[]);
            assert_eq!((alone.0, alone.1), (visc, smooth), "{len} pairs");
            let (mut want_v, mut want_s) = ([0.0f64; 2], [0.0f64; 2]);
            for k in 0..len {
                let jk = j[k] as usize;
                let irs = (iri + s[jk]) as f64;
                let dv = [(vi.x - a[jk].x) as f64, (vi.y - a[jk].y) as f64];
                for d in 0..2 {
                    want_v[d] += f[k] as f64 * irs * dv[d];
                    want_s[d] += w[k] as f64 * irs * dv[d];
                }
            }
            for (got, want, what) in [(visc, want_v, "viscous"), (smooth, want_s, "XSPH")] {
                assert!(
                    (got.x as f64 - want[0]).abs() < tol,
                    "{what} x, {len} pairs"
                );
                assert!(
                    (got.y as f64 - want[1]).abs() < tol,
                    "{what} y, {len} pairs"
                );
            }
        }
    }
}

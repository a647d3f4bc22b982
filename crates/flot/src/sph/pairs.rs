//! Neighbour lists with the kernel values of each pair, built once per step for
//! the solver that sweeps the same neighbourhood many times: DFSPH's pressure
//! iterations. The geometry (r, W, ∇W) is evaluated once per step instead of
//! once per sweep, and a sweep streams through compact arrays: no padding lanes,
//! no kernel evaluation, no wall-particle loop (the static walls reduce to three
//! sums per particle).
//!
//! The lists are *full* (both i→j and j→i are stored): a sweep only gathers,
//! each particle writes its own result, so sweeps run in parallel over blocks
//! of particles with no write conflicts, and every sum is taken in list order,
//! whatever the thread count (deterministic).

use super::Boundary;
use crate::kernels::Kernel;
use crate::lanes::{LANES, Lanes, Pack, for_each_chunk, lane, recip, rsqrt, total};
use crate::neighbours::CellGrid;
use glam::Vec2;
use rayon::prelude::*;

/// Particles per block: the unit of parallel work (the results do not depend on it).
const BLOCK: usize = 256;

/// The neighbours of one particle and their pair values, index-aligned.
#[derive(Debug, Clone, Copy)]
pub(super) struct Pairs<'a> {
    /// Sorted index j of each neighbour.
    pub j: &'a [u32],
    /// mⱼ∇ᵢWᵢⱼ (kg/m³ per m), x and y side by side: a sweep loads both at once.
    pub g: &'a [Vec2],
    /// mⱼWᵢⱼ (kg/m³).
    pub w: &'a [f32],
    /// mⱼ (xᵢⱼ·∇ᵢWᵢⱼ)/(rᵢⱼ² + η²), Morris et al. (1997, eq. 8)'s viscous factor.
    pub f: &'a [f32],
}

/// The lists of the particles `first..first + len`.
#[derive(Debug, Clone, Default)]
struct Block {
    first: usize,
    /// Fluid–wall pairs of the block's particles.
    wall_pairs: u64,
    /// `start[k]..start[k + 1]` index the pairs of particle `first + k`.
    start: Vec<u32>,
    j: Vec<u32>,
    g: Vec<Vec2>,
    w: Vec<f32>,
    f: Vec<f32>,
}

/// Lanes of real pairs, compacted on a small stack buffer (one write per set
/// bit of the chunk's mask: 8% faster than writing all eight lanes branch-free
/// and advancing by each lane's bit, with ~3 pairs per chunk) and copied to the
/// block's lists in runs, with no capacity check per pair.
struct Staging {
    len: usize,
    j: [u32; STAGING],
    v: [[f32; STAGING]; 4],
}

/// Capacity of [`Staging`]; flushed when a chunk might not fit.
const STAGING: usize = 64;

impl Default for Staging {
    fn default() -> Self {
        Staging {
            len: 0,
            j: [0; STAGING],
            v: [[0.0; STAGING]; 4],
        }
    }
}

impl Staging {
    /// Stages the lanes of `bits` of a chunk at `base`: values mⱼ∇W (x, y), mⱼW
    /// and the viscous factor.
    #[inline(always)]
    fn push(&mut self, block: &mut Block, base: usize, bits: u32, values: [Pack; 4]) {
        if self.len + LANES > STAGING {
            self.flush(block);
        }
        let values = values.map(|p| p.to_array());
        let mut bits = bits;
        while bits != 0 {
            let l = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            let at = self.len;
            self.j[at] = (base + l) as u32;
            for (dst, src) in self.v.iter_mut().zip(&values) {
                dst[at] = src[l];
            }
            self.len += 1;
        }
    }

    /// Appends the staged pairs to `block`.
    #[inline(always)]
    fn flush(&mut self, block: &mut Block) {
        let n = self.len;
        block.j.extend_from_slice(&self.j[..n]);
        block.g.extend(
            self.v[0][..n]
                .iter()
                .zip(&self.v[1][..n])
                .map(|(&x, &y)| Vec2::new(x, y)),
        );
        block.w.extend_from_slice(&self.v[2][..n]);
        block.f.extend_from_slice(&self.v[3][..n]);
        self.len = 0;
    }
}

impl Block {
    #[inline(always)]
    fn pairs(&self, k: usize) -> Pairs<'_> {
        let r = self.start[k] as usize..self.start[k + 1] as usize;
        Pairs {
            j: &self.j[r.clone()],
            g: &self.g[r.clone()],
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
    /// Σ_b m_bW_ib.
    pub w: f32,
    /// Σ_b m_b (x_ib·∇ᵢW_ib)/(r² + η²).
    pub f: f32,
}

/// Neighbour lists of all particles, in blocks; see the module documentation.
#[derive(Debug, Clone, Default)]
pub(super) struct PairLists {
    blocks: Vec<Block>,
    /// Per-particle sums of each particle.
    pub sums: Vec<Sums>,
    /// Directed fluid pairs (i ≠ j) in the lists.
    pub fluid_pairs: u64,
    /// Fluid–wall pairs.
    pub wall_pairs: u64,
    /// Per-block partial sums of a sweep (reused: no allocation per sweep).
    partial: Vec<f64>,
}

impl PairLists {
    /// Rebuilds the lists of the sorted particles in `fl` (positions and masses)
    /// through `grid`, and the per-particle sums (walls through `bnd`), for kernel
    /// `k`. Also writes, per particle, the summation density ρᵢ = mᵢW(0) + Σⱼ mⱼWᵢⱼ + Σ_b m_bW_ib (Akinci et al. 2012,
    /// eq. 5) and the DFSPH factor αᵢ = ρᵢ / (|Σⱼ mⱼ∇Wᵢⱼ + Σ_b m_b∇W_ib|² +
    /// Σⱼ |mⱼ∇Wᵢⱼ|²) (Bender & Koschier 2017, eq. 11; 0 with no gradient).
    pub fn build<K: Kernel>(
        &mut self,
        k: &K,
        grid: &CellGrid,
        bnd: &Boundary,
        fl: &Lanes,
        density: &mut Vec<f32>,
        alpha: &mut Vec<f32>,
    ) {
        let n = fl.x.len() - LANES;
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
        // W, mⱼ∇W (x, y) and the viscous factor of a chunk of neighbours in `o`,
        // and the mask of real neighbours other than particle `skip`; None when
        // the chunk holds none (common in the outer rows of the stencil), which
        // skips the kernel.
        let chunk = |xi: Vec2, o: &Lanes, base: usize, valid: Pack, skip: f32| {
            let dx = Pack::splat(xi.x) - lane(&o.x, base);
            let dy = Pack::splat(xi.y) - lane(&o.y, base);
            let r2 = dx * dx + dy * dy;
            let index = Pack::splat(base as f32) + lanes_index;
            let ok = valid & r2.simd_lt(h2) & index.simd_ne(Pack::splat(skip));
            if ok.to_bitmask() == 0 {
                return None;
            }
            // r ≈ 0 (coincident particles) has no direction: W counts, ∇W does not.
            let far = r2_min.simd_lt(r2);
            let inv_r = rsqrt(r2.fast_max(r2_min));
            let r = r2 * inv_r;
            let m = ok.select(lane(&o.m, base), Pack::ZERO);
            let w = m * k.w_pack(r);
            let g = far.select(m * k.dw_pack(r) * inv_r, Pack::ZERO);
            let f = g * r2 * recip(r2 + eta2);
            Some((ok, w, g * dx, g * dy, f))
        };
        self.blocks
            .par_iter_mut()
            .zip(density.par_chunks_mut(BLOCK))
            .zip(alpha.par_chunks_mut(BLOCK))
            .zip(self.sums.par_chunks_mut(BLOCK))
            .for_each(|(((block, density), alpha), sums)| {
                block.start.clear();
                block.j.clear();
                block.g.clear();
                block.w.clear();
                block.f.clear();
                block.start.push(0);
                let mut wall_hits = 0u64;
                let mut staging = Staging::default();
                let out = density.iter_mut().zip(alpha.iter_mut());
                for (k, ((rho, a), ws)) in out.zip(sums.iter_mut()).enumerate() {
                    let i = block.first + k;
                    let xi = Vec2::new(fl.x[i], fl.y[i]);
                    let (mut sx, mut sy, mut sq, mut sw) =
                        (Pack::ZERO, Pack::ZERO, Pack::ZERO, Pack::ZERO);
                    for r in grid.neighbour_ranges(xi) {
                        for_each_chunk(r, |base, valid| {
                            let Some((ok, w, gx, gy, f)) = chunk(xi, fl, base, valid, i as f32)
                            else {
                                return;
                            };
                            // Masked lanes are zero: they add nothing.
                            sw += w;
                            sx += gx;
                            sy += gy;
                            sq += gx * gx + gy * gy;
                            staging.push(block, base, ok.to_bitmask(), [gx, gy, w, f]);
                        });
                    }
                    staging.flush(block);
                    let (sx, sy, sq, sw) = (total(sx), total(sy), total(sq), total(sw));
                    block.start.push(block.j.len() as u32);
                    let (mut bx, mut by, mut bw, mut bf) =
                        (Pack::ZERO, Pack::ZERO, Pack::ZERO, Pack::ZERO);
                    // `if let`, not `flatten`: the flattened iterator moved the
                    // five ranges through the stack for every particle.
                    if let Some(ranges) = bnd.ranges_near(xi) {
                        for r in ranges {
                            for_each_chunk(r, |base, valid| {
                                let Some((ok, w, gx, gy, f)) =
                                    chunk(xi, &bnd.lanes, base, valid, -1.0)
                                else {
                                    return;
                                };
                                bx += gx;
                                by += gy;
                                bw += w;
                                bf += f;
                                wall_hits += ok.to_bitmask().count_ones() as u64;
                            });
                        }
                    }
                    *ws = Sums {
                        grad_total: Vec2::new(total(bx) + sx, total(by) + sy),
                        w: total(bw),
                        f: total(bf),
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
                }
                block.wall_pairs = wall_hits;
            });
        self.fluid_pairs = self.blocks.iter().map(|b| b.j.len() as u64).sum();
        self.wall_pairs = self.blocks.iter().map(|b| b.wall_pairs).sum();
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

    /// Like [`PairLists::map`], with a reduction of the second results (summed
    /// in block order, so the total does not depend on the thread count).
    pub fn map_sum<T: Send>(
        &mut self,
        out: &mut [T],
        f: impl Fn(usize, Pairs<'_>, &Sums) -> (T, f64) + Sync,
    ) -> f64 {
        let sums = &self.sums;
        self.partial.resize(self.blocks.len(), 0.0);
        out.par_chunks_mut(BLOCK)
            .zip(self.blocks.par_iter())
            .zip(self.partial.par_iter_mut())
            .for_each(|((out, block), sum)| {
                let mut s = 0.0;
                for (k, o) in out.iter_mut().enumerate() {
                    let i = block.first + k;
                    let (v, e) = f(i, block.pairs(k), &sums[i]);
                    *o = v;
                    s += e;
                }
                *sum = s;
            });
        self.partial.iter().sum()
    }
}

/// Σₖ term(jₖ, mⱼ∇Wᵢⱼ) over the pairs `p`, in four interleaved partial sums
/// (the gathers and multiplications of four pairs overlap instead of waiting on
/// one chain of additions), added in a fixed order: deterministic.
#[inline(always)]
fn gather_sum<const N: usize>(p: &Pairs<'_>, term: impl Fn(usize, Vec2) -> [f32; N]) -> [f32; N] {
    let mut acc = [[0.0f32; 4]; N];
    let (j4, g4) = (p.j.chunks_exact(4), p.g.chunks_exact(4));
    let (jr, gr) = (j4.remainder(), g4.remainder());
    let mut add = |j: &[u32], g: &[Vec2], len: usize| {
        for l in 0..len {
            let t = term(j[l] as usize, g[l]);
            for c in 0..N {
                acc[c][l] += t[c];
            }
        }
    };
    for (j, g) in j4.zip(g4) {
        add(j, g, 4);
    }
    add(jr, gr, jr.len());
    acc.map(|a| (a[0] + a[1]) + (a[2] + a[3]))
}

/// Σₖ mⱼ∇Wᵢⱼ·a[jₖ] over the pairs `p`.
#[inline(always)]
pub(super) fn gather_dot(p: &Pairs<'_>, a: &[Vec2]) -> f32 {
    gather_sum(p, |j, g| [g.dot(a[j])])[0]
}

/// Σₖ mⱼ∇Wᵢⱼ·s[jₖ] over the pairs `p`, a vector.
#[inline(always)]
pub(super) fn gather_scale(p: &Pairs<'_>, s: &[f32]) -> Vec2 {
    let [x, y] = gather_sum(p, |j, g| (g * s[j]).to_array());
    Vec2::new(x, y)
}

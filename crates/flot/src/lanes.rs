//! Neighbour loops shaped for SIMD.
//!
//! After the cell sort, the candidates of a particle are a few contiguous index
//! ranges (one per cell row, see [`crate::neighbours`]). Each range is walked in
//! fixed chunks of [`LANES`] candidates over struct-of-arrays fields; every lane
//! computes its pair term unconditionally and a mask (index in range, r < h)
//! selects it into a per-lane accumulator. No data-dependent branch, so the
//! compiler turns a chunk into a few vector instructions; the lanes are summed in
//! a fixed order at the end, so results do not depend on the thread count.
//! These loops serve the one-sided terms (walls, periodic images), DFSPH's list
//! build and WCSPH's list build; WCSPH's fluid pair passes walk its neighbour
//! list instead (`sph::verlet`), on the same [`Lane`] types.

use crate::neighbours::Band;
use glam::Vec2;
use rayon::prelude::*;
use std::ops::Range;

/// The SIMD type of the neighbour loops: eight `f32` (two SSE2/NEON registers,
/// one AVX register). Measured on AMD Zen 1 against four lanes: 6% faster (more
/// independent work per chunk) despite more padding lanes per cell row.
pub type Pack = wide::f32x8;

/// Candidates per chunk, the width of [`Pack`].
pub const LANES: usize = 8;

/// Four lanes, one half of a [`Pack`]: a chunk whose real pairs all sit in its
/// low half (the tail of a cell-row range, most often) is evaluated at this
/// width, for half the arithmetic.
pub type Half = wide::f32x4;

/// The operations the pair terms use, for both widths ([`Pack`], [`Half`]), so
/// that one term is written once and compiled for each.
pub trait Lane:
    Copy
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::Neg<Output = Self>
    + std::ops::BitAnd<Output = Self>
    + std::ops::AddAssign
{
    /// All lanes zero.
    const ZERO: Self;
    /// `x` in every lane.
    fn splat(x: f32) -> Self;
    /// The lanes of a padded field from `base`.
    fn load(field: &[f32], base: usize) -> Self;
    /// Lane-wise `self < other`, as a mask.
    fn lt(self, other: Self) -> Self;
    /// Lanes of `yes` where the mask `self` is set, of `no` elsewhere.
    fn select(self, yes: Self, no: Self) -> Self;
    /// Lane-wise maximum (no NaN handling).
    fn max(self, other: Self) -> Self;
    /// Lane-wise minimum (no NaN handling).
    fn min(self, other: Self) -> Self;
    /// The hardware estimate of 1/x (12 bits).
    fn recip_estimate(self) -> Self;
    /// The hardware estimate of 1/√x (12 bits).
    fn rsqrt_estimate(self) -> Self;
    /// √x, correctly rounded.
    fn sqrt(self) -> Self;
    /// Bit `l` set where lane `l` of the mask is.
    fn bitmask(self) -> u32;
    /// Lanes 0, 1, …: the lane index as f32.
    fn index() -> Self;
    /// Lane `l` from `f(l)`.
    fn from_fn(f: impl FnMut(usize) -> f32) -> Self;
    /// The eight fields of the records `rec[js[l]]`, one record per lane: field
    /// `f` of every lane in element `f`. (Lanes of all fields at once: a
    /// record half per load and a transpose, not a load per field and lane.)
    fn gather_records(rec: &[[f32; 8]], js: &[u32]) -> [Self; 8];
    /// Calls `f(l, x)` for each lane `l` holding `x`.
    fn each(self, f: impl FnMut(usize, f32));
    /// Sum of the lanes in a fixed order (deterministic).
    fn sum(self) -> f32;
}

macro_rules! impl_lane {
    ($t:ty, $n:expr) => {
        impl Lane for $t {
            const ZERO: Self = <$t>::ZERO;
            #[inline(always)]
            fn splat(x: f32) -> Self {
                <$t>::splat(x)
            }
            #[inline(always)]
            fn load(field: &[f32], base: usize) -> Self {
                let chunk: &[f32; $n] = field[base..base + $n]
                    .try_into()
                    .expect("fields are padded by LANES");
                <$t>::from(*chunk)
            }
            #[inline(always)]
            fn lt(self, other: Self) -> Self {
                self.simd_lt(other)
            }
            #[inline(always)]
            fn select(self, yes: Self, no: Self) -> Self {
                wide::Select::select(self, yes, no)
            }
            #[inline(always)]
            fn max(self, other: Self) -> Self {
                self.fast_max(other)
            }
            #[inline(always)]
            fn min(self, other: Self) -> Self {
                self.fast_min(other)
            }
            #[inline(always)]
            fn recip_estimate(self) -> Self {
                self.recip()
            }
            #[inline(always)]
            fn rsqrt_estimate(self) -> Self {
                self.recip_sqrt()
            }
            #[inline(always)]
            fn sqrt(self) -> Self {
                <$t>::sqrt(self)
            }
            #[inline(always)]
            fn bitmask(self) -> u32 {
                self.to_bitmask()
            }
            #[inline(always)]
            fn index() -> Self {
                Self::from_fn(|l| l as f32)
            }
            #[inline(always)]
            fn from_fn(f: impl FnMut(usize) -> f32) -> Self {
                <$t>::from(std::array::from_fn::<f32, $n, _>(f))
            }
            #[inline(always)]
            fn gather_records(rec: &[[f32; 8]], js: &[u32]) -> [Self; 8] {
                <$t as GatherRecords>::gather(rec, js)
            }
            #[inline(always)]
            fn each(self, mut f: impl FnMut(usize, f32)) {
                for (l, x) in self.to_array().into_iter().enumerate() {
                    f(l, x);
                }
            }
            #[inline(always)]
            fn sum(self) -> f32 {
                let mut s = self.to_array();
                let mut w = $n / 2;
                while w > 0 {
                    for l in 0..w {
                        s[l] += s[l + w];
                    }
                    w /= 2;
                }
                s[0]
            }
        }
    };
}
impl_lane!(Pack, 8);
impl_lane!(Half, 4);

impl GatherRecords for Pack {
    #[inline(always)]
    fn gather(rec: &[[f32; 8]], js: &[u32]) -> [Self; 8] {
        std::array::from_fn(|f| Self::from_fn(|l| rec[js[l] as usize][f]))
    }
}

impl GatherRecords for Half {
    /// Two 16-byte loads per record and two 4 × 4 transposes, where a scalar
    /// load per field and lane took 28 loads for the force term's seven
    /// fields: WCSPH at 100k, one thread, density 6.5–6.6 → 6.1–6.3 ms and
    /// forces 7.9–8.1 → 7.4–7.7 ms per step (best three of five, 2026-12-17).
    #[inline(always)]
    fn gather(rec: &[[f32; 8]], js: &[u32]) -> [Self; 8] {
        let [a, b, c, d] = gather_half(rec, js, 0);
        let [e, f, g, h] = gather_half(rec, js, 1);
        [a, b, c, d, e, f, g, h]
    }
}

/// Fields `4k..4k + 4` of the records `rec[js[l]]`, one record per lane: one
/// 16-byte load per record and a 4 × 4 transpose.
#[inline(always)]
pub fn gather_half(rec: &[[f32; 8]], js: &[u32], k: usize) -> [Half; 4] {
    Half::transpose(std::array::from_fn(|l| {
        let r = &rec[js[l] as usize];
        Half::from([r[4 * k], r[4 * k + 1], r[4 * k + 2], r[4 * k + 3]])
    }))
}

/// The mask of the lanes of `js` (four list indices) other than `i`: a list
/// padded with its own particle's index tells its padding lanes apart by one
/// integer compare, not by converting a count of real lanes and comparing it
/// with the lane index in every chunk.
#[inline(always)]
pub fn other_than(js: &[u32], i: usize) -> Half {
    let js = wide::u32x4::from([js[0], js[1], js[2], js[3]]);
    wide::bytemuck::cast(!js.simd_eq(wide::u32x4::splat(i as u32)))
}

/// The width-specific part of [`Lane::gather_records`] (the `impl_lane!`
/// macro writes what both widths share).
trait GatherRecords: Sized {
    fn gather(rec: &[[f32; 8]], js: &[u32]) -> [Self; 8];
}

/// The low half of a pack.
#[inline(always)]
pub fn low(p: Pack) -> Half {
    wide::bytemuck::cast::<Pack, [Half; 2]>(p)[0]
}

/// A pack of `h` in its low half and zeros in its high half.
#[inline(always)]
pub fn widen(h: Half) -> Pack {
    wide::bytemuck::cast::<[Half; 2], Pack>([h, Half::ZERO])
}

/// The per-particle fields a neighbour loop reads, as separate arrays in cell
/// order, each padded with [`LANES`] zeros so that a chunk may run past the end
/// of the last range.
#[derive(Debug, Clone, Default)]
pub struct Lanes {
    /// x (m).
    pub x: Vec<f32>,
    /// y (m).
    pub y: Vec<f32>,
    /// Velocity x (m/s).
    pub vx: Vec<f32>,
    /// Velocity y (m/s).
    pub vy: Vec<f32>,
    /// Mass (kg per metre of depth).
    pub m: Vec<f32>,
    /// p/ρ², pressure over density squared.
    pub p_over_rho2: Vec<f32>,
    /// 1/ρ (m²/kg).
    pub inv_rho: Vec<f32>,
}

impl Lanes {
    /// Loads positions, velocities and masses; p/ρ² and 1/ρ are sized and zeroed.
    pub fn load(&mut self, x: &[Vec2], v: &[Vec2], m: &[f32]) {
        let n = x.len();
        // Seven independent copies, in parallel: serial, they were 0.47 ms of
        // a 17.5 ms two-thread step at 100k particles.
        let Lanes {
            x: lx,
            y: ly,
            vx,
            vy,
            m: lm,
            p_over_rho2,
            inv_rho,
        } = self;
        let jobs: [(&mut Vec<f32>, Source<'_>); 7] = [
            (lx, Source::X(x)),
            (ly, Source::Y(x)),
            (vx, Source::X(v)),
            (vy, Source::Y(v)),
            (lm, Source::Copy(m)),
            (p_over_rho2, Source::Zero(n)),
            (inv_rho, Source::Zero(n)),
        ];
        let copy = |(dst, src): (&mut Vec<f32>, Source<'_>)| match src {
            Source::X(s) => fill_lanes(dst, s.iter().map(|p| p.x)),
            Source::Y(s) => fill_lanes(dst, s.iter().map(|p| p.y)),
            Source::Copy(s) => fill_lanes(dst, s.iter().copied()),
            Source::Zero(n) => fill_lanes(dst, std::iter::repeat_n(0.0, n)),
        };
        // Small sets (walls, periodic images) are not worth the tasks.
        if n < 4096 {
            jobs.into_iter().for_each(copy);
        } else {
            jobs.into_par_iter().for_each(copy);
        }
    }
}

/// Fills a lane field with `values`, then a pack of zeros (the padding).
pub fn fill_lanes(dst: &mut Vec<f32>, values: impl Iterator<Item = f32>) {
    dst.clear();
    dst.extend(values);
    dst.extend([0.0; LANES]);
}

/// Where [`Lanes::load`] takes a field from.
enum Source<'a> {
    X(&'a [Vec2]),
    Y(&'a [Vec2]),
    Copy(&'a [f32]),
    Zero(usize),
}

/// The chunk of `LANES` values of a padded field that starts at `base`.
#[inline(always)]
pub fn lane(field: &[f32], base: usize) -> Pack {
    Pack::load(field, base)
}

/// Calls `f(base, valid)` for each chunk of `range`; lane `l` of the mask
/// `valid` is set when `base + l` lies in the range.
#[inline(always)]
pub fn for_each_chunk(range: Range<usize>, mut f: impl FnMut(usize, Pack)) {
    let index = Pack::from(std::array::from_fn::<f32, LANES, _>(|l| l as f32));
    let mut base = range.start;
    while base < range.end {
        let left = (range.end - base).min(LANES) as f32;
        f(base, index.simd_lt(Pack::splat(left)));
        base += LANES;
    }
}

/// Runs `f(b, band, views)` on every band (`b` its index), where `views[k]` is the band's write
/// range of `acc[k]` (so index `j` is `views[k][j - band.write.start]`). Even
/// bands run in parallel, then odd ones: same-parity write ranges are disjoint.
/// The order of additions into any entry is fixed by the bands alone, so the
/// result does not depend on the number of threads.
pub fn for_each_band<T: Send, const N: usize>(
    bands: &[Band],
    acc: [&mut [T]; N],
    f: impl Fn(usize, &Band, [&mut [T]; N]) + Sync,
) {
    let mut none = vec![(); bands.len()];
    for_each_band_with(bands, acc, &mut none, |b, band, views, _| f(b, band, views));
}

/// [`for_each_band`] with `own[b]`, band b's own state (`own` has one entry
/// per band), handed to `f` mutably as its fourth argument.
pub fn for_each_band_with<T: Send, E: Send, const N: usize>(
    bands: &[Band],
    acc: [&mut [T]; N],
    own: &mut [E],
    f: impl Fn(usize, &Band, [&mut [T]; N], &mut E) + Sync,
) {
    for_each_band_over(bands, |b| b.write.clone(), acc, own, f);
}

/// [`for_each_band_with`] with the views of `acc` over `range(band)`, one of
/// the band's ranges whose same-parity instances are disjoint (`write` or
/// `around`).
pub fn for_each_band_over<T: Send, E: Send, const N: usize>(
    bands: &[Band],
    range: impl Fn(&Band) -> Range<usize>,
    mut acc: [&mut [T]; N],
    own: &mut [E],
    f: impl Fn(usize, &Band, [&mut [T]; N], &mut E) + Sync,
) {
    assert_eq!(own.len(), bands.len(), "one state per band");
    for parity in 0..2 {
        let mine: Vec<(usize, &Band)> = bands.iter().enumerate().skip(parity).step_by(2).collect();
        let mut splits = acc
            .each_mut()
            .map(|a| split_ranges(a, mine.iter().map(|(_, b)| range(b))).into_iter());
        let views: Vec<[&mut [T]; N]> = mine
            .iter()
            .map(|_| {
                splits
                    .each_mut()
                    .map(|it| it.next().expect("one view per band"))
            })
            .collect();
        let states: Vec<&mut E> = own.iter_mut().skip(parity).step_by(2).collect();
        mine.into_par_iter()
            .zip(views)
            .zip(states)
            // One task per band: bands hold unequal work (the rows near the
            // free surface are sparse), and rayon's default leaves of several
            // bands left a thread waiting on the other's last leaf. Two
            // threads, the band phases over the others' time (a measure the
            // VM's speed swings cancel out of), medians of 10 alternated
            // runs: WCSPH 100k 9.11 → 8.79, DFSPH 10k 18.33 → 17.76; one
            // thread unchanged (9.19 / 9.13); the results bit-identical.
            .with_max_len(1)
            .for_each(|(((b, band), view), state)| f(b, band, view, state));
    }
}

/// Disjoint mutable views of `data` over increasing, non-overlapping ranges.
pub fn split_ranges<T>(
    data: &mut [T],
    ranges: impl Iterator<Item = Range<usize>>,
) -> Vec<&mut [T]> {
    let mut out = Vec::new();
    let (mut rest, mut offset) = (data, 0);
    for r in ranges {
        let (_, tail) = std::mem::take(&mut rest).split_at_mut(r.start - offset);
        let (view, tail) = tail.split_at_mut(r.end - r.start);
        out.push(view);
        rest = tail;
        offset = r.end;
    }
    out
}

/// 1/√x to about 2⁻²² relative: the hardware estimate (12 bits) and one
/// Newton–Raphson step, y ← y(3 − xy²)/2. A fifth of the cost of a square root
/// and a division, which dominate the pair terms otherwise. `x` must be > 0.
#[inline(always)]
pub fn rsqrt<L: Lane>(x: L) -> L {
    let y = x.rsqrt_estimate();
    y * (L::splat(1.5) - L::splat(0.5) * x * y * y)
}

/// 1/x to about 2⁻²² relative: the hardware estimate and one Newton–Raphson
/// step, y ← y(2 − xy). `x` must be > 0.
#[inline(always)]
pub fn recip<L: Lane>(x: L) -> L {
    let y = x.recip_estimate();
    y * (L::splat(2.0) - x * y)
}

/// Sum of the lanes of a pack in a fixed order (deterministic).
#[inline(always)]
pub fn total(acc: Pack) -> f32 {
    acc.sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both widths put field f of record js[l] in lane l of element f, for
    /// repeated and unordered indices.
    #[test]
    fn gathered_records_hold_each_field_of_each_lane() {
        let rec: Vec<[f32; 8]> = (0..13)
            .map(|r| std::array::from_fn(|f| (100 * r + f) as f32))
            .collect();
        let js: [u32; 8] = [12, 0, 5, 5, 7, 1, 12, 3];
        fn check<L: Lane>(rec: &[[f32; 8]], js: &[u32], lanes: usize) {
            let got = L::gather_records(rec, js);
            for (f, lane) in got.iter().enumerate() {
                let mut seen = Vec::new();
                lane.each(|_, x| seen.push(x));
                let want: Vec<f32> = js[..lanes].iter().map(|&j| rec[j as usize][f]).collect();
                assert_eq!(seen, want, "field {f}, {lanes} lanes");
            }
        }
        check::<Half>(&rec, &js, 4);
        check::<Pack>(&rec, &js, 8);
    }

    #[test]
    fn chunks_cover_each_index_of_a_range_once() {
        for (a, b) in [(0, 0), (0, 1), (3, 11), (5, 13), (7, 40)] {
            let mut seen = vec![0u32; b + LANES];
            for_each_chunk(a..b, |base, valid| {
                for l in 0..LANES {
                    if valid.to_bitmask() & (1 << l) != 0 {
                        seen[base + l] += 1;
                    }
                }
            });
            for (i, &c) in seen.iter().enumerate() {
                assert_eq!(c, u32::from((a..b).contains(&i)), "index {i} of {a}..{b}");
            }
        }
    }

    #[test]
    fn fast_rsqrt_and_recip_are_accurate() {
        for e in -30..30 {
            let x: [f32; LANES] = std::array::from_fn(|l| (1.0 + 0.37 * l as f32) * 2f32.powi(e));
            let (rs, rc) = (
                rsqrt(Pack::from(x)).to_array(),
                recip(Pack::from(x)).to_array(),
            );
            for l in 0..LANES {
                let exact = 1.0 / (x[l] as f64).sqrt();
                assert!(
                    ((rs[l] as f64 - exact) / exact).abs() < 1e-6,
                    "rsqrt({})",
                    x[l]
                );
                let exact = 1.0 / x[l] as f64;
                assert!(
                    ((rc[l] as f64 - exact) / exact).abs() < 1e-6,
                    "recip({})",
                    x[l]
                );
            }
        }
    }

    #[test]
    fn a_pack_splits_into_its_low_half_and_widens_back_with_zeros() {
        let p = Pack::from([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]);
        assert_eq!(low(p).to_array(), [1.0, 2.0, 3.0, 4.0]);
        assert_eq!(
            widen(low(p)).to_array(),
            [1.0, 2.0, 3.0, 4.0, 0.0, 0.0, 0.0, 0.0]
        );
        let mask = Pack::from([1.0, 1.0, 1.0, 9.0, 9.0, 9.0, 9.0, 9.0]).simd_lt(Pack::splat(2.0));
        assert_eq!(mask.to_bitmask(), 0b111);
        assert_eq!(Lane::bitmask(low(mask)), 0b111);
    }

    #[test]
    fn total_adds_every_lane() {
        let acc: [f32; LANES] = std::array::from_fn(|l| (1 << l) as f32);
        assert_eq!(total(Pack::from(acc)), ((1 << LANES) - 1) as f32);
    }
}
